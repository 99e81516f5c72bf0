//! Ray casting against the procedural surface, exact to the surface (not to a mesh).
//!
//! Terrain: conservative sphere tracing on the height field with levels of detail. At level
//! `l` the terrain is the relief cut at a wavelength plus everything else; the octaves left out
//! are bounded by `R_l`, and every term has a slope bound `S` valid within the current crater
//! grid cell and away from hills the point is not on. With `g = z_up(t) − h_l(t) − R_l > 0` the
//! ray is above the true surface, and it stays above for a step
//! `Δt = g / (S · |d_h| + max(0, −d_up))` (clipped to the cell), so no crossing is skipped.
//! When `g` gets small the level is refined; at full detail (`R = 0`) the first sign change of
//! `f(t) = z_up(t) − h(t)` is bracketed and refined by the Illinois (regula falsi) method to
//! 10 µm along the ray. Rocks are ellipsoids, intersected analytically on a grid walked by DDA
//! up to the terrain hit. The nearest hit wins.

use nalgebra::Vector3;

use super::World;

/// Width along the ray of the final bracket, metres.
const BRACKET_TOLERANCE_M: f64 = 1e-5;
/// Vertical gap to the surface at which the full-detail search steps by probes, metres.
const NEAR_SURFACE_M: f64 = 5e-4;
/// Probe step at full detail near the surface, metres (details thinner than this at a
/// vertical gap under `NEAR_SURFACE_M` may be stepped over).
const PROBE_STEP_M: f64 = 2.5e-4;
/// Nudge past a cell boundary, metres.
const CELL_NUDGE_M: f64 = 1e-6;
/// Largest number of marching steps of one ray.
const MAX_STEPS: usize = 200_000;
/// A shadow ray starts this far from its point, metres, so that it does not find the point's
/// own surface.
pub const SHADOW_BIAS_M: f64 = 5e-3;

/// The nearest intersection of a ray with the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// The point hit, world frame.
    pub point: Vector3<f64>,
    /// Outward (upward for terrain) unit normal there, world frame.
    pub normal: Vector3<f64>,
    /// Distance from the ray origin, metres.
    pub distance_m: f64,
    /// Lambert albedo there.
    pub albedo: f64,
    /// Whether a rock was hit (else the terrain).
    pub is_rock: bool,
    /// Index of the rock in [`World::rocks`] when a rock was hit.
    pub rock_index: Option<usize>,
}

/// Per-ray horizontal windows during which the ray is over a hill.
struct HillSpans {
    spans: Vec<(f64, f64, f64)>,
}

impl HillSpans {
    fn new(world: &World, o: &Vector3<f64>, d: &Vector3<f64>) -> Self {
        let a = d.x * d.x + d.y * d.y;
        let spans = world
            .terrain
            .hills
            .iter()
            .filter_map(|h| {
                let (pn, pe) = (o.x - h.north_m, o.y - h.east_m);
                let c = pn * pn + pe * pe - h.radius_major_m * h.radius_major_m;
                if a <= 0.0 {
                    return (c <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY, h.height_m));
                }
                let b = pn * d.x + pe * d.y;
                let disc = b * b - a * c;
                (disc >= 0.0).then(|| {
                    let s = disc.sqrt();
                    ((-b - s) / a, (-b + s) / a, h.height_m)
                })
            })
            .collect();
        Self { spans }
    }

    /// Sum of the heights of hills the ray can still be over at parameter `t` or later.
    fn height_ahead(&self, t: f64) -> f64 {
        self.spans.iter().filter(|s| s.1 >= t).map(|s| s.2).sum()
    }
}

impl World {
    /// First crossing of `o + t d` (`d` a unit vector) with the bare terrain for
    /// `t ∈ [t_start, t_end]`; `Some(t_start)` if the ray starts below the surface.
    pub(crate) fn march_terrain(&self, o: &Vector3<f64>, d: &Vector3<f64>, t_start: f64, t_end: f64) -> Option<f64> {
        let terrain = &self.terrain;
        let finest = terrain.finest();
        let dh = d.x.hypot(d.y);
        let descent = d.z.max(0.0);
        let rising = d.z <= 0.0;
        let hills = HillSpans::new(self, o, d);
        let ceiling = terrain.height_bound_no_hills_m;
        let mut t = t_start;
        // Skip straight to the slab that can hold terrain.
        let top = ceiling + hills.height_ahead(t);
        let up0 = -(o.z + d.z * t);
        if up0 > top {
            if rising {
                return None;
            }
            t = t.max((up0 - top) / d.z);
        }
        let mut level = 0;
        let mut t_safe = t;
        for _ in 0..MAX_STEPS {
            if t > t_end {
                return None;
            }
            let p = o + d * t;
            let up = -p.z;
            if rising && up > ceiling + hills.height_ahead(t) {
                return None;
            }
            let s = terrain.sample(p.x, p.y, level);
            let residual = terrain.levels[level].residual_m;
            let gap = up - s.height_m - residual;
            let rate = s.slope_bound * dh + descent;
            let mut step = if rate > 0.0 { gap.max(0.0) / rate } else { f64::INFINITY };
            if dh > 0.0 {
                let mut limit = s.free_radius_m / dh;
                if let Some(c) = s.cell {
                    limit = limit.min(c.exit_t(p.x, p.y, d.x, d.y) + CELL_NUDGE_M / dh);
                }
                step = step.min(limit.max(CELL_NUDGE_M));
            }
            if gap > NEAR_SURFACE_M {
                t_safe = t;
                if level > 0 && gap > 4.0 * terrain.levels[level - 1].residual_m {
                    level -= 1;
                }
                t += step.min(t_end - t + CELL_NUDGE_M).max(CELL_NUDGE_M);
                continue;
            }
            if level < finest {
                level += 1;
                continue;
            }
            if gap <= 0.0 {
                if t <= t_start {
                    return Some(t_start);
                }
                return Some(self.refine_crossing(o, d, t_safe, t));
            }
            // Within NEAR_SURFACE_M above the surface: probe ahead.
            t_safe = t;
            t += step.max(PROBE_STEP_M);
        }
        None
    }

    /// `f(t) = z_up − h` at full detail.
    #[inline]
    fn gap_full(&self, o: &Vector3<f64>, d: &Vector3<f64>, t: f64) -> f64 {
        let p = o + d * t;
        -p.z - self.terrain.height(p.x, p.y)
    }

    /// Root of `f` in `[a, b]` with `f(a) > 0 ≥ f(b)` (Illinois method), to
    /// [`BRACKET_TOLERANCE_M`].
    fn refine_crossing(&self, o: &Vector3<f64>, d: &Vector3<f64>, a: f64, b: f64) -> f64 {
        let (mut a, mut b) = (a, b);
        let mut fa = self.gap_full(o, d, a);
        let mut fb = self.gap_full(o, d, b);
        if fa.is_nan() || fa <= 0.0 {
            return a;
        }
        let mut side = 0i8;
        for iter in 0..200 {
            if b - a < BRACKET_TOLERANCE_M {
                break;
            }
            let mut m = if iter % 4 == 3 { 0.5 * (a + b) } else { b - fb * (b - a) / (fb - fa) };
            if !(m > a && m < b) {
                m = 0.5 * (a + b);
            }
            let fm = self.gap_full(o, d, m);
            if fm.abs() < 1e-8 {
                return m;
            }
            if fm > 0.0 {
                a = m;
                fa = fm;
                if side == 1 {
                    fb *= 0.5;
                }
                side = 1;
            } else {
                b = m;
                fb = fm;
                if side == -1 {
                    fa *= 0.5;
                }
                side = -1;
            }
        }
        // Linear interpolation inside the final bracket.
        let fa_true = self.gap_full(o, d, a);
        let fb_true = self.gap_full(o, d, b);
        let w = fa_true / (fa_true - fb_true);
        if w.is_finite() { a + w.clamp(0.0, 1.0) * (b - a) } else { b }
    }

    /// The nearest intersection of the ray `origin + t · dir` (`dir` need not be unit) with the
    /// surface, rocks included, within `max_range_m`; `None` for the sky, a zero or non-finite
    /// direction, or a non-finite origin.
    pub fn cast_ray(&self, origin: Vector3<f64>, dir: Vector3<f64>, max_range_m: f64) -> Option<Hit> {
        let len = dir.norm();
        let finite = len.is_finite() && origin.iter().all(|x| x.is_finite());
        if !finite || len <= 0.0 || max_range_m.is_nan() || max_range_m <= 0.0 {
            return None;
        }
        let d = dir / len;
        let t_terrain = self.march_terrain(&origin, &d, 0.0, max_range_m);
        let t_lim = t_terrain.unwrap_or(max_range_m);
        if let Some(h) = self.rocks.cast(&origin, &d, 0.0, t_lim) {
            let point = origin + d * h.t;
            let rock = &self.rocks.rocks[h.index];
            return Some(Hit {
                point,
                normal: self.rocks.normal(h.index, &point),
                distance_m: h.t,
                albedo: self.surface.rock_albedo(rock.albedo, &point),
                is_rock: true,
                rock_index: Some(h.index),
            });
        }
        let t = t_terrain?;
        let point = origin + d * t;
        Some(Hit {
            point,
            normal: self.terrain_normal(point.x, point.y),
            distance_m: t,
            albedo: self.surface.soil_albedo(point.x, point.y, self.tone_mix(point.x, point.y)),
            is_rock: false,
            rock_index: None,
        })
    }

    /// Whether the segment from `point` toward `sun_dir` (need not be unit) meets the surface
    /// (terrain or a rock) within `max_range_m`, starting [`SHADOW_BIAS_M`] from `point`.
    /// A zero or non-finite direction counts as occluded (no light from nowhere).
    pub fn occluded(&self, point: Vector3<f64>, sun_dir: Vector3<f64>, max_range_m: f64) -> bool {
        let len = sun_dir.norm();
        let finite = len.is_finite() && point.iter().all(|x| x.is_finite());
        if !finite || len <= 0.0 {
            return true;
        }
        if max_range_m.is_nan() || max_range_m <= SHADOW_BIAS_M {
            return false;
        }
        let d = sun_dir / len;
        self.rocks.cast(&point, &d, SHADOW_BIAS_M, max_range_m).is_some()
            || self.march_terrain(&point, &d, SHADOW_BIAS_M, max_range_m).is_some()
    }
}
