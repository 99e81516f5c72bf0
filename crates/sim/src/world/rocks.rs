//! The rock field: sizes from the Golombek–Rapp model, Poisson positions, ellipsoidal shapes,
//! and a bucket grid for point and ray queries.
//!
//! Cumulative fractional area covered by rocks of diameter ≥ D (Golombek & Rapp 1997, JGR
//! 102(E2) 4117; Golombek et al. 2003, JGR 108(E12) 8086):
//! `F_k(D) = k · exp(−q(k) · D)`, `q(k) = 1.79 + 0.152 / k`.
//! The number density per unit area and diameter is then
//! `n(D) = −F'(D) / (π D² / 4) = 4 k q exp(−q D) / (π D²)`.
//!
//! A rock is an ellipsoid cut by planar facets: horizontal semi-axes `a ≥ b` with `a + b = D` (so
//! `D` is the mean of the long and short plan-view axes of the envelope), exposed height
//! `H = η D` with `η ~ N(0.5, 0.1)`, vertical semi-axis `c ∈ [0.55 H, H]` (the lower part is
//! buried), random yaw and a small tilt. In the ellipsoid's unit-sphere coordinates
//! `q = diag(1/a, 1/b, 1/c) Rᵀ (x − centre)` the rock is `{q : |q| ≤ 1, u_k·q ≤ s_k}`: `u_k`
//! uniform unit normals, `s_k = 1 − depth_k` with the depth uniform in `[0.05, facet_depth_max]`,
//! each raised so that the ellipsoid's highest point stays on the rock (the top, the exposed
//! height and every bound derived from the envelope are unchanged). The result looks like the
//! broken, angular basalt blocks of Gusev rather than eggs; its plan area is smaller than the
//! envelope's (measured in the tests).

use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson};
use serde::{Deserialize, Serialize};

use super::config::{MAX_OBJECTS, RockConfig, SurfaceConfig, WorldError};
use super::grid::{BucketGrid, GridSpec};

/// Largest number of cells along one side of the rock grid.
const MAX_SIDE_CELLS: f64 = 4096.0;

/// `q(k)` of the Golombek–Rapp model, per metre.
#[must_use]
pub fn golombek_rapp_q(k: f64) -> f64 {
    1.79 + 0.152 / k
}

/// Cumulative fractional area of rocks of diameter in `[d, d_max]` predicted by the model.
#[must_use]
pub fn golombek_rapp_area_fraction(k: f64, d: f64, d_max: f64) -> f64 {
    let q = golombek_rapp_q(k);
    k * ((-q * d).exp() - (-q * d_max).exp()).max(0.0)
}

/// Expected number of rocks per square metre with diameter in `[d_min, d_max]`
/// (`∫ n(D) dD` by Simpson's rule in `ln D`).
#[must_use]
pub fn golombek_rapp_number_density(k: f64, d_min: f64, d_max: f64) -> f64 {
    let q = golombek_rapp_q(k);
    if d_max <= d_min {
        return 0.0;
    }
    // n(D) dD = n(D) D d(ln D).
    let f = |ln_d: f64| {
        let d = ln_d.exp();
        4.0 * k * q * (-q * d).exp() / (std::f64::consts::PI * d)
    };
    let (a, b) = (d_min.ln(), d_max.ln());
    let m = 2000;
    let h = (b - a) / f64::from(m);
    let mut s = f(a) + f(b);
    for i in 1..m {
        s += f(a + h * f64::from(i)) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

/// One rock (truth), in the world (S) frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rock {
    /// Centre of the ellipsoid (S frame: north, east, down), metres.
    pub center: Vector3<f64>,
    /// Semi-axes along the rock's own x, y, z axes, metres.
    pub semi_axes_m: Vector3<f64>,
    /// Rotation from the rock's axes to the world frame (columns: rock axes in the world).
    pub r_world_rock: Matrix3<f64>,
    /// Diameter of the size–frequency model (mean of long and short plan axes), metres.
    pub diameter_m: f64,
    /// Exposed height: top above the ground at the centre, metres.
    pub height_m: f64,
    /// Highest point of the rock, world frame.
    pub top: Vector3<f64>,
    /// Base Lambert albedo.
    pub albedo: f64,
    /// A large rock placed as a landmark (not part of the size–frequency sample).
    pub is_landmark: bool,
    /// Planar cuts, in the unit-sphere coordinates of the ellipsoid (see the module docs).
    #[serde(default)]
    pub facets: Vec<Facet>,
}

/// A planar cut of a rock: the rock keeps `{q : normal · q ≤ offset}` (unit-sphere coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Facet {
    /// Unit outward normal.
    pub normal: Vector3<f64>,
    /// Distance of the plane from the centre, in (0, 1].
    pub offset: f64,
}

/// What ray queries need of a rock, packed.
#[derive(Debug, Clone)]
struct Shape {
    c: Vector3<f64>,
    /// Maps a world offset from `c` to the unit sphere: `diag(1/axes) · Rᵀ`.
    m: Matrix3<f64>,
    facets: Vec<Facet>,
}

impl Shape {
    /// The interval of `o + t d` inside the rock, `(t_in, t_out)`.
    #[inline]
    fn roots(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, f64)> {
        let q0 = self.m * (o - self.c);
        let qd = self.m * d;
        let a = qd.norm_squared();
        let b = q0.dot(&qd);
        let c = q0.norm_squared() - 1.0;
        let disc = b * b - a * c;
        if disc < 0.0 || a <= 0.0 {
            return None;
        }
        let s = disc.sqrt();
        // Numerically stable pair of roots.
        let qq = -(b + b.signum() * s);
        let (mut t_in, mut t_out) = if qq == 0.0 {
            (0.0, 0.0)
        } else {
            let (t1, t2) = (qq / a, c / qq);
            (t1.min(t2), t1.max(t2))
        };
        for f in &self.facets {
            let rate = f.normal.dot(&qd);
            let room = f.offset - f.normal.dot(&q0);
            if rate > 0.0 {
                t_out = t_out.min(room / rate);
            } else if rate < 0.0 {
                t_in = t_in.max(room / rate);
            } else if room < 0.0 {
                return None;
            }
            if t_in > t_out {
                return None;
            }
        }
        Some((t_in, t_out))
    }

    /// Outward unit normal at `p` (on the surface): of the facet or sphere patch `p` lies on.
    fn normal(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let q = self.m * (p - self.c);
        let mut g = q;
        let mut best = q.norm() - 1.0;
        for f in &self.facets {
            let v = f.normal.dot(&q) - f.offset;
            if v > best {
                best = v;
                g = f.normal;
            }
        }
        (self.m.transpose() * g).try_normalize(0.0).unwrap_or_else(|| Vector3::new(0.0, 0.0, -1.0))
    }
}

/// The map of a world offset from a rock's centre to its ellipsoid's unit sphere:
/// `diag(1/axes) · Rᵀ`.
fn unit_map(r: &Rock) -> Matrix3<f64> {
    Matrix3::from_diagonal(&r.semi_axes_m.map(|x| 1.0 / x)) * r.r_world_rock.transpose()
}

/// Facets for a rock whose highest point is `q_top` in unit-sphere coordinates.
fn draw_facets(rng: &mut ChaCha8Rng, count: u32, depth_max: f64, q_top: &Vector3<f64>) -> Vec<Facet> {
    (0..count)
        .map(|_| {
            // Uniform on the sphere.
            let z: f64 = rng.random_range(-1.0..=1.0);
            let phi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let r = (1.0 - z * z).max(0.0).sqrt();
            let normal = Vector3::new(r * phi.cos(), r * phi.sin(), z);
            let depth = rng.random_range(0.05..=depth_max.max(0.05));
            // Keep the top: the plane may pass through it, never below.
            let offset = (1.0 - depth).max(normal.dot(q_top));
            Facet { normal, offset }
        })
        .collect()
}

/// The rocks and their grid.
#[derive(Debug, Clone)]
pub(crate) struct RockField {
    pub rocks: Vec<Rock>,
    shapes: Vec<Shape>,
    grid: BucketGrid,
    /// Per cell, the highest rock top (elevation, metres) of the rocks it lists.
    cell_top: Vec<f64>,
    /// The highest rock top of all (elevation, metres).
    max_top: f64,
}

/// A rock hit: ray parameter and rock index.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RockHit {
    pub t: f64,
    pub index: usize,
}

/// Draws a diameter from `n(D) ∝ exp(−qD)/D²` on `[a, b]`: a `1/D²` proposal (inverse CDF)
/// accepted with probability `exp(−q (D − a))`.
fn sample_diameter(rng: &mut ChaCha8Rng, q: f64, a: f64, b: f64) -> f64 {
    for _ in 0..10_000 {
        let u: f64 = rng.random();
        let d = 1.0 / (1.0 / a - u * (1.0 / a - 1.0 / b));
        if rng.random::<f64>() < (-q * (d - a)).exp() {
            return d;
        }
    }
    a
}

struct Placer<'a> {
    cfg: &'a RockConfig,
    surface: &'a SurfaceConfig,
    ground: &'a dyn Fn(f64, f64) -> f64,
    height_ratio: Normal<f64>,
}

impl Placer<'_> {
    fn rock(&self, rng: &mut ChaCha8Rng, n: f64, e: f64, diameter_m: f64, is_landmark: bool) -> Rock {
        let aspect = rng.random_range(self.cfg.aspect_min..=1.0);
        let a = diameter_m / (1.0 + aspect);
        let b = aspect * a;
        let eta = self.height_ratio.sample(rng).clamp(0.15, 1.2);
        let h = eta * diameter_m;
        let c = h * rng.random_range(0.55..=1.0);
        let yaw: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let (sy, cy) = yaw.sin_cos();
        // Rock x, y horizontal, z up (world −Z); a proper rotation.
        let r0 = Matrix3::from_columns(&[
            Vector3::new(cy, sy, 0.0),
            Vector3::new(sy, -cy, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
        ]);
        let tilt = rng.random_range(0.0..=self.cfg.max_tilt_deg.to_radians());
        let tilt_az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(tilt_az.cos(), tilt_az.sin(), 0.0));
        let r_world_rock = Rotation3::from_axis_angle(&axis, tilt).matrix() * r0;
        let ground = (self.ground)(n, e);
        let center = Vector3::new(n, e, -(ground + h - c));
        let semi_axes_m = Vector3::new(a, b, c);
        // Highest point: c + Q⁻¹u / √(uᵀQ⁻¹u), Q⁻¹ = R diag(axes²) Rᵀ, u = up = −Z.
        let q_inv =
            r_world_rock * Matrix3::from_diagonal(&semi_axes_m.component_mul(&semi_axes_m)) * r_world_rock.transpose();
        let up = Vector3::new(0.0, 0.0, -1.0);
        let w = q_inv * up;
        let top = center + w / up.dot(&w).sqrt();
        let albedo = rng.random_range(self.surface.rock_albedo_min..=self.surface.rock_albedo_max);
        Rock {
            center,
            semi_axes_m,
            r_world_rock,
            diameter_m,
            height_m: -top.z - ground,
            top,
            albedo,
            is_landmark,
            facets: Vec::new(),
        }
    }
}

fn poisson(rng: &mut ChaCha8Rng, lambda: f64) -> usize {
    if lambda > 0.0 { Poisson::new(lambda).map(|p| p.sample(rng) as usize).unwrap_or(0) } else { 0 }
}

impl RockField {
    /// Places the rock field around `(center_north_m, center_east_m)` on `ground`.
    pub fn generate(
        cfg: &RockConfig,
        surface: &SurfaceConfig,
        ground: &dyn Fn(f64, f64) -> f64,
        rng: &mut ChaCha8Rng,
        landmark_rng: &mut ChaCha8Rng,
        facet_rng: &mut ChaCha8Rng,
    ) -> Result<Self, WorldError> {
        let k = cfg.k_fraction;
        let q = golombek_rapp_q(k);
        let pi = std::f64::consts::PI;
        let area_inner = pi * cfg.inner_radius_m.powi(2);
        let area_outer = pi * (cfg.outer_radius_m.powi(2) - cfg.inner_radius_m.powi(2));
        let lam_inner = area_inner * golombek_rapp_number_density(k, cfg.inner_min_diameter_m, cfg.max_diameter_m);
        let lam_outer = area_outer * golombek_rapp_number_density(k, cfg.outer_min_diameter_m, cfg.max_diameter_m);
        if lam_inner + lam_outer > MAX_OBJECTS || !(lam_inner + lam_outer).is_finite() {
            return Err(WorldError::TooMany {
                what: "rocks",
                count: lam_inner + lam_outer,
                limit: MAX_OBJECTS,
                field: if lam_inner > lam_outer { "rocks.inner_min_diameter_m" } else { "rocks.outer_min_diameter_m" },
            });
        }
        let placer = Placer {
            cfg,
            surface,
            ground,
            height_ratio: Normal::new(cfg.height_ratio_mean, cfg.height_ratio_sd).map_err(|_| {
                WorldError::OutOfRange {
                    field: "rocks.height_ratio_sd",
                    value: cfg.height_ratio_sd,
                    min: 0.0,
                    max: 1.0,
                }
            })?,
        };
        let (cn, ce) = (cfg.center_north_m, cfg.center_east_m);
        let mut rocks = Vec::new();
        for (lambda, r_lo, r_hi, d_min) in [
            (lam_inner, 0.0, cfg.inner_radius_m, cfg.inner_min_diameter_m),
            (lam_outer, cfg.inner_radius_m, cfg.outer_radius_m, cfg.outer_min_diameter_m),
        ] {
            let count = poisson(rng, lambda);
            rocks.reserve(count);
            for _ in 0..count {
                let u: f64 = rng.random();
                let r = (r_lo * r_lo + u * (r_hi * r_hi - r_lo * r_lo)).sqrt();
                let az: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                let d = sample_diameter(rng, q, d_min, cfg.max_diameter_m);
                rocks.push(placer.rock(rng, cn + r * az.cos(), ce + r * az.sin(), d, false));
            }
        }
        for _ in 0..cfg.landmark_count {
            let r = landmark_rng.random_range(cfg.landmark_distance_min_m..=cfg.landmark_distance_max_m);
            let az: f64 = landmark_rng.random_range(0.0..std::f64::consts::TAU);
            let d = landmark_rng.random_range(cfg.landmark_diameter_min_m..=cfg.landmark_diameter_max_m);
            rocks.push(placer.rock(landmark_rng, cn + r * az.cos(), ce + r * az.sin(), d, true));
        }
        for r in &mut rocks {
            let q_top = unit_map(r) * (r.top - r.center);
            r.facets = draw_facets(facet_rng, cfg.facet_count, cfg.facet_depth_max, &q_top);
        }
        let reach = cfg.outer_radius_m.max(cfg.landmark_distance_max_m)
            + 1.2 * cfg.landmark_diameter_max_m.max(cfg.max_diameter_m)
            + 1.0;
        let cell_m = (2.0 * reach / MAX_SIDE_CELLS).max(1.0);
        Self::from_rocks(rocks, GridSpec::around(cn, ce, reach, cell_m))
    }

    fn from_rocks(rocks: Vec<Rock>, spec: GridSpec) -> Result<Self, WorldError> {
        let shapes: Vec<Shape> =
            rocks.iter().map(|r| Shape { c: r.center, m: unit_map(r), facets: r.facets.clone() }).collect();
        let discs: Vec<(f64, f64, f64)> = rocks.iter().map(|r| (r.center.x, r.center.y, r.semi_axes_m.max())).collect();
        let grid = BucketGrid::build(spec, &discs, "rock grid entries", "rocks.outer_radius_m")?;
        let mut cell_top = vec![f64::NEG_INFINITY; grid.rows() * grid.cols()];
        for i in 0..grid.rows() {
            for j in 0..grid.cols() {
                cell_top[i * grid.cols() + j] =
                    grid.items(i, j).iter().map(|&k| -rocks[k as usize].top.z).fold(f64::NEG_INFINITY, f64::max);
            }
        }
        let max_top = cell_top.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Ok(Self { rocks, shapes, grid, cell_top, max_top })
    }

    /// Highest rock surface above `(n, e)` (elevation, metres), if a rock covers it.
    #[inline]
    pub fn top_elevation(&self, n: f64, e: f64) -> Option<(f64, usize)> {
        let o = Vector3::new(n, e, 0.0);
        let d = Vector3::new(0.0, 0.0, -1.0);
        let mut best: Option<(f64, usize)> = None;
        for &k in self.grid.items_at(n, e) {
            if let Some((_, t2)) = self.shapes[k as usize].roots(&o, &d)
                && best.is_none_or(|(b, _)| t2 > b)
            {
                best = Some((t2, k as usize));
            }
        }
        best
    }

    /// Outward unit normal of rock `index` at `p` (on its surface).
    pub fn normal(&self, index: usize, p: &Vector3<f64>) -> Vector3<f64> {
        self.shapes[index].normal(p)
    }

    /// Nearest rock hit of `o + t d` for `t ∈ [t_min, t_max]` (at `t_min` when the ray starts
    /// inside a rock), walking the grid cells the ray
    /// crosses (2-D DDA) and skipping cells whose rocks are all below the ray.
    pub fn cast(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_min: f64, t_max: f64) -> Option<RockHit> {
        let b = self.grid.bounds();
        // Clip to the grid box in the horizontal plane.
        let (mut t0, mut t1) = (t_min, t_max);
        for (p, v, lo, hi) in [(o.x, d.x, b.n0, b.n1), (o.y, d.y, b.e0, b.e1)] {
            if v.abs() < 1e-300 {
                if p < lo || p >= hi {
                    return None;
                }
            } else {
                let (ta, tb) = ((lo - p) / v, (hi - p) / v);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        // Clip to the slab below the highest rock top: a ray above it meets no rock.
        if d.z.abs() > 1e-300 {
            let t_top = (-self.max_top - o.z) / d.z;
            if d.z < 0.0 {
                t1 = t1.min(t_top);
            } else {
                t0 = t0.max(t_top);
            }
        } else if -o.z > self.max_top {
            return None;
        }
        if t0.is_nan() || t1.is_nan() || t0 > t1 {
            return None;
        }
        let cell = self.grid.cell_m();
        let p0 = o + d * t0;
        let rows = self.grid.rows() as i64;
        let cols = self.grid.cols() as i64;
        let mut i = (((p0.x - b.n0) / cell).floor() as i64).clamp(0, rows - 1);
        let mut j = (((p0.y - b.e0) / cell).floor() as i64).clamp(0, cols - 1);
        let axis = |v: f64, p: f64, idx: i64, origin: f64| -> (i64, f64, f64) {
            if v > 0.0 {
                (1, (origin + (idx + 1) as f64 * cell - p) / v, cell / v)
            } else if v < 0.0 {
                (-1, (origin + idx as f64 * cell - p) / v, -cell / v)
            } else {
                (0, f64::INFINITY, f64::INFINITY)
            }
        };
        let (si, mut ti, dti) = axis(d.x, o.x, i, b.n0);
        let (sj, mut tj, dtj) = axis(d.y, o.y, j, b.e0);
        let mut best: Option<RockHit> = None;
        let mut t_enter = t0;
        loop {
            let t_exit = ti.min(tj).min(t1);
            let c = i as usize * self.grid.cols() + j as usize;
            let up_min = (-(o.z + d.z * t_enter)).min(-(o.z + d.z * t_exit));
            if up_min <= self.cell_top[c] {
                for &k in self.grid.items(i as usize, j as usize) {
                    if let Some((ta, tb)) = self.shapes[k as usize].roots(o, d) {
                        // From inside a rock (ta ≤ t_min < tb) the hit is at t_min.
                        let t = ta.max(t_min);
                        if tb > t_min && t <= t_max && best.is_none_or(|h| t < h.t) {
                            best = Some(RockHit { t, index: k as usize });
                        }
                    }
                }
            }
            if let Some(h) = best
                && h.t <= t_exit
            {
                return best;
            }
            if t_exit >= t1 {
                return best;
            }
            if ti < tj {
                i += si;
                ti += dti;
            } else {
                j += sj;
                tj += dtj;
            }
            if i < 0 || j < 0 || i >= rows || j >= cols {
                return best;
            }
            t_enter = t_exit;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn field(k: f64, seed: u64) -> (RockConfig, RockField) {
        let cfg = RockConfig { k_fraction: k, landmark_count: 0, ..RockConfig::default() };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut lrng = ChaCha8Rng::seed_from_u64(seed + 100);
        let mut frng = ChaCha8Rng::seed_from_u64(seed + 200);
        let f =
            RockField::generate(&cfg, &SurfaceConfig::default(), &|_, _| 1.0, &mut rng, &mut lrng, &mut frng).unwrap();
        (cfg, f)
    }

    #[test]
    fn number_density_integral_matches_closed_form() {
        // ∫ 4kq e^{-qD}/(πD²) dD = (4kq/π) [e^{-qa}/a − e^{-qb}/b − q (E1(qa) − E1(qb))];
        // check against a brute-force midpoint sum instead of E1.
        let (k, a, b) = (0.1, 0.05, 2.0);
        let q = golombek_rapp_q(k);
        let n = 2_000_000;
        let h = (b - a) / f64::from(n);
        let brute: f64 = (0..n)
            .map(|i| {
                let d = a + h * (f64::from(i) + 0.5);
                4.0 * k * q * (-q * d).exp() / (std::f64::consts::PI * d * d) * h
            })
            .sum();
        let s = golombek_rapp_number_density(k, a, b);
        assert!((s / brute - 1.0).abs() < 1e-6, "{s} vs {brute}");
    }

    /// Measured cumulative fractional area against `k (e^{−q D0} − e^{−q Dmax})`.
    ///
    /// The area fraction is a compound-Poisson sum over rocks, so its variance is
    /// `(1/A) ∫_{D0}^{Dmax} (π D²/4)² n(D) dD = (1/A) ∫ (π D²/4) k q e^{−qD} dD`;
    /// each comparison allows 4 σ.
    #[test]
    fn rock_field_matches_golombek_rapp() {
        for k in [0.05, 0.15] {
            for seed in [1u64, 2] {
                let (cfg, f) = field(k, seed);
                let q = golombek_rapp_q(k);
                let pi = std::f64::consts::PI;
                for (d0, radius) in [
                    (0.05, cfg.inner_radius_m),
                    (0.1, cfg.inner_radius_m),
                    (0.2, cfg.inner_radius_m),
                    (0.3, cfg.outer_radius_m),
                    (0.5, cfg.outer_radius_m),
                    (1.0, cfg.outer_radius_m),
                    (1.5, cfg.outer_radius_m),
                ] {
                    let area = pi * radius * radius;
                    let measured: f64 = f
                        .rocks
                        .iter()
                        .filter(|r| r.diameter_m >= d0 && r.center.x.hypot(r.center.y) < radius)
                        .map(|r| pi * r.diameter_m.powi(2) / 4.0)
                        .sum::<f64>()
                        / area;
                    let model = golombek_rapp_area_fraction(k, d0, cfg.max_diameter_m);
                    let m = 20_000;
                    let h = (cfg.max_diameter_m - d0) / f64::from(m);
                    let var: f64 = (0..m)
                        .map(|i| {
                            let d = d0 + h * (f64::from(i) + 0.5);
                            pi * d * d / 4.0 * k * q * (-q * d).exp() * h
                        })
                        .sum::<f64>()
                        / area;
                    let sigma = var.sqrt();
                    assert!(
                        (measured - model).abs() < 4.0 * sigma,
                        "k {k} seed {seed} D0 {d0}: {measured} vs {model} (σ {sigma})"
                    );
                }
            }
        }
    }

    #[test]
    fn rocks_have_the_configured_shapes() {
        let (cfg, f) = field(0.1, 3);
        let n = f.rocks.len() as f64;
        assert!(n > 1000.0);
        let mean_ratio = f.rocks.iter().map(|r| r.height_m / r.diameter_m).sum::<f64>() / n;
        assert!((mean_ratio - cfg.height_ratio_mean).abs() < 0.03, "{mean_ratio}");
        for r in &f.rocks {
            assert!(r.diameter_m >= cfg.inner_min_diameter_m && r.diameter_m <= cfg.max_diameter_m);
            let rot = r.r_world_rock;
            assert!((rot.determinant() - 1.0).abs() < 1e-12);
            assert!((rot.transpose() * rot - Matrix3::identity()).norm() < 1e-12);
            assert!(r.height_m > 0.0 && -r.top.z > 1.0, "the rock stands on the ground");
            // The top is on the surface and the vertical query finds it.
            let (top, _) = f.top_elevation(r.top.x, r.top.y).unwrap();
            assert!(top + 1e-9 >= -r.top.z);
        }
    }

    /// Facets cut the envelope (a share of the surface is flat and the plan area shrinks) but
    /// leave a substantial block whose top is the envelope's.
    #[test]
    fn facets_make_angular_blocks_that_keep_their_top() {
        let (_, f) = field(0.1, 5);
        let (mut kept, mut envelope, mut flat, mut samples) = (0usize, 0usize, 0usize, 0usize);
        for (k, (rock, shape)) in f.rocks.iter().zip(&f.shapes).enumerate().take(300) {
            let smooth = Shape { facets: Vec::new(), ..shape.clone() };
            let reach = rock.semi_axes_m.max();
            let down = Vector3::new(0.0, 0.0, 1.0);
            for a in 0..16 {
                for b in 0..16 {
                    let o = rock.center
                        + Vector3::new(reach * (f64::from(a) / 7.5 - 1.0), reach * (f64::from(b) / 7.5 - 1.0), -10.0);
                    if smooth.roots(&o, &down).is_some() {
                        envelope += 1;
                    }
                    if let Some((t_in, _)) = shape.roots(&o, &down) {
                        kept += 1;
                        let n = shape.normal(&(o + down * t_in));
                        let q = shape.m * (o + down * t_in - shape.c);
                        samples += 1;
                        if (q.norm() - 1.0).abs() > 1e-9 {
                            flat += 1;
                            assert!(n.z < 0.0 || n.norm() > 0.99, "rock {k}: bad facet normal {n}");
                        }
                    }
                }
            }
            // The top is on the rock's surface.
            let (a, b) = shape.roots(&(rock.top - down * 5.0), &down).unwrap();
            assert!((a - 5.0).abs() < 1e-9 && b >= a, "rock {k}: top not on the surface ({a}, {b})");
        }
        let plan = kept as f64 / envelope as f64;
        let flat_share = flat as f64 / samples as f64;
        assert!(plan > 0.6 && plan < 0.97, "plan area ratio {plan}");
        assert!(flat_share > 0.3, "only {flat_share} of the seen surface is faceted");
    }

    #[test]
    fn ray_hits_the_nearest_rock_surface() {
        let (_, f) = field(0.1, 4);
        let r = &f.rocks[10];
        let o = r.top + Vector3::new(-3.0, 1.0, -2.0);
        let d = (r.top - o).normalize();
        let h = f.cast(&o, &d, 0.0, 100.0).unwrap();
        let p = o + d * h.t;
        // Whatever rock is hit first, the point is on its surface (the sphere or one of its
        // facets, inside all the others) and no nearer root exists.
        let s = &f.shapes[h.index];
        let q = s.m * (p - s.c);
        let on_sphere = (q.norm() - 1.0).abs() < 1e-9;
        let on_facet = s.facets.iter().any(|fc| (fc.normal.dot(&q) - fc.offset).abs() < 1e-9);
        assert!(on_sphere || on_facet, "hit point off the rock's surface");
        assert!(q.norm() <= 1.0 + 1e-9 && s.facets.iter().all(|fc| fc.normal.dot(&q) <= fc.offset + 1e-9));
        for (k, sh) in f.shapes.iter().enumerate() {
            if let Some((ta, _)) = sh.roots(&o, &d) {
                assert!(ta >= h.t - 1e-9 || ta <= 0.0, "rock {k} is nearer");
            }
        }
        assert!(h.t <= (r.top - o).norm() + 1e-9);
        // Straight up from above everything: nothing.
        assert!(f.cast(&o, &Vector3::new(0.0, 0.0, -1.0), 0.0, 100.0).is_none());
    }
}
