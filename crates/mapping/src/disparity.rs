//! The dense matcher of a rectified pair (SGM, then least-squares refinement) and the customary
//! Middlebury score of a disparity map against ground truth.

use std::time::Instant;

use camera::GrayImage;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::lsm::{self, LsmConfig};
use crate::sgm::{self, DisparityMap, SgmConfig};

/// Options of [`dense_disparity`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DenseConfig {
    /// Semi-global matching.
    pub sgm: SgmConfig,
    /// Least-squares refinement (`None`: SGM's parabolic subpixel only).
    pub lsm: Option<LsmConfig>,
}

/// What [`dense_disparity`] did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DenseStats {
    /// Share of pixels with a disparity.
    pub density: f64,
    /// Pixels whose subpixel part least-squares matching refined.
    pub lsm_refined_px: usize,
    /// Time of semi-global matching, seconds.
    pub sgm_s: f64,
    /// Time of the refinement, seconds.
    pub lsm_s: f64,
}

/// A dense disparity map of a rectified pair's left view: SGM, then least-squares refinement.
pub fn dense_disparity(
    left: &GrayImage,
    right: &GrayImage,
    config: &DenseConfig,
) -> Result<(DisparityMap, DenseStats)> {
    let t0 = Instant::now();
    let mut map = sgm::sgm(left, right, &config.sgm)?;
    let sgm_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let refined = config.lsm.map_or(0, |c| lsm::refine(left, right, &mut map, &c));
    let lsm_s = t1.elapsed().as_secs_f64();
    let density = map.density();
    Ok((map, DenseStats { density, lsm_refined_px: refined, sgm_s, lsm_s }))
}

/// The Middlebury score of a disparity map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DisparityScore {
    /// Pixels with known ground truth.
    pub known_px: usize,
    /// Of those, pixels the map gives a disparity.
    pub matched_px: usize,
    /// `matched / known`.
    pub density: f64,
    /// Share of matched pixels off by more than the threshold.
    pub bad_fraction: f64,
    /// Mean absolute error over matched pixels, pixels.
    pub mae_px: f64,
    /// Mean absolute error over matched pixels within the threshold (the subpixel part), pixels.
    pub mae_good_px: f64,
    /// The bad-pixel threshold, pixels.
    pub threshold_px: f64,
}

/// Scores `disparity` against `truth` (same size, row-major; truth ≤ 0 or non-finite = unknown).
pub fn score(disparity: &[f32], truth: &[f32], threshold_px: f64) -> DisparityScore {
    let (mut known, mut matched, mut bad) = (0usize, 0usize, 0usize);
    let (mut sum, mut sum_good) = (0.0f64, 0.0f64);
    for (&d, &t) in disparity.iter().zip(truth) {
        if !(t.is_finite() && t > 0.0) {
            continue;
        }
        known += 1;
        if !d.is_finite() {
            continue;
        }
        matched += 1;
        let e = f64::from((d - t).abs());
        sum += e;
        if e > threshold_px {
            bad += 1;
        } else {
            sum_good += e;
        }
    }
    let good = matched - bad;
    DisparityScore {
        known_px: known,
        matched_px: matched,
        density: matched as f64 / known.max(1) as f64,
        bad_fraction: bad as f64 / matched.max(1) as f64,
        mae_px: sum / matched.max(1) as f64,
        mae_good_px: sum_good / good.max(1) as f64,
        threshold_px,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn score_counts_by_hand() {
        // truth: 4 known, 1 unknown; map: one missing, one bad (2 px off), two good (0.5, 0.25 off).
        let truth = [10.0, 20.0, 30.0, 40.0, 0.0];
        let disp = [10.5, f32::NAN, 32.0, 39.75, 7.0];
        let s = score(&disp, &truth, 1.0);
        assert_eq!((s.known_px, s.matched_px), (4, 3));
        assert!((s.density - 0.75).abs() < 1e-12);
        assert!((s.bad_fraction - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.mae_px - (0.5 + 2.0 + 0.25) / 3.0).abs() < 1e-9);
        assert!((s.mae_good_px - 0.375).abs() < 1e-9);
    }
}
