//! The wheels' slip measured by the converged steps around a failed one, and the failed step's
//! odometry corrected by it.
//!
//! Where VO fails (too few features or inliers: sand, mostly), the caller keeps the odometry
//! motion. In sand that motion is long by the slip, 10–20 % of the step, and the slip changes
//! slowly along a drive: the converged steps just before and after the failed one have measured
//! it. So the failed step's odometry translation is corrected by the slip those neighbours saw,
//! per metre of odometry and in the earlier rover frame (forward and lateral; the wheels have no
//! vertical slip of their own, and VO's vertical is its weakest axis):
//!
//! `t = t_odo + |t_odo| · s̃`, `s̃` the componentwise median of `(t_vo,k − t_odo,k) / |t_odo,k|`
//! over up to [`SlipConfig::neighbours`] converged steps on each side in the same chain, those
//! that moved at least [`SlipConfig::min_step_m`] by the wheels (a turn in place has no slip to
//! measure). With fewer than [`SlipConfig::min_neighbours`] such steps the odometry stays as it
//! is. The rotation is always the odometry's (the gyros'). See `docs/notes/vo.md`, "Slip".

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
    /// Converged steps taken on each side of a failed one, at most.
    pub neighbours: usize,
    /// Fewest converged steps (both sides together) the slip is taken from.
    pub min_neighbours: usize,
    /// Least odometry translation of a step that measures the slip, metres.
    pub min_step_m: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self { neighbours: 3, min_neighbours: 2, min_step_m: 0.2 }
    }
}

/// The slip a failed step is corrected by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    /// `(t_vo − t_odo) / |t_odo|`, forward and lateral (earlier rover frame), the neighbours'
    /// median.
    pub per_metre: Vector2<f64>,
    /// How many converged steps it came from.
    pub from_steps: usize,
}

/// The slip measured around step `j` of `steps` (see the module docs), or `None` where too few
/// converged neighbours moved. `j` out of range gives `None`.
pub fn slip_around(steps: &[ChainStep], j: usize, cfg: &SlipConfig) -> Option<Slip> {
    let chain = steps.get(j)?.chain;
    let measures = |s: &ChainStep| -> Option<Vector2<f64>> {
        let vo = s.vo?;
        let t_odo = s.odometry.translation.vector;
        let n = t_odo.norm();
        if n.is_nan() || n < cfg.min_step_m {
            return None;
        }
        let d = (vo.translation.vector - t_odo) / n;
        (d.x.is_finite() && d.y.is_finite()).then(|| Vector2::new(d.x, d.y))
    };
    let before = steps[..j].iter().rev().take_while(|s| s.chain == chain).filter_map(measures).take(cfg.neighbours);
    let after = steps[j + 1..].iter().take_while(|s| s.chain == chain).filter_map(measures).take(cfg.neighbours);
    let found: Vec<Vector2<f64>> = before.chain(after).collect();
    if found.len() < cfg.min_neighbours.max(1) {
        return None;
    }
    let median = |k: usize| {
        let mut v: Vec<f64> = found.iter().map(|s| s[k]).collect();
        v.sort_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
    };
    Some(Slip { per_metre: Vector2::new(median(0), median(1)), from_steps: found.len() })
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
    fn a_failed_step_takes_the_slip_of_its_neighbours() {
        // The wheels read 0.9 m per step where the rover moved 0.75 m forward and 0.03 m right
        // (slip 1/6 forward): the neighbours say so, with one outlier the median ignores.
        let steps = vec![
            step(0, 0.9, Some((0.75, 0.03))),
            step(0, 0.9, Some((0.75, 0.03))),
            step(0, 0.9, Some((0.40, 0.20))),
            step(0, 0.9, None),
            step(0, 0.9, Some((0.75, 0.03))),
            step(0, 0.9, Some((0.75, 0.03))),
        ];
        let out = compensated_odometry(&steps, &SlipConfig::default());
        let (m, slip) = out[3];
        let slip = slip.unwrap();
        assert_eq!(slip.from_steps, 5);
        let t = m.translation.vector;
        assert!((t.x - 0.75).abs() < 1e-12 && (t.y - 0.03).abs() < 1e-12 && t.z == 0.0, "{t}");
        // Converged steps keep their odometry and no slip.
        assert!(out[0].1.is_none() && out[0].0 == steps[0].odometry);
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
        // One neighbour is not enough by default; it is when asked for.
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
