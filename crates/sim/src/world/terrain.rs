//! The bare terrain (rocks excluded): fractal relief, sand patches with ripples, distant hills
//! and the crater field, with the levels of detail and slope bounds the ray caster steps with.
//!
//! `h(n, e) = relief(n, e) + ripples(n, e) + Σ hills + Σ craters`, where the relief is an fBm
//! with amplitude `a(λ) = a₁ · λ^H` calibrated so that the RMS slope over a 1 m baseline is the
//! configured one, and octaves finer than `sand.smooth_below_m` are damped by
//! `1 − smoothing · m_sand`.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::WorldConfig;
use super::craters::CraterField;
use super::grid::CellBox;
use super::noise::{Fbm, ThresholdMask};

/// How much softer the edge of the sand's dark tone is than the edge of its relief.
pub const SAND_TONE_EDGE_WIDEN: f64 = 6.0;
/// Samples used to calibrate the relief amplitude and the sand threshold.
const CALIBRATION_SAMPLES: usize = 4096;
/// Wavelengths at which the levels of detail cut the relief, metres (coarse to fine).
const LOD_CUTS_M: [f64; 3] = [2.0, 0.25, 0.04];

/// A hill or mound (truth): `h = H (1 − ρ²)³` for `ρ < 1`, `ρ` the elliptical distance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hill {
    /// Summit, north, metres.
    pub north_m: f64,
    /// Summit, east, metres.
    pub east_m: f64,
    /// Height above the plain, metres.
    pub height_m: f64,
    /// Major base semi-axis, metres.
    pub radius_major_m: f64,
    /// Minor base semi-axis, metres.
    pub radius_minor_m: f64,
    /// Azimuth of the major axis, radians from north toward east.
    pub azimuth_rad: f64,
}

impl Hill {
    #[inline]
    fn height(&self, n: f64, e: f64) -> f64 {
        let (dn, de) = (n - self.north_m, e - self.east_m);
        if dn.abs() > self.radius_major_m || de.abs() > self.radius_major_m {
            return 0.0;
        }
        let (s, c) = self.azimuth_rad.sin_cos();
        let u = (dn * c + de * s) / self.radius_major_m;
        let v = (-dn * s + de * c) / self.radius_minor_m;
        let rho2 = u * u + v * v;
        if rho2 >= 1.0 {
            return 0.0;
        }
        let w = 1.0 - rho2;
        self.height_m * w * w * w
    }

    /// Upper bound of |∇h|: `max 6ρ(1 − ρ²)² = 1.717` over the minor radius.
    fn slope_bound(&self) -> f64 {
        1.7173 * self.height_m / self.radius_minor_m
    }
}

/// A level of detail: the relief octaves it sums and the bounds of what it leaves out.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Level {
    pub octaves: usize,
    /// Upper bound of |relief − relief at this level|, metres.
    pub residual_m: f64,
    /// Upper bound of the slope of the relief octaves of this level.
    pub noise_slope: f64,
    /// Wavelength of the longest relief octave this level leaves out (0: it leaves out none),
    /// metres.
    pub first_left_out_m: f64,
}

/// Terrain at one point and one level of detail, with the bounds for a safe step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TerrainSample {
    pub height_m: f64,
    /// Upper bound of |∇h| (at this level) inside `cell` and within `free_radius_m`.
    pub slope_bound: f64,
    /// The crater-grid cell of the point (`None` outside the grid).
    pub cell: Option<CellBox>,
    /// Horizontal radius around the point within which `slope_bound` holds (beside `cell`).
    pub free_radius_m: f64,
}

#[derive(Debug, Clone)]
struct Ripples {
    /// Wave vector (cycles per metre) along north and east.
    kn: f64,
    ke: f64,
    /// Trough-to-crest height, metres.
    height_m: f64,
    /// Phase warp (cycles) so that crests meander.
    warp: Fbm,
}

impl Ripples {
    #[inline]
    fn height(&self, n: f64, e: f64) -> f64 {
        let phase = self.kn * n + self.ke * e + self.warp.eval(n, e);
        0.5 * self.height_m * (1.0 + (std::f64::consts::TAU * phase).sin())
    }

    /// Bound of |∇ripples| for a unit mask (phase gradient times the sine's amplitude).
    fn slope_bound(&self) -> f64 {
        let k = self.kn.hypot(self.ke) + self.warp.slope_bound_to(usize::MAX);
        std::f64::consts::PI * self.height_m * k
    }
}

/// The bare terrain.
#[derive(Debug, Clone)]
pub(crate) struct Terrain {
    relief: Fbm,
    smooth_from: usize,
    smoothing: f64,
    pub levels: Vec<Level>,
    sand: ThresholdMask,
    ripples: Option<Ripples>,
    pub hills: Vec<Hill>,
    pub craters: CraterField,
    /// Slope bound of everything but relief, craters and hills (ripples, the sand mask).
    extra_slope: f64,
    /// Upper bound of the terrain height without the hills, metres.
    pub height_bound_no_hills_m: f64,
    /// The generated surface's full-detail height at the lander (the S origin), subtracted from
    /// every sample: the lander stands on the ground, so the terrain passes through the S
    /// origin, as the S frame of a real mission is defined at a lander resting on the surface.
    datum_m: f64,
}

/// Streams of the RNGs used here (see `World::generate`).
pub(crate) struct TerrainRngs<'a> {
    pub relief: &'a mut ChaCha8Rng,
    pub sand: &'a mut ChaCha8Rng,
    pub hills: &'a mut ChaCha8Rng,
    pub calibration: &'a mut ChaCha8Rng,
}

impl Terrain {
    pub fn new(config: &WorldConfig, rngs: TerrainRngs<'_>, craters: CraterField) -> Self {
        let r = &config.relief;
        let mut relief = Fbm::new(rngs.relief, r.max_wavelength_m, r.min_wavelength_m, r.hurst, 1.0);
        let (half_n, half_e) = (0.5 * config.extent_north_m, 0.5 * config.extent_east_m);
        let points: Vec<(f64, f64, f64)> = (0..CALIBRATION_SAMPLES)
            .map(|_| {
                let n = rngs.calibration.random_range(-half_n..=half_n);
                let e = rngs.calibration.random_range(-half_e..=half_e);
                let a: f64 = rngs.calibration.random_range(0.0..std::f64::consts::TAU);
                (n, e, a)
            })
            .collect();
        // RMS slope at 1 m of the unit-amplitude relief, then scale to the target.
        let s2: f64 = points
            .iter()
            .map(|&(n, e, a)| (relief.eval(n + a.cos(), e + a.sin()) - relief.eval(n, e)).powi(2))
            .sum::<f64>()
            / points.len() as f64;
        let target = r.rms_slope_1m_deg.to_radians().tan();
        let scale = if s2 > 0.0 { target / s2.sqrt() } else { 0.0 };
        relief.scale(scale);

        let s = &config.sand;
        let plane: Vec<(f64, f64)> = points.iter().map(|&(n, e, _)| (n, e)).collect();
        let sand = ThresholdMask::new(rngs.sand, s.patch_wavelength_m, s.area_fraction, &plane);
        let ripples = (s.ripple_height_m > 0.0 && s.area_fraction > 0.0).then(|| {
            let az = s.ripple_azimuth_deg.to_radians();
            let lambda = s.ripple_wavelength_m;
            Ripples {
                kn: az.cos() / lambda,
                ke: az.sin() / lambda,
                height_m: s.ripple_height_m,
                warp: Fbm::new(rngs.sand, 16.0 * lambda, 4.0 * lambda, 0.0, 0.4),
            }
        });
        let hills = make_hills(config, rngs.hills);
        let smooth_from = relief.count_at_least(s.smooth_below_m);
        let mut cuts: Vec<usize> = LOD_CUTS_M.iter().map(|&l| relief.count_at_least(l)).collect();
        cuts.push(relief.octaves.len());
        cuts.dedup();
        let levels = cuts
            .iter()
            .map(|&k| Level {
                octaves: k,
                residual_m: relief.value_bound_from(k),
                noise_slope: relief.slope_bound_to(k),
                first_left_out_m: relief.octaves.get(k).map_or(0.0, |o| o.wavelength_m),
            })
            .collect();
        let mask_slope = sand.slope_bound();
        let ripple_slope = ripples.as_ref().map_or(0.0, |rp| rp.slope_bound() + rp.height_m * mask_slope);
        let extra_slope = ripple_slope + s.smoothing * mask_slope * relief.value_bound_from(smooth_from);
        let height_bound_no_hills_m =
            relief.value_bound_from(0) + ripples.as_ref().map_or(0.0, |rp| rp.height_m) + craters.height_bound_m;
        let mut terrain = Self {
            relief,
            smooth_from,
            smoothing: s.smoothing,
            levels,
            sand,
            ripples,
            hills,
            craters,
            extra_slope,
            height_bound_no_hills_m,
            datum_m: 0.0,
        };
        // The lander (the S origin) rests on the surface: shift the whole surface so that it
        // passes through the origin. A constant shift keeps every slope and level residual; the
        // ceiling rises with a negative datum.
        let datum = terrain.height(0.0, 0.0);
        if datum.is_finite() {
            terrain.datum_m = datum;
            terrain.height_bound_no_hills_m -= datum.min(0.0);
        }
        terrain
    }

    /// Sand weight in [0, 1] (0: no sand, 1: sand).
    #[inline]
    pub fn sand_weight(&self, n: f64, e: f64) -> f64 {
        self.sand.weight(n, e)
    }

    /// Weight in [0, 1] of the sand's dark tone: the sand mask with an edge
    /// [`SAND_TONE_EDGE_WIDEN`] times softer, as wind-sorted dark sand thins out into the soil
    /// around a patch (the patch's extent, where its relief and soil class change, is
    /// [`Terrain::sand_weight`]'s 0.5 contour, the same as this one's).
    pub fn sand_tone_weight(&self, n: f64, e: f64) -> f64 {
        self.sand.weight_soft(n, e, SAND_TONE_EDGE_WIDEN)
    }

    /// The finest level of detail.
    pub fn finest(&self) -> usize {
        self.levels.len() - 1
    }

    /// Terrain height (rocks excluded) at full detail, metres.
    #[inline]
    pub fn height(&self, n: f64, e: f64) -> f64 {
        self.height_at_level(n, e, self.finest())
    }

    /// The coarsest level of detail that keeps every relief octave of wavelength `lambda_m` or
    /// more (the finest for 0).
    pub fn level_resolving(&self, lambda_m: f64) -> usize {
        self.levels.iter().position(|l| l.first_left_out_m < lambda_m).unwrap_or(self.finest())
    }

    /// Terrain height (rocks excluded) at a level of detail, metres.
    #[inline]
    pub fn height_at_level(&self, n: f64, e: f64, level: usize) -> f64 {
        // `sample`'s height without its step bounds (the ray caster's exact evaluations): the
        // same sums in the same order, a hill adding its exact 0 outside its base.
        let mut h = self.relief_and_sand(n, e, level);
        for hill in &self.hills {
            h += hill.height(n, e);
        }
        h += self.craters.height(n, e);
        h - self.datum_m
    }

    /// The relief at `level`, smoothed where there is sand, plus the sand's ripples: the first
    /// terms of every height.
    #[inline]
    fn relief_and_sand(&self, n: f64, e: f64, level: usize) -> f64 {
        let lv = self.levels[level.min(self.levels.len() - 1)];
        let m = self.sand.weight(n, e);
        let mut h = self.relief.eval_split(n, e, lv.octaves, self.smooth_from, 1.0 - self.smoothing * m);
        if m > 0.0
            && let Some(rp) = &self.ripples
        {
            h += m * rp.height(n, e);
        }
        h
    }

    /// Terrain at `level` (index into `levels`) with its step bounds.
    #[inline]
    pub fn sample(&self, n: f64, e: f64, level: usize) -> TerrainSample {
        let lv = self.levels[level.min(self.levels.len() - 1)];
        let mut h = self.relief_and_sand(n, e, level);
        let mut slope = lv.noise_slope + self.extra_slope;
        let mut free_radius_m = f64::INFINITY;
        for hill in &self.hills {
            let d = ((n - hill.north_m).powi(2) + (e - hill.east_m).powi(2)).sqrt() - hill.radius_major_m;
            if d > 0.0 {
                free_radius_m = free_radius_m.min(d);
            } else {
                h += hill.height(n, e);
                slope += hill.slope_bound();
            }
        }
        let c = self.craters.sample(n, e);
        h += c.height_m;
        slope += c.slope_bound;
        if c.cell.is_none() {
            free_radius_m = free_radius_m.min(self.craters.distance_to_grid(n, e));
        }
        TerrainSample { height_m: h - self.datum_m, slope_bound: slope, cell: c.cell, free_radius_m }
    }

    /// Gradient `(∂h/∂n, ∂h/∂e)` of the full-detail terrain by central differences over ±0.25 mm.
    pub fn gradient(&self, n: f64, e: f64) -> (f64, f64) {
        self.gradient_over(n, e, 0.0)
    }

    /// Gradient averaged over a footprint of `footprint_m`: central differences over
    /// ±max(footprint/2, 0.25 mm), which is the mean gradient over that segment — the box
    /// prefilter of the slope, so that relief finer than a pixel does not alias its shading.
    /// Relief octaves shorter than half the footprint, which that mean leaves as noise, are not
    /// summed.
    pub fn gradient_over(&self, n: f64, e: f64, footprint_m: f64) -> (f64, f64) {
        let h_step = (0.5 * footprint_m).max(2.5e-4);
        let level = self.level_resolving(0.5 * footprint_m);
        let h = |a: f64, b: f64| self.height_at_level(a, b, level);
        let (dn, de) = (
            (h(n + h_step, e) - h(n - h_step, e)) / (2.0 * h_step),
            (h(n, e + h_step) - h(n, e - h_step)) / (2.0 * h_step),
        );
        if dn.is_finite() && de.is_finite() { (dn, de) } else { (0.0, 0.0) }
    }
}

fn make_hills(config: &WorldConfig, rng: &mut ChaCha8Rng) -> Vec<Hill> {
    let h = &config.hills;
    (0..h.count)
        .map(|_| {
            let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let dist = rng.random_range(h.distance_min_m..=h.distance_max_m);
            let major = rng.random_range(h.radius_min_m..=h.radius_max_m);
            let minor = major * rng.random_range(0.5..=1.0);
            Hill {
                north_m: dist * az.cos(),
                east_m: dist * az.sin(),
                height_m: rng.random_range(h.height_min_m..=h.height_max_m),
                radius_major_m: major,
                radius_minor_m: minor.max(1.0),
                azimuth_rad: rng.random_range(0.0..std::f64::consts::PI),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn terrain(config: &WorldConfig, seed: u64) -> Terrain {
        let rng = |s| {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            r.set_stream(s);
            r
        };
        let (mut a, mut b, mut c, mut d, mut k) = (rng(1), rng(2), rng(3), rng(4), rng(5));
        let craters = CraterField::generate(config, &mut k).unwrap();
        Terrain::new(config, TerrainRngs { relief: &mut a, sand: &mut b, hills: &mut c, calibration: &mut d }, craters)
    }

    #[test]
    fn levels_bound_the_finer_relief() {
        let config = WorldConfig::default();
        let t = terrain(&config, 11);
        assert_eq!(t.levels.len(), 4);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        for _ in 0..20_000 {
            let n = rng.random_range(-900.0..900.0);
            let e = rng.random_range(-900.0..900.0);
            let full = t.height(n, e);
            for (l, lv) in t.levels.iter().enumerate() {
                let s = t.sample(n, e, l);
                assert!((s.height_m - full).abs() <= lv.residual_m, "level {l}");
            }
        }
    }

    #[test]
    fn the_surface_passes_through_the_lander_and_stays_under_the_ceiling() {
        for seed in [21, 22, 23] {
            let config = WorldConfig::default();
            let t = terrain(&config, seed);
            assert!(t.height(0.0, 0.0).abs() < 1e-9, "seed {seed}: {} m at the lander", t.height(0.0, 0.0));
            // The shift is a real one (the generated relief is not zero there by chance) and
            // every sample stays under the ray caster's ceiling.
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..5_000 {
                let n = rng.random_range(-900.0..900.0);
                let e = rng.random_range(-900.0..900.0);
                let s = t.sample(n, e, t.finest());
                let hills: f64 = t.hills.iter().map(|h| h.height(n, e).max(0.0)).sum();
                assert!(s.height_m <= t.height_bound_no_hills_m + hills + 1e-9, "seed {seed} at ({n}, {e})");
            }
        }
    }

    #[test]
    fn slope_bound_holds_along_segments() {
        let config = WorldConfig::default();
        let t = terrain(&config, 12);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut worst: f64 = 0.0;
        for _ in 0..20_000 {
            let n = rng.random_range(-900.0..900.0);
            let e = rng.random_range(-900.0..900.0);
            let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let step = 1e-3;
            let (n2, e2) = (n + step * a.cos(), e + step * a.sin());
            let s = t.sample(n, e, t.finest());
            if let Some(c) = s.cell
                && c.distance(n2, e2) > 0.0
            {
                continue;
            }
            let slope = (t.height(n2, e2) - s.height_m).abs() / step;
            worst = worst.max(slope / s.slope_bound);
        }
        assert!(worst <= 1.0, "slope exceeded its bound by {worst}");
    }

    #[test]
    fn hills_are_where_configured() {
        let config = WorldConfig::default();
        let t = terrain(&config, 13);
        assert_eq!(t.hills.len(), 3);
        for h in &t.hills {
            let d = h.north_m.hypot(h.east_m);
            assert!((2000.0..=3000.0).contains(&d));
            assert!((50.0..=150.0).contains(&h.height_m));
            assert!((h.height(h.north_m, h.east_m) - h.height_m).abs() < 1e-9);
        }
    }

    #[test]
    fn sand_covers_the_configured_fraction() {
        let config = WorldConfig::default();
        let t = terrain(&config, 14);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let n = 20_000;
        let inside = (0..n)
            .filter(|_| {
                let a = rng.random_range(-1000.0..1000.0);
                let b = rng.random_range(-1000.0..1000.0);
                t.sand_weight(a, b) > 0.5
            })
            .count() as f64;
        let f = inside / f64::from(n);
        // Spatially correlated patches (~100 m over a 2 km site): a loose tolerance.
        assert!((f - config.sand.area_fraction).abs() < 0.05, "sand fraction {f}");
    }
}
