//! The wheels' slip measured by the converged steps around a failed one, and the failed step's
//! odometry corrected by it.
//!
//! Where VO fails (too few features or inliers: sand, mostly), the caller keeps the odometry
//! motion. In sand that motion is long by the slip, 10–50 % of the step. Slip wanders along a
//! drive (it follows the soil and the slope under the wheels): the converged steps just before
//! and after the failed one have measured it where it was, and the failed steps are where it was
//! worst as often as not (the rover digs in where the sand is loosest and most uniform). So the
//! failed step's odometry translation is corrected by the slip its two nearest converged
//! neighbours measured, interpolated along the drive — for slip that wanders like a random walk
//! and is measured far more precisely than it wanders, the smoother's estimate between two
//! measurements is their linear interpolation — per metre of odometry and in the earlier rover
//! frame (forward and lateral; the wheels have no vertical slip of their own, and VO's vertical
//! is its weakest axis):
//!
//! `t = t_odo + |t_odo| · s̃`, `s̃ = (d_a s_b + d_b s_a) / (d_a + d_b)` with `s = (t_vo − t_odo) /
//! |t_odo|` of the nearest converged step before (`s_b`, `d_b` metres of odometry away, centre to
//! centre) and after (`s_a`, `d_a`) in the same chain, among those that moved at least
//! [`SlipConfig::min_step_m`] by the wheels (a turn in place has no slip to measure), looked for
//! up to [`SlipConfig::neighbours`] converged steps away. With one side only, its value; with
//! fewer than [`SlipConfig::min_neighbours`] measuring steps among those looked at, none. A
//! nearest neighbour that differs from the median of its side's `neighbours` converged steps by
//! more than [`SlipConfig::outlier_per_metre`] is taken as a bad motion, and the side's median
//! replaces it. Without a correction the odometry stays as it is. The rotation is always
//! the odometry's (the gyros'). See `docs/notes/vo.md`, "Slip".

use nalgebra::{Isometry3, Vector2, Vector3};

/// One step of a VO chain, as the slip compensation sees it.
#[derive(Debug, Clone, Copy)]
pub struct ChainStep {
    /// The chain the step belongs to (steps of one chain are consecutive).
    pub chain: usize,
    /// The odometry motion `t_prev_next`.
    pub odometry: Isometry3<f64>,
    /// VO's motion where the step converged.
    pub vo: Option<Isometry3<f64>>,
}

/// Settings of [`compensated_odometry`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipConfig {
    /// Converged steps looked at on each side of a failed one, at most: the nearest that
    /// measures a slip is used, and the median of those measuring ones checks it.
    pub neighbours: usize,
    /// Largest difference of a nearest neighbour's slip from its side's median (forward and
    /// lateral together, per metre) before the median replaces it.
    pub outlier_per_metre: f64,
    /// Fewest converged steps measuring a slip among those looked at (both sides together)
    /// for any correction.
    pub min_neighbours: usize,
    /// Least odometry translation of a step that measures the slip, metres.
    pub min_step_m: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self { neighbours: 3, outlier_per_metre: 0.25, min_neighbours: 2, min_step_m: 0.2 }
    }
}

/// The slip a failed step is corrected by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    /// `(t_vo − t_odo) / |t_odo|`, forward and lateral (earlier rover frame), interpolated
    /// between the nearest converged neighbours.
    pub per_metre: Vector2<f64>,
    /// How many converged steps it came from (1 or 2 sides' values; a side replaced by its
    /// median counts its steps).
    pub from_steps: usize,
}

/// One side's slip: `(distance from the failed step's centre, metres of odometry; slip; steps it
/// came from; steps measuring a slip among those looked at)`.
fn side<'a>(
    steps: impl Iterator<Item = &'a ChainStep>,
    first_half_m: f64,
    cfg: &SlipConfig,
) -> Option<(f64, Vector2<f64>, usize, usize)> {
    let mut distance = first_half_m;
    let mut found: Vec<(f64, Vector2<f64>)> = Vec::new();
    let mut converged = 0;
    for s in steps {
        if converged >= cfg.neighbours.max(1) {
            break;
        }
        let n = s.odometry.translation.vector.norm();
        let centre = distance + 0.5 * n;
        distance += n;
        let Some(vo) = s.vo else { continue };
        converged += 1;
        if n.is_nan() || n < cfg.min_step_m {
            continue;
        }
        let d = (vo.translation.vector - s.odometry.translation.vector) / n;
        if d.x.is_finite() && d.y.is_finite() && centre.is_finite() {
            found.push((centre, Vector2::new(d.x, d.y)));
        }
    }
    let (centre, nearest) = *found.first()?;
    let median = |k: usize| {
        let mut v: Vec<f64> = found.iter().map(|s| s.1[k]).collect();
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
    };
    let med = Vector2::new(median(0), median(1));
    if found.len() >= 3 && (nearest - med).norm() > cfg.outlier_per_metre {
        Some((centre, med, found.len(), found.len()))
    } else {
        Some((centre, nearest, 1, found.len()))
    }
}

/// The slip measured around step `j` of `steps` (see the module docs), or `None` where fewer
/// than [`SlipConfig::min_neighbours`] converged neighbours measured one. `j` out of range gives `None`.
pub fn slip_around(steps: &[ChainStep], j: usize, cfg: &SlipConfig) -> Option<Slip> {
    let chain = steps.get(j)?.chain;
    let half = 0.5 * steps[j].odometry.translation.vector.norm();
    let half = if half.is_finite() { half } else { 0.0 };
    let before = side(steps[..j].iter().rev().take_while(|s| s.chain == chain), half, cfg);
    let after = side(steps[j + 1..].iter().take_while(|s| s.chain == chain), half, cfg);
    let seen = before.map_or(0, |b| b.3) + after.map_or(0, |a| a.3);
    if seen < cfg.min_neighbours.max(1) {
        return None;
    }
    match (before, after) {
        (Some((db, sb, nb, _)), Some((da, sa, na, _))) => {
            let w = if db + da > 0.0 { da / (db + da) } else { 0.5 };
            Some(Slip { per_metre: sb * w + sa * (1.0 - w), from_steps: nb + na })
        }
        (Some((_, s, n, _)), None) | (None, Some((_, s, n, _))) => Some(Slip { per_metre: s, from_steps: n }),
        (None, None) => None,
    }
}

/// `odometry` with its translation corrected by `slip` (the rotation kept).
pub fn apply_slip(odometry: &Isometry3<f64>, slip: &Slip) -> Isometry3<f64> {
    let t = odometry.translation.vector;
    let n = t.norm();
    let corrected = t + n * Vector3::new(slip.per_metre.x, slip.per_metre.y, 0.0);
    Isometry3::from_parts(corrected.into(), odometry.rotation)
}

/// For every step of `steps`, the motion to keep where VO failed: its odometry corrected by the
/// slip of its converged neighbours where they measured one (with the slip used), else the
/// odometry as it is. Converged steps get their own odometry (and `None`), unused by callers
/// that take VO's motion there.
pub fn compensated_odometry(steps: &[ChainStep], cfg: &SlipConfig) -> Vec<(Isometry3<f64>, Option<Slip>)> {
    steps
        .iter()
        .enumerate()
        .map(|(j, s)| {
            if s.vo.is_some() {
                return (s.odometry, None);
            }
            match slip_around(steps, j, cfg) {
                Some(slip) => (apply_slip(&s.odometry, &slip), Some(slip)),
                None => (s.odometry, None),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn step(chain: usize, odo: f64, vo: Option<(f64, f64)>) -> ChainStep {
        ChainStep {
            chain,
            odometry: Isometry3::translation(odo, 0.0, 0.0),
            vo: vo.map(|(x, y)| Isometry3::translation(x, y, 0.01)),
        }
    }

    #[test]
    fn a_failed_step_takes_the_slip_of_its_nearest_neighbours_interpolated() {
        // The slip grows along the drive, 0.1 per step from 0 (the wheels read 0.9 m per step):
        // the failed steps 3 and 4 take it interpolated between steps 2 and 5, not the median of
        // the drive around them.
        let slip_at = |k: usize| 0.1 * k as f64;
        let mut steps: Vec<ChainStep> =
            (0..8).map(|k| step(0, 0.9, Some((0.9 * (1.0 - slip_at(k)), 0.02 * k as f64)))).collect();
        steps[3].vo = None;
        steps[4].vo = None;
        let out = compensated_odometry(&steps, &SlipConfig::default());
        for k in [3, 4] {
            let (m, slip) = out[k];
            let slip = slip.unwrap();
            assert_eq!(slip.from_steps, 2);
            let t = m.translation.vector;
            let truth = 0.9 * (1.0 - slip_at(k));
            assert!((t.x - truth).abs() < 1e-12, "step {k}: {} against {truth}", t.x);
            assert!((t.y - 0.02 * k as f64).abs() < 1e-12 && t.z == 0.0, "{t}");
        }
        // Converged steps keep their odometry and no slip.
        assert!(out[0].1.is_none() && out[0].0 == steps[0].odometry);
    }

    #[test]
    fn a_nearest_neighbour_far_from_its_side_is_replaced_by_the_sides_median() {
        // The wheels read 0.9 m per step where the rover moved 0.75 m forward and 0.03 m right
        // (slip 1/6 forward); the step just before the failed one is a bad motion.
        let steps = vec![
            step(0, 0.9, Some((0.75, 0.03))),
            step(0, 0.9, Some((0.75, 0.03))),
            step(0, 0.9, Some((0.40, 0.20))),
            step(0, 0.9, None),
            step(0, 0.9, Some((0.75, 0.03))),
        ];
        let out = compensated_odometry(&steps, &SlipConfig::default());
        let (m, slip) = out[3];
        assert_eq!(slip.unwrap().from_steps, 4);
        let t = m.translation.vector;
        assert!((t.x - 0.75).abs() < 1e-12 && (t.y - 0.03).abs() < 1e-12, "{t}");
    }

    #[test]
    fn no_slip_is_taken_across_chains_or_from_turns_in_place() {
        let steps = vec![
            step(0, 0.9, Some((0.75, 0.0))),
            step(0, 0.9, Some((0.75, 0.0))),
            step(1, 0.0, Some((0.0, 0.0))),
            step(1, 0.9, None),
            step(1, 0.01, Some((0.2, 0.0))),
            step(2, 0.9, Some((0.75, 0.0))),
        ];
        let out = compensated_odometry(&steps, &SlipConfig::default());
        assert!(out[3].1.is_none(), "the neighbours in chain 1 did not move by the wheels");
        assert_eq!(out[3].0, steps[3].odometry);
        // One side is enough, with two measuring steps on it; one step is not, unless asked for.
        let steps = vec![step(0, 0.9, Some((0.70, 0.0))), step(0, 0.9, Some((0.75, 0.0))), step(0, 0.9, None)];
        let (m, slip) = compensated_odometry(&steps, &SlipConfig::default())[2];
        assert_eq!(slip.unwrap().from_steps, 1);
        assert!((m.translation.vector.x - 0.75).abs() < 1e-12);
        let steps = vec![step(0, 0.9, Some((0.75, 0.0))), step(0, 0.9, None)];
        assert!(compensated_odometry(&steps, &SlipConfig::default())[1].1.is_none());
        let one = SlipConfig { min_neighbours: 1, ..SlipConfig::default() };
        let (m, _) = compensated_odometry(&steps, &one)[1];
        assert!((m.translation.vector.x - 0.75).abs() < 1e-12);
        assert!(slip_around(&steps, 7, &one).is_none());
    }

    #[test]
    fn non_finite_motions_measure_no_slip() {
        let mut bad = step(0, 0.9, Some((0.75, 0.0)));
        bad.vo = Some(Isometry3::translation(f64::NAN, 0.0, 0.0));
        let steps = vec![bad, step(0, 0.9, None), bad];
        assert!(slip_around(&steps, 1, &SlipConfig::default()).is_none());
    }
}
