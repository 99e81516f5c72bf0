//! A multi-resolution elevation cache around a camera, for fast rendering.
//!
//! Casting a ray exactly against the procedural terrain costs ~40 µs (~17 octaves of noise and
//! craters, ≈ 0.5 µs a point). Around each camera position this cache samples the exact elevation
//! of the bare terrain on nested square grids — 2 cm cells over ±5 m, then 4× coarser and 4× wider
//! per level, out to ±5 km — with the maximum of every 16 × 16 block. Each grid lies on the global
//! lattice of its cell, so a grid moved with the camera (a VO step) copies the nodes it shares with
//! the last one and samples only the new ones. A ray marches through the grids (skipping whole
//! blocks it passes above, and the rest of a level once it rises above the level's highest block)
//! and, where it comes within a margin of the grid surface, the exact terrain takes over for that
//! short stretch: every terrain hit is still the exact procedural surface, with its exact normal
//! and albedo. The rocks are not in the grids: rays are cast against their exact 3-D shapes
//! (faceted ellipsoids, overhangs and all) through the world's rock grid, and the nearer of the two
//! hits is the surface seen. Shadow rays meet the rocks exactly and the terrain by its grids.
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::render::{RayScene, SurfaceHit};
use crate::world::World;

/// Cell of the finest level, metres.
pub const FINEST_CELL_M: f64 = 0.02;
/// Cells from the centre to the edge of each level.
const HALF_CELLS: usize = 256;
/// A level is kept for a camera that moved at most this fraction of its reach from its centre.
const REUSE_FRACTION: f64 = 1.0 / 16.0;
/// Number of levels (each 4× coarser and wider).
const LEVELS: usize = 6;
/// The grid's interpolation error is sampled on every this many cells each way.
const MARGIN_SAMPLE_STRIDE: usize = 8;
/// Cells per block side of the block maxima.
const BLOCK: usize = 16;
/// A shadow ray meets rocks from this far along it (its start lies on or just off a surface,
/// possibly a rock's own face), metres.
const ROCK_SHADOW_BIAS_M: f64 = 1e-3;

#[derive(Debug, Clone)]
struct Level {
    cell_m: f64,
    /// North and east of cell (0, 0).
    north0_m: f64,
    east0_m: f64,
    n: usize,
    h: Vec<f32>,
    nb: usize,
    block_max: Vec<f32>,
    /// The highest elevation of the whole grid (of its block maxima), metres.
    max_m: f64,
    /// Half-width usable for lookups (keeps a border of two cells), metres.
    reach_m: f64,
    /// How far above the grid's bilinear surface the exact terrain may stand, metres: twice the
    /// largest gap between them measured at the centres of every 8th cell each way, plus 2 mm,
    /// and never more than a cell.
    primary_margin_m: f64,
    /// The point the level is centred on (north, east), metres.
    centre: (f64, f64),
}

impl Level {
    /// The level of cell `cell_m` around `centre`, on the global lattice of that cell (node
    /// `(i, j)` at `(i·cell, j·cell)`), so that a level built anew near an `old` one of the same
    /// cell shares its nodes: those are copied from it (the same exact values, bit for bit) and
    /// only the others are sampled.
    fn build(world: &World, centre: (f64, f64), cell_m: f64, old: Option<&Level>) -> Self {
        let n = 2 * HALF_CELLS + 1;
        let i0 = (centre.0 / cell_m).round() as i64 - HALF_CELLS as i64;
        let j0 = (centre.1 / cell_m).round() as i64 - HALF_CELLS as i64;
        let north0 = i0 as f64 * cell_m;
        let east0 = j0 as f64 * cell_m;
        // The old level's node (i, j) of this one, where it has it.
        let old = old.filter(|o| o.cell_m == cell_m && o.n == n).map(|o| {
            let (oi0, oj0) = ((o.north0_m / cell_m).round() as i64, (o.east0_m / cell_m).round() as i64);
            (o, i0 - oi0, j0 - oj0)
        });
        let h: Vec<f32> = (0..n)
            .into_par_iter()
            .flat_map_iter(|i| {
                let north = (i0 + i as i64) as f64 * cell_m;
                (0..n).map(move |j| {
                    if let Some((o, di, dj)) = old {
                        let (oi, oj) = (i as i64 + di, j as i64 + dj);
                        if (0..n as i64).contains(&oi) && (0..n as i64).contains(&oj) {
                            return o.h[oi as usize * n + oj as usize];
                        }
                    }
                    let v = world.terrain_elevation_m(north, (j0 + j as i64) as f64 * cell_m);
                    if v.is_finite() { v as f32 } else { f32::NEG_INFINITY }
                })
            })
            .collect();
        let nb = n.div_ceil(BLOCK);
        let mut block_max = vec![f32::NEG_INFINITY; nb * nb];
        for i in 0..n {
            for j in 0..n {
                let b = (i / BLOCK) * nb + j / BLOCK;
                block_max[b] = block_max[b].max(h[i * n + j]);
            }
        }
        // Blocks must bound their bilinear patches, which reach one cell into the next block.
        let mut padded = block_max.clone();
        for bi in 0..nb {
            for bj in 0..nb {
                let mut m = block_max[bi * nb + bj];
                for (di, dj) in [(0usize, 1usize), (1, 0), (1, 1)] {
                    if bi + di < nb && bj + dj < nb {
                        m = m.max(block_max[(bi + di) * nb + bj + dj]);
                    }
                }
                padded[bi * nb + bj] = m;
            }
        }
        // The grid's interpolation error, sampled where bilinear interpolation is worst (cell
        // centres) on every 8th cell each way.
        let gap = (0..n - 1)
            .into_par_iter()
            .step_by(MARGIN_SAMPLE_STRIDE)
            .map(|i| {
                let north = north0 + (i as f64 + 0.5) * cell_m;
                (0..n - 1)
                    .step_by(MARGIN_SAMPLE_STRIDE)
                    .map(|j| {
                        let mean = 0.25
                            * (f64::from(h[i * n + j])
                                + f64::from(h[i * n + j + 1])
                                + f64::from(h[(i + 1) * n + j])
                                + f64::from(h[(i + 1) * n + j + 1]));
                        let exact = world.terrain_elevation_m(north, east0 + (j as f64 + 0.5) * cell_m);
                        let d = exact - mean;
                        if d.is_finite() { d.abs() } else { 0.0 }
                    })
                    .fold(0.0, f64::max)
            })
            .reduce(|| 0.0, f64::max);
        let max_m = padded.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        Self {
            cell_m,
            max_m: f64::from(max_m),
            north0_m: north0,
            east0_m: east0,
            n,
            h,
            nb,
            block_max: padded,
            reach_m: (HALF_CELLS as f64 - 2.0) * cell_m,
            primary_margin_m: (2.0 * gap + 0.002).min(cell_m),
            centre: (north0 + HALF_CELLS as f64 * cell_m, east0 + HALF_CELLS as f64 * cell_m),
        }
    }

    fn height(&self, north: f64, east: f64) -> f64 {
        let x = (north - self.north0_m) / self.cell_m;
        let y = (east - self.east0_m) / self.cell_m;
        let (i, j) = (x.floor().clamp(0.0, (self.n - 2) as f64), y.floor().clamp(0.0, (self.n - 2) as f64));
        let (fi, fj) = (x - i, y - j);
        let (i, j) = (i as usize, j as usize);
        let v = |a: usize, b: usize| f64::from(self.h[a * self.n + b]);
        let top = v(i, j) * (1.0 - fj) + v(i, j + 1) * fj;
        let bottom = v(i + 1, j) * (1.0 - fj) + v(i + 1, j + 1) * fj;
        top * (1.0 - fi) + bottom * fi
    }

    /// Maximum elevation of the block holding (north, east) and the ray distance to its exit.
    fn block(&self, north: f64, east: f64, p: &Vector3<f64>, d: &Vector3<f64>) -> (f64, f64) {
        let x = (north - self.north0_m) / self.cell_m;
        let y = (east - self.east0_m) / self.cell_m;
        let (bi, bj) = ((x / BLOCK as f64).floor(), (y / BLOCK as f64).floor());
        let (bi_u, bj_u) = ((bi.max(0.0) as usize).min(self.nb - 1), (bj.max(0.0) as usize).min(self.nb - 1));
        let max = f64::from(self.block_max[bi_u * self.nb + bj_u]);
        let size = BLOCK as f64 * self.cell_m;
        let n_lo = self.north0_m + bi * size;
        let e_lo = self.east0_m + bj * size;
        (max, slab_exit(p.x, d.x, n_lo, n_lo + size).min(slab_exit(p.y, d.y, e_lo, e_lo + size)).max(0.0))
    }

    /// The ray distance from `p` along `d` to where it leaves the square this level serves
    /// (infinite for a vertical ray).
    fn exit(&self, p: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        let (r, (cn, ce)) = (self.reach_m, self.centre);
        slab_exit(p.x, d.x, cn - r, cn + r).min(slab_exit(p.y, d.y, ce - r, ce + r)).max(0.0)
    }
}

/// Distance along a ray at `pos`, moving at `dir` along one axis, to where it leaves `[lo, hi]`
/// on that axis (infinite when it does not move along it).
#[inline]
fn slab_exit(pos: f64, dir: f64, lo: f64, hi: f64) -> f64 {
    if dir > 1e-12 {
        (hi - pos) / dir
    } else if dir < -1e-12 {
        (lo - pos) / dir
    } else {
        f64::INFINITY
    }
}

/// The world seen from one place, for rendering.
pub struct CachedScene<'a> {
    world: &'a World,
    levels: Vec<Level>,
}

impl<'a> CachedScene<'a> {
    /// Builds the grids around (north, east).
    pub fn new(world: &'a World, north_m: f64, east_m: f64) -> Self {
        let levels = (0..LEVELS)
            .map(|k| Level::build(world, (north_m, east_m), FINEST_CELL_M * 4f64.powi(k as i32), None))
            .collect();
        Self { world, levels }
    }

    /// The grids around (north, east), keeping those of `self` whose centre is within
    /// [`REUSE_FRACTION`] of their reach of it (the coarse levels, for a camera that moved a few
    /// metres) and building the others anew. Each level is still the exact terrain sampled on its
    /// own grid; only which grid serves a point far out changes.
    #[must_use]
    pub fn moved_to(self, north_m: f64, east_m: f64) -> Self {
        let world = self.world;
        let levels = self
            .levels
            .into_iter()
            .map(|l| {
                let moved = (l.centre.0 - north_m).abs().max((l.centre.1 - east_m).abs());
                if moved <= REUSE_FRACTION * l.reach_m {
                    l
                } else {
                    Level::build(world, (north_m, east_m), l.cell_m, Some(&l))
                }
            })
            .collect();
        Self { world, levels }
    }

    fn level_at(&self, p: &Vector3<f64>) -> Option<&Level> {
        self.levels.iter().find(|l| (p.x - l.centre.0).abs().max((p.y - l.centre.1).abs()) < l.reach_m)
    }

    /// Marches the ray from `t0` through the grids; returns the first stretch `[a, b]` of the ray
    /// where it dips below the grid surface plus a margin: `Some(c)`, `c` cells (`c` < 0 asks
    /// for a clear dip below it); `None`, each level's own bound of how far the exact terrain may
    /// stand above it.
    fn march(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t0: f64,
        max_range_m: f64,
        margin: Option<f64>,
    ) -> Option<(f64, f64)> {
        let mut t = t0;
        let mut guard = 0;
        while t < max_range_m && guard < 400_000 {
            guard += 1;
            let p = origin + dir * t;
            let level = self.level_at(&p)?;
            let up = -p.z;
            let (block_max, block_exit) = level.block(p.x, p.y, &p, dir);
            let m = margin.map_or(level.primary_margin_m, |c| c * level.cell_m);
            // A ray that does not descend, above the highest block of the whole level, stays
            // above every block of it: on to the next level at once (or out of the world) rather
            // than block by block. Shadow rays and the sky are most of the steps otherwise.
            if dir.z <= 0.0 && up > level.max_m + m.max(0.0) + level.cell_m {
                let exit = level.exit(&p, dir);
                if !exit.is_finite() {
                    return None;
                }
                t += exit + 0.01 * level.cell_m;
                continue;
            }
            // Above the whole block, and still above it where the ray leaves the block?
            let up_at_exit = up - dir.z * block_exit;
            if up.min(up_at_exit) > block_max + m.max(0.0) + level.cell_m {
                t += block_exit + 0.01 * level.cell_m;
                continue;
            }
            let step = level.cell_m;
            let next = origin + dir * (t + step);
            if (-next.z) - level.height(next.x, next.y) < m || up - level.height(p.x, p.y) < m {
                return Some((t, (t + step).min(max_range_m)));
            }
            t += step;
        }
        None
    }

    /// `up(t) − elevation(t)` along the ray, exact, of the bare terrain (rocks excluded).
    fn clearance(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t: f64) -> f64 {
        let p = origin + dir * t;
        -p.z - self.world.terrain_elevation_m(p.x, p.y)
    }
}

/// Samples per stretch before bisection.
const STRETCH_SAMPLES: usize = 2;
/// A hit whose exact clearance is within this of the surface is located, metres.
const CLEARANCE_RESOLUTION_M: f64 = 2e-6;
/// A hit is located along its ray to this, metres, or to this fraction of its distance when
/// that is larger (2·10⁻⁵ of the range is a fortieth of a full-resolution Navcam pixel's
/// footprint there).
const HIT_RESOLUTION_M: f64 = 1e-4;
const HIT_RESOLUTION_OF_RANGE: f64 = 2e-5;
/// Bisection steps at most (a 20 m stretch of the coarsest level needs 18).
const MAX_BISECTIONS: usize = 40;

impl CachedScene<'_> {
    /// A terrain hit at `t` along the ray, its normal and albedo prefiltered over the footprint of
    /// a cone of `spread_rad`: `t · spread`, widened by `1/√|d_z|` for the foreshortening of
    /// near-horizontal ground seen at a grazing angle (the geometric mean of the footprint's two
    /// axes).
    fn terrain_hit(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t: f64, spread_rad: f64) -> SurfaceHit {
        let point = origin + dir * t;
        let footprint = t * spread_rad / dir.z.abs().max(0.05).sqrt();
        let (normal, albedo) = self.world.terrain_seen(point.x, point.y, footprint);
        SurfaceHit { point, normal, albedo, distance_m: t, rock: None }
    }

    /// The nearest surface along the ray: the terrain's first crossing or the first rock the ray
    /// enters before it, whichever is nearer. A rock's face keeps its exact normal (faces are
    /// smooth at pixel scale); its albedo texture is band-limited to the footprint `t · spread`.
    fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max_range_m: f64, spread_rad: f64) -> Option<SurfaceHit> {
        let terrain = self.cast_terrain(origin, dir, max_range_m);
        let limit = terrain.unwrap_or(max_range_m);
        if let Some((t, k)) = self.world.cast_rocks(origin, dir, 0.0, limit)
            && let Some(hit) = self.rock_hit(origin, dir, t, k, spread_rad)
        {
            return Some(hit);
        }
        terrain.map(|t| self.terrain_hit(origin, dir, t, spread_rad))
    }

    fn rock_hit(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t: f64,
        k: usize,
        spread_rad: f64,
    ) -> Option<SurfaceHit> {
        let point = origin + dir * t;
        let (normal, albedo) = self.world.rock_seen(k, &point, t * spread_rad)?;
        Some(SurfaceHit { point, normal, albedo, distance_m: t, rock: Some(k) })
    }

    /// Distance along the ray to its first crossing of the bare terrain, located to
    /// [`HIT_RESOLUTION_M`] or [`HIT_RESOLUTION_OF_RANGE`] of the range, whichever is larger.
    /// The location does not depend on the cone the ray stands for (only the shading is
    /// prefiltered over it), so a render's centre rays are also the true range image.
    fn cast_terrain(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max_range_m: f64) -> Option<f64> {
        let mut t = 0.0;
        // The farthest exact sample taken so far, all of whose predecessors were clear: a ray that
        // grazes the surface over many cells re-enters stretches that overlap the last one.
        let mut last_clear: Option<(f64, f64)> = None;
        while t < max_range_m {
            let (a, b) = self.march(origin, dir, t, max_range_m, None)?;
            // The exact surface near the grid: find its first crossing in [a − cell, b].
            let cell = b - a;
            let lo0 = (a - cell).max(0.0);
            let mut prev = match last_clear {
                Some((tc, c)) if tc >= lo0 && tc <= b => (tc, c),
                _ => (lo0, self.clearance(origin, dir, lo0)),
            };
            let lo0 = prev.0;
            if prev.1 <= 0.0 {
                // Started at or below the surface: report it there.
                return Some(lo0);
            }
            let mut bracket = None;
            // Samples at most one cell apart over what is left of the stretch.
            let samples = (((b - lo0) / cell).ceil() as usize).clamp(1, STRETCH_SAMPLES);
            for k in 1..=samples {
                let tk = lo0 + (b - lo0) * k as f64 / samples as f64;
                let ck = self.clearance(origin, dir, tk);
                if ck <= 0.0 {
                    bracket = Some((prev, (tk, ck)));
                    break;
                }
                prev = (tk, ck);
            }
            last_clear = Some(prev);
            if let Some(((mut lo, mut f_lo), (mut hi, mut f_hi))) = bracket {
                let resolution = HIT_RESOLUTION_M.max(HIT_RESOLUTION_OF_RANGE * lo);
                // Illinois regula falsi: a few evaluations on smooth ground, and never worse than
                // bisection at a step (a rock's flank), which it falls back to.
                let mut side = 0i8;
                let mut last = hi;
                // The clearances at the bracket's ends as measured (Illinois scales them).
                let (mut g_lo, mut g_hi) = (f_lo, f_hi);
                for _ in 0..MAX_BISECTIONS {
                    if hi - lo < resolution {
                        break;
                    }
                    let secant = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
                    let width = hi - lo;
                    let t =
                        if secant > lo + 0.01 * width && secant < hi - 0.01 * width { secant } else { 0.5 * (lo + hi) };
                    let f = self.clearance(origin, dir, t);
                    last = t;
                    if f > 0.0 {
                        (lo, f_lo, g_lo) = (t, f, f);
                        if side == 1 {
                            f_hi *= 0.5;
                        }
                        side = 1;
                    } else {
                        (hi, f_hi, g_hi) = (t, f, f);
                        if side == -1 {
                            f_lo *= 0.5;
                        }
                        side = -1;
                    }
                    if f.abs() < CLEARANCE_RESOLUTION_M {
                        break;
                    }
                    // Regula falsi closes in on the crossing from one side: when the bracket's
                    // slope puts it within a quarter of the resolution of `t`, a probe half the
                    // resolution beyond `t` usually closes the bracket to within the resolution.
                    let slope = (g_lo - g_hi) / (hi - lo);
                    if hi - lo >= resolution && f.abs() < 0.25 * resolution * slope {
                        let probe = if f > 0.0 { t + 0.5 * resolution } else { t - 0.5 * resolution };
                        if probe > lo && probe < hi {
                            let fp = self.clearance(origin, dir, probe);
                            last = probe;
                            if fp > 0.0 {
                                (lo, f_lo, g_lo) = (probe, fp, fp);
                            } else {
                                (hi, f_hi, g_hi) = (probe, fp, fp);
                            }
                        }
                    }
                }
                return Some(if hi - lo < resolution { hi } else { last });
            }
            t = b;
        }
        None
    }
}

impl RayScene for CachedScene<'_> {
    fn cast_ray(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, max_range_m: f64) -> Option<SurfaceHit> {
        self.cast(origin, dir, max_range_m, 0.0)
    }

    fn cast_ray_seen(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_range_m: f64,
        spread_rad: f64,
    ) -> Option<SurfaceHit> {
        self.cast(origin, dir, max_range_m, spread_rad)
    }

    fn occluded(&self, point: &Vector3<f64>, dir: &Vector3<f64>, max_range_m: f64) -> bool {
        // The rocks exactly (pebbles included), then the terrain's grids: a clear dip of the ray
        // below the grid surface is a shadow.
        self.world.cast_rocks(point, dir, ROCK_SHADOW_BIAS_M, max_range_m).is_some()
            || self.march(point, dir, 0.0, max_range_m, Some(-0.5)).is_some()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::scenario::{Scenario, derive_seed, seeds};

    #[test]
    fn a_level_built_from_a_nearby_one_is_the_level_built_afresh() {
        let s = Scenario::load("quick").unwrap();
        let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
        let cell = FINEST_CELL_M;
        let old = Level::build(&world, (0.3, -0.2), cell, None);
        // 0.75 m on (a VO step): most nodes are the old level's, the rest sampled anew.
        let reused = Level::build(&world, (0.9, 0.25), cell, Some(&old));
        let fresh = Level::build(&world, (0.9, 0.25), cell, None);
        assert_eq!((reused.north0_m, reused.east0_m), (fresh.north0_m, fresh.east0_m));
        assert!(reused.h.iter().zip(&fresh.h).all(|(a, b)| a.to_bits() == b.to_bits()), "grids differ");
        assert_eq!(reused.block_max, fresh.block_max);
        assert_eq!(reused.primary_margin_m.to_bits(), fresh.primary_margin_m.to_bits());
        // The grid is on the lattice of its cell, centred within half a cell of the place asked.
        assert!((fresh.centre.0 - 0.9).abs() <= 0.5 * cell && (fresh.centre.1 - 0.25).abs() <= 0.5 * cell);
        assert!((fresh.north0_m / cell - (fresh.north0_m / cell).round()).abs() < 1e-9);
        // A level of another cell size shares nothing and is built afresh.
        let other = Level::build(&world, (0.9, 0.25), 4.0 * cell, Some(&old));
        let other_fresh = Level::build(&world, (0.9, 0.25), 4.0 * cell, None);
        assert!(other.h.iter().zip(&other_fresh.h).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn a_ray_rising_above_every_level_leaves_the_world_without_a_hit() {
        let s = Scenario::load("quick").unwrap();
        let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
        let scene = CachedScene::new(&world, 0.0, 0.0);
        let top = scene.levels.iter().map(|l| l.max_m).fold(f64::NEG_INFINITY, f64::max);
        // Straight up from above the highest terrain of the grids, and slanting up from the mast.
        let above = Vector3::new(0.0, 0.0, -(top + 1.0));
        assert!(scene.march(&above, &Vector3::new(0.0, 0.0, -1.0), 0.0, 1e4, None).is_none());
        let mast = Vector3::new(0.0, 0.0, -world.terrain_elevation_m(0.0, 0.0) - 1.5);
        let up = Vector3::new(0.6, 0.3, -0.5).normalize();
        assert!(scene.march(&mast, &up, 0.0, 1e4, None).is_none());
        // The same ray turned down meets the ground near the mast.
        let down = Vector3::new(0.6, 0.3, 0.5).normalize();
        let hit = scene.cast_terrain(&mast, &down, 1e4).unwrap();
        assert!(hit > 1.0 && hit < 4.0, "hit at {hit} m");
    }
}
