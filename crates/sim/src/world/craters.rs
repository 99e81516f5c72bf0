//! Impact craters: a power-law size–frequency population with fresh and degraded profiles.
//!
//! Cumulative density `N(>D) = n100 · (D / 100 m)^(−b)` per km², truncated to
//! `[min_diameter_m, max_diameter_m]`; centres uniform (Poisson) over the site. Profiles are
//! additive height perturbations of the relief (see `docs/notes/sim-world.md`):
//!
//! - inside (`x = r/R < 1`): `h = h_rim − d · P(x)`, `P = 1` on the flat floor `x ≤ x_f`, and
//!   `P = 1 − ((x − x_f)/(1 − x_f))²` on the wall (a paraboloid bowl when `x_f = 0`);
//! - outside: ejecta `h = h_rim · x⁻³ · T(x)`, `T` a smoothstep taper to 0 at the ejecta extent.
//!
//! A fresh crater has `d = 0.2 D` (rim to floor), `h_rim = 0.04 D`, `x_f = 0`; degradation
//! `s ∈ [0.3, 1]` makes it `d/D = 0.2 (1 − s)^1.5 + 0.03 s` (0.13 at s = 0.3, 0.03 at s = 1),
//! `h_rim = 0.04 D (1 − s)²` and opens a flat, infilled floor `x_f = 0.5 s`.
//!
//! The lander sits on safe ground: craters of diameter ≥ `LANDER_SAFE_MIN_DIAMETER_M` whose rim
//! comes within `craters.lander_clear_radius_m` of the origin are not placed.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson};
use serde::{Deserialize, Serialize};

use super::config::{CraterConfig, MAX_OBJECTS, WorldConfig, WorldError};
use super::grid::{BucketGrid, CellBox, GridSpec};
use super::noise::smoothstep;

/// Craters this large or larger keep clear of the lander (see the module docs), metres.
pub const LANDER_SAFE_MIN_DIAMETER_M: f64 = 10.0;
/// Cell size of the crater grid, metres.
const CELL_M: f64 = 8.0;

/// One crater (truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Crater {
    /// Centre, north, metres (world frame).
    pub north_m: f64,
    /// Centre, east, metres.
    pub east_m: f64,
    /// Rim-crest diameter, metres.
    pub diameter_m: f64,
    /// Depth from rim crest to floor, metres.
    pub depth_m: f64,
    /// Rim height above the surroundings, metres.
    pub rim_height_m: f64,
    /// Radius of the flat (infilled) floor over the crater radius.
    pub floor_fraction: f64,
    /// Degradation: 0 fresh, 1 most degraded.
    pub degradation: f64,
    /// Radius of the ejecta blanket over the crater radius.
    pub ejecta_extent_radii: f64,
}

impl Crater {
    fn radius(&self) -> f64 {
        0.5 * self.diameter_m
    }

    /// Radius beyond which the crater does not change the surface, metres.
    pub fn influence_radius_m(&self) -> f64 {
        self.radius() * self.ejecta_extent_radii
    }

    fn taper_start(&self) -> f64 {
        1.0 + 0.5 * (self.ejecta_extent_radii - 1.0)
    }

    /// Height change at horizontal distance `r` from the centre, metres.
    #[inline]
    pub fn profile(&self, r: f64) -> f64 {
        let x = r / self.radius();
        if x < 1.0 {
            let p = if x <= self.floor_fraction {
                1.0
            } else {
                let w = (x - self.floor_fraction) / (1.0 - self.floor_fraction);
                1.0 - w * w
            };
            self.rim_height_m - self.depth_m * p
        } else if x < self.ejecta_extent_radii {
            let t = 1.0 - smoothstep(self.taper_start(), self.ejecta_extent_radii, x);
            self.rim_height_m * t / (x * x * x)
        } else {
            0.0
        }
    }

    /// Upper bound of |dh/dr|.
    pub fn slope_bound(&self) -> f64 {
        self.slope_bound_between(0.0, f64::INFINITY)
    }

    /// Upper bound of |dh/dr| for `r ∈ [r_lo, r_hi]`: the wall slope
    /// `2d (x − x_f)/((1 − x_f)² R)` grows toward the rim; outside,
    /// `|d(x⁻³T)/dx| ≤ 3x⁻⁴ + x⁻³ |T'|` falls off.
    pub fn slope_bound_between(&self, r_lo: f64, r_hi: f64) -> f64 {
        let r = self.radius();
        let (x_lo, x_hi) = (r_lo / r, r_hi / r);
        if x_lo >= self.ejecta_extent_radii {
            return 0.0;
        }
        let xf = self.floor_fraction;
        let wall = if x_lo < 1.0 {
            2.0 * self.depth_m * (x_hi.min(1.0) - xf).max(0.0) / ((1.0 - xf) * (1.0 - xf) * r)
        } else {
            0.0
        };
        let ejecta = if x_hi >= 1.0 {
            let xm = x_lo.max(1.0);
            let t0 = self.taper_start();
            let taper = if x_hi > t0 { xm.max(t0).powi(-3) * 1.5 / (self.ejecta_extent_radii - t0) } else { 0.0 };
            self.rim_height_m * (3.0 * xm.powi(-4) + taper) / r
        } else {
            0.0
        };
        wall.max(ejecta)
    }

    /// Weight in [0, 1] of the infill (sand, dust) at distance `r`: the flat floor of a
    /// degraded crater and the lower wall.
    #[inline]
    pub fn infill(&self, r: f64) -> f64 {
        if self.floor_fraction <= 0.0 {
            return 0.0;
        }
        let x = r / self.radius();
        let edge = 0.5 * (1.0 + self.floor_fraction);
        1.0 - smoothstep(self.floor_fraction, edge, x)
    }
}

/// What the crater field contributes at one point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CraterSample {
    pub height_m: f64,
    /// Upper bound of the crater slopes anywhere in `cell`.
    pub slope_bound: f64,
    /// The grid cell holding the point, `None` outside the grid (no craters there).
    pub cell: Option<CellBox>,
}

/// The craters and their bucket grid.
#[derive(Debug, Clone)]
pub(crate) struct CraterField {
    pub craters: Vec<Crater>,
    grid: BucketGrid,
    cell_slope: Vec<f64>,
    /// Upper bound of the summed crater heights anywhere, metres.
    pub height_bound_m: f64,
}

/// Expected number of craters of the config over its site.
pub(crate) fn expected_count(config: &WorldConfig) -> f64 {
    let c = &config.craters;
    let area_km2 = config.extent_north_m * config.extent_east_m * 1e-6;
    let b = c.sfd_slope;
    c.density_per_km2_above_100m
        * (100.0 / c.min_diameter_m).powf(b)
        * area_km2
        * (1.0 - (c.min_diameter_m / c.max_diameter_m).powf(b))
}

fn sample_crater(c: &CraterConfig, rng: &mut ChaCha8Rng, half_n: f64, half_e: f64) -> Crater {
    let b = c.sfd_slope;
    let ratio = (c.min_diameter_m / c.max_diameter_m).powf(b);
    let u: f64 = rng.random();
    let diameter_m = c.min_diameter_m * (1.0 - u * (1.0 - ratio)).powf(-1.0 / b);
    let north_m = rng.random_range(-half_n..=half_n);
    let east_m = rng.random_range(-half_e..=half_e);
    let fresh = rng.random::<f64>() < c.fresh_fraction;
    let s: f64 = if fresh { 0.0 } else { rng.random_range(0.3..=1.0) };
    let depth_ratio = c.fresh_depth_to_diameter / 0.2;
    let depth_m = depth_ratio * diameter_m * (0.2 * (1.0 - s).powf(1.5) + 0.03 * s);
    let rim_height_m = c.fresh_rim_to_diameter * diameter_m * (1.0 - s) * (1.0 - s);
    Crater {
        north_m,
        east_m,
        diameter_m: diameter_m.min(c.max_diameter_m),
        depth_m,
        rim_height_m,
        floor_fraction: 0.5 * s,
        degradation: s,
        ejecta_extent_radii: c.ejecta_extent_radii,
    }
}

impl CraterField {
    pub fn generate(config: &WorldConfig, rng: &mut ChaCha8Rng) -> Result<Self, WorldError> {
        let c = &config.craters;
        let lambda = expected_count(config);
        if lambda > MAX_OBJECTS {
            return Err(WorldError::TooMany {
                what: "craters",
                count: lambda,
                limit: MAX_OBJECTS,
                field: "craters.min_diameter_m",
            });
        }
        let count = if lambda > 0.0 { Poisson::new(lambda).map(|p| p.sample(rng) as usize).unwrap_or(0) } else { 0 };
        let (half_n, half_e) = (0.5 * config.extent_north_m, 0.5 * config.extent_east_m);
        let craters: Vec<Crater> = (0..count)
            .map(|_| sample_crater(c, rng, half_n, half_e))
            .filter(|k| {
                k.diameter_m < LANDER_SAFE_MIN_DIAMETER_M
                    || k.north_m.hypot(k.east_m) - k.radius() > c.lander_clear_radius_m
            })
            .collect();
        Self::from_craters(craters, half_n.max(half_e) + 0.5 * c.max_diameter_m * c.ejecta_extent_radii)
    }

    pub fn from_craters(craters: Vec<Crater>, half_m: f64) -> Result<Self, WorldError> {
        let discs: Vec<(f64, f64, f64)> =
            craters.iter().map(|k| (k.north_m, k.east_m, k.influence_radius_m())).collect();
        let spec = GridSpec::around(0.0, 0.0, half_m, CELL_M);
        let grid = BucketGrid::build(spec, &discs, "crater grid entries", "craters.min_diameter_m")?;
        let mut cell_slope = vec![0.0; grid.rows() * grid.cols()];
        let mut height_bound_m: f64 = 0.0;
        for i in 0..grid.rows() {
            for j in 0..grid.cols() {
                let items = grid.items(i, j);
                let b = grid.cell_box(i, j);
                cell_slope[i * grid.cols() + j] = items
                    .iter()
                    .map(|&k| {
                        let c = &craters[k as usize];
                        let r_lo = b.distance(c.north_m, c.east_m);
                        let far_n = (c.north_m - b.n0).abs().max((c.north_m - b.n1).abs());
                        let far_e = (c.east_m - b.e0).abs().max((c.east_m - b.e1).abs());
                        c.slope_bound_between(r_lo, far_n.hypot(far_e))
                    })
                    .sum();
                let h: f64 = items.iter().map(|&k| craters[k as usize].rim_height_m).sum();
                height_bound_m = height_bound_m.max(h);
            }
        }
        Ok(Self { craters, grid, cell_slope, height_bound_m })
    }

    /// Height, slope bound and cell at `(n, e)`.
    #[inline]
    pub fn sample(&self, n: f64, e: f64) -> CraterSample {
        match self.grid.cell(n, e) {
            Some((i, j)) => CraterSample {
                height_m: self.profiles_sum(i, j, n, e),
                slope_bound: self.cell_slope[i * self.grid.cols() + j],
                cell: Some(self.grid.cell_box(i, j)),
            },
            None => CraterSample { height_m: 0.0, slope_bound: 0.0, cell: None },
        }
    }

    /// Sum of the crater profiles at `(n, e)`, metres: the height of [`CraterField::sample`] alone.
    #[inline]
    pub fn height(&self, n: f64, e: f64) -> f64 {
        self.grid.cell(n, e).map_or(0.0, |(i, j)| self.profiles_sum(i, j, n, e))
    }

    /// Sum of the profiles of the craters of grid cell `(i, j)` at `(n, e)`.
    #[inline]
    fn profiles_sum(&self, i: usize, j: usize, n: f64, e: f64) -> f64 {
        self.grid
            .items(i, j)
            .iter()
            .map(|&k| {
                let c = &self.craters[k as usize];
                c.profile(((n - c.north_m).powi(2) + (e - c.east_m).powi(2)).sqrt())
            })
            .sum()
    }

    /// Largest infill weight of the craters at `(n, e)`.
    pub fn infill(&self, n: f64, e: f64) -> f64 {
        self.grid
            .items_at(n, e)
            .iter()
            .map(|&k| {
                let c = &self.craters[k as usize];
                c.infill(((n - c.north_m).powi(2) + (e - c.east_m).powi(2)).sqrt())
            })
            .fold(0.0, f64::max)
    }

    /// Horizontal distance from `(n, e)` to the grid (0 inside).
    pub fn distance_to_grid(&self, n: f64, e: f64) -> f64 {
        self.grid.bounds().distance(n, e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn fresh(d: f64) -> Crater {
        Crater {
            north_m: 0.0,
            east_m: 0.0,
            diameter_m: d,
            depth_m: 0.2 * d,
            rim_height_m: 0.04 * d,
            floor_fraction: 0.0,
            degradation: 0.0,
            ejecta_extent_radii: 3.0,
        }
    }

    #[test]
    fn fresh_profile_has_pike_morphometry() {
        let c = fresh(10.0);
        // Floor 0.2 D below the rim crest, 0.16 D below the surroundings.
        assert!((c.profile(0.0) - (0.4 - 2.0)).abs() < 1e-12);
        assert!((c.profile(5.0) - 0.4).abs() < 1e-12);
        assert!((c.profile(5.0 - 1e-9) - 0.4).abs() < 1e-8, "continuous at the rim");
        // Ejecta: (r/R)^-3 inside the untapered part.
        assert!((c.profile(9.0) - 0.4 / 1.8f64.powi(3)).abs() < 1e-12);
        assert!(c.profile(15.0).abs() < 1e-15 && c.profile(14.99).abs() < 1e-4);
        // The slope bound holds.
        let b = c.slope_bound();
        for i in 0..2000 {
            let r = i as f64 * 0.01;
            let s = (c.profile(r + 1e-6) - c.profile(r)) / 1e-6;
            assert!(s.abs() <= b * 1.0001, "r {r}: slope {s} > {b}");
            // The bound over any interval holding r holds at r.
            for (lo, hi) in [(r, r + 1e-6), (r * 0.5, r + 0.3), (r - 0.7, r + 1e-6)] {
                let bi = c.slope_bound_between(lo.max(0.0), hi);
                assert!(s.abs() <= bi * 1.0001 + 1e-9, "r {r} in [{lo}, {hi}]: slope {s} > {bi}");
                assert!(bi <= b + 1e-12);
            }
        }
        let mut d = c.clone();
        d.floor_fraction = 0.4;
        d.depth_m = 1.0;
        for i in 0..2000 {
            let r = i as f64 * 0.01;
            let s = (d.profile(r + 1e-6) - d.profile(r)) / 1e-6;
            let bi = d.slope_bound_between((r - 0.2).max(0.0), r + 1e-6);
            assert!(s.abs() <= bi * 1.0001 + 1e-9, "degraded, r {r}: slope {s} > {bi}");
        }
    }

    #[test]
    fn degraded_crater_is_shallow_with_flat_floor() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let cfg = CraterConfig { fresh_fraction: 0.0, ..CraterConfig::default() };
        let c = sample_crater(&cfg, &mut rng, 100.0, 100.0);
        assert!(c.degradation >= 0.3);
        let f = fresh(c.diameter_m);
        assert!(c.depth_m < f.depth_m && c.rim_height_m < f.rim_height_m);
        let r = 0.5 * c.diameter_m;
        assert!((c.profile(0.0) - c.profile(0.5 * c.floor_fraction * r)).abs() < 1e-12);
        assert!(c.infill(0.0) > 0.99 && c.infill(0.99 * r) < 1e-9);
    }

    /// Truncated-Pareto maximum-likelihood estimate of the cumulative slope `b`.
    fn fit_slope(d: &[f64], dmin: f64, dmax: f64) -> f64 {
        let n = d.len() as f64;
        let sum_ln: f64 = d.iter().map(|x| (x / dmin).ln()).sum();
        let l = (dmax / dmin).ln();
        // Score: n/b − Σ ln(D/Dmin) − n · L · ρ^b / (1 − ρ^b), ρ = Dmin/Dmax; decreasing in b.
        let score = |b: f64| {
            let rb = (-b * l).exp();
            n / b - sum_ln - n * l * rb / (1.0 - rb)
        };
        let (mut lo, mut hi) = (0.05, 10.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if score(mid) > 0.0 { lo = mid } else { hi = mid }
        }
        0.5 * (lo + hi)
    }

    #[test]
    fn size_frequency_slope_and_density_are_recovered() {
        for (seed, b) in [(1u64, 2.0), (2, 2.0), (3, 1.7)] {
            let mut config = WorldConfig::default();
            config.craters.sfd_slope = b;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let f = CraterField::generate(&config, &mut rng).unwrap();
            let d: Vec<f64> = f.craters.iter().map(|c| c.diameter_m).collect();
            let n = d.len() as f64;
            // Count: Poisson, σ = √λ; 4σ.
            let lambda = expected_count(&config);
            assert!((n - lambda).abs() < 4.0 * lambda.sqrt(), "{n} vs {lambda}");
            // MLE slope: σ_b ≈ b/√n; 4σ.
            let bhat = fit_slope(&d, config.craters.min_diameter_m, config.craters.max_diameter_m);
            let sigma = b / n.sqrt();
            assert!((bhat - b).abs() < 4.0 * sigma, "seed {seed}: b̂ {bhat} vs {b} (σ {sigma})");
            // N(>100 m) per km² against the configured density: Poisson, 4σ.
            let area = config.extent_north_m * config.extent_east_m * 1e-6;
            let big = d.iter().filter(|&&x| x >= 100.0).count() as f64;
            let expect = area
                * config.craters.density_per_km2_above_100m
                * (1.0 - (100.0 / config.craters.max_diameter_m).powf(b));
            assert!((big - expect).abs() < 4.0 * expect.sqrt() + 1.0, "{big} vs {expect}");
        }
    }

    #[test]
    fn field_sums_profiles_and_bounds_slopes() {
        let mut c2 = fresh(20.0);
        c2.north_m = 12.0;
        let f = CraterField::from_craters(vec![fresh(10.0), c2.clone()], 100.0).unwrap();
        let (n, e) = (8.0f64, 1.0f64);
        let expect = fresh(10.0).profile(n.hypot(e)) + c2.profile((n - 12.0f64).hypot(e));
        assert!((f.height(n, e) - expect).abs() < 1e-12);
        let s = f.sample(n, e);
        assert!((s.height_m - expect).abs() < 1e-12);
        assert!(s.slope_bound > 0.0 && s.slope_bound <= fresh(10.0).slope_bound() + c2.slope_bound() + 1e-12);
        assert!(f.height(500.0, 0.0).abs() < 1e-15);
        assert!(f.sample(500.0, 0.0).cell.is_none());
    }
}
