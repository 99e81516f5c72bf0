//! The visual-odometry stage: every step between consecutive front-Hazcam VO pairs of a drive,
//! with a wheel-and-gyro odometry prior, run by `vo-stereo`; and its score against truth.
//!
//! The prior of a step integrates the IMU's delta angles between the two image times (rotation)
//! and the mean wheel travel from the encoders along the mid-step forward axis (translation), with
//! a covariance of 10 % of the distance (plus 1 cm) per axis and 1° per rotation axis. A step that
//! fails keeps the prior. Consecutive pairs form a chain while the prior moves less than
//! [`MAX_STEP_M`].

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use camera::GrayImage;
use dataset::manifest::{ImagePurpose, ImageRecord};
use dataset::{Dataset, Truth};
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::Serialize;
use vo_stereo::{MotionPrior, StereoPair, VoConfig, vo_step};

/// A chain of VO steps: (VO pose, odometry pose, true pose, true length in metres).
type Chain = (Isometry3<f64>, Isometry3<f64>, Isometry3<f64>, f64);

/// Consecutive pairs farther apart than this (by odometry) are not a VO step.
pub const MAX_STEP_M: f64 = 2.0;

/// One step's outcome.
#[derive(Debug, Clone)]
pub struct StepResult {
    /// Earlier left image.
    pub prev: String,
    /// Later left image.
    pub next: String,
    /// The odometry prior.
    pub prior: Isometry3<f64>,
    /// VO's motion and covariance, or why it failed.
    pub vo: std::result::Result<(Isometry3<f64>, Matrix6<f64>), String>,
    /// Features tracked into the later pair (0 on failure before tracking).
    pub tracked: usize,
    /// Index of the chain the step belongs to.
    pub chain: usize,
}

/// The `vo` section of the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VoReport {
    /// Steps tried.
    pub steps: usize,
    /// Steps that gave a motion / steps tried.
    pub convergence_rate: f64,
    /// Mean features tracked per converged step.
    pub features_tracked_mean: f64,
    /// RMS error of the converged steps against truth, forward / lateral / vertical in the earlier
    /// rover frame, cm (absent without truth).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_error_cm: Option<[f64; 3]>,
    /// RMS attitude error of the converged steps, degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude_error_deg: Option<f64>,
    /// RMS of the step errors in units of the reported σ, forward / lateral / vertical (≈ 1 when the
    /// covariances are honest).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub step_error_over_sigma: Option<[f64; 3]>,
    /// End-of-chain position error of VO (odometry where it failed), summed over chains, as a
    /// percentage of the chains' true path length.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chain_error_pct_of_distance: Option<f64>,
    /// The same for odometry alone.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub odometry_chain_error_pct_of_distance: Option<f64>,
    /// True path length of the chains, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chain_length_m: Option<f64>,
    /// Failures by reason.
    pub failures: BTreeMap<String, usize>,
}

/// The odometry motion between `t0` and `t1`.
fn odometry_prior(ds: &Dataset, t0: f64, t1: f64) -> Option<MotionPrior> {
    let rover = ds.manifest.rover.as_ref()?;
    let mut q = UnitQuaternion::identity();
    for s in ds.imu.iter().filter(|s| s.tdb_s > t0 && s.tdb_s <= t1) {
        q *= UnitQuaternion::from_scaled_axis(Vector3::from(s.delta_angle_rad));
    }
    let counts_at = |t: f64| -> Option<f64> {
        let s = ds.encoders.iter().take_while(|e| e.tdb_s <= t).last()?;
        Some(s.wheel_counts.iter().map(|&c| c as f64).sum::<f64>() / 6.0)
    };
    let revs = (counts_at(t1)? - counts_at(t0)?) / rover.encoder_counts_per_rev;
    let d = revs * std::f64::consts::TAU * rover.wheel_radius_m;
    let half = UnitQuaternion::from_scaled_axis(q.scaled_axis() * 0.5);
    let t = half * Vector3::new(d, 0.0, 0.0);
    let (sr, st) = (1f64.to_radians(), 0.1 * d.abs() + 0.01);
    Some(MotionPrior {
        t_prev_next: Isometry3::from_parts(Translation3::from(t), q),
        covariance: Matrix6::from_diagonal(&Vector6::new(sr * sr, sr * sr, sr * sr, st * st, st * st, st * st)),
    })
}

fn read(ds: &Dataset, img: &ImageRecord) -> Result<GrayImage> {
    camera::image::read_png(&ds.path(&img.file)).with_context(|| format!("reading image {}", img.id))
}

/// Runs VO over every chain of VO pairs in `ds`.
pub fn run(ds: &Dataset) -> Result<Vec<StepResult>> {
    let m = &ds.manifest;
    let mut lefts: Vec<&ImageRecord> = m
        .images
        .iter()
        .filter(|i| i.purpose == ImagePurpose::VisualOdometry && i.camera == "front_hazcam_left")
        .collect();
    lefts.sort_by(|a, b| a.tdb_s.total_cmp(&b.tdb_s));
    let partner = |i: &ImageRecord| -> Option<&ImageRecord> {
        let p = i.stereo_partner.as_ref()?;
        m.images.iter().find(|x| &x.id == p)
    };
    let mut out = Vec::new();
    let mut chain = 0;
    let mut cache: Option<(String, GrayImage, GrayImage)> = None;
    for w in lefts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let Some(prior) = odometry_prior(ds, a.tdb_s, b.tdb_s) else { continue };
        if a.site != b.site || a.drive != b.drive || prior.t_prev_next.translation.vector.norm() > MAX_STEP_M {
            chain += 1;
            continue;
        }
        let (Some(ar), Some(br)) = (partner(a), partner(b)) else { continue };
        let (al, arr) = match cache.take() {
            Some((id, l, r)) if id == a.id => (l, r),
            _ => (read(ds, a)?, read(ds, ar)?),
        };
        let (bl, brr) = (read(ds, b)?, read(ds, br)?);
        let cfg = VoConfig::for_image_size(al.width());
        let prev = StereoPair { left: &al, right: &arr, left_model: &a.model_rover, right_model: &ar.model_rover };
        let next = StereoPair { left: &bl, right: &brr, left_model: &b.model_rover, right_model: &br.model_rover };
        let step = vo_step(&prev, &next, &prior, &cfg);
        out.push(StepResult {
            prev: a.id.clone(),
            next: b.id.clone(),
            prior: prior.t_prev_next,
            tracked: step.as_ref().map_or(0, |s| s.tracked),
            vo: step.map(|s| (s.motion.t_prev_next, s.motion.covariance)).map_err(|e| e.to_string()),
            chain,
        });
        cache = Some((b.id.clone(), bl, brr));
    }
    Ok(out)
}

fn failure_kind(e: &str) -> String {
    e.split(':').next().unwrap_or(e).split(" (").next().unwrap_or(e).to_string()
}

/// Scores `steps` (truth optional).
pub fn score(steps: &[StepResult], truth: Option<&Truth>) -> VoReport {
    let ok: Vec<&StepResult> = steps.iter().filter(|s| s.vo.is_ok()).collect();
    let mut failures = BTreeMap::new();
    for s in steps {
        if let Err(e) = &s.vo {
            *failures.entry(failure_kind(e)).or_insert(0) += 1;
        }
    }
    let mut report = VoReport {
        steps: steps.len(),
        convergence_rate: ok.len() as f64 / steps.len().max(1) as f64,
        features_tracked_mean: ok.iter().map(|s| s.tracked as f64).sum::<f64>() / ok.len().max(1) as f64,
        step_error_cm: None,
        attitude_error_deg: None,
        step_error_over_sigma: None,
        chain_error_pct_of_distance: None,
        odometry_chain_error_pct_of_distance: None,
        chain_length_m: None,
        failures,
    };
    let Some(truth) = truth else { return report };
    let pose = |id: &str| truth.image_poses.iter().find(|p| p.image == id).map(|p| p.t_s_rover.to_isometry());
    let mut sq = [0.0; 3];
    let mut sq_sigma = [0.0; 3];
    let mut att = 0.0;
    let mut n = 0usize;
    // Chains: (vo pose, odometry pose, true pose, true length).
    let mut chains: BTreeMap<usize, Chain> = BTreeMap::new();
    for s in steps {
        let (Some(a), Some(b)) = (pose(&s.prev), pose(&s.next)) else { continue };
        let true_step = a.inverse() * b;
        let c =
            chains.entry(s.chain).or_insert((Isometry3::identity(), Isometry3::identity(), Isometry3::identity(), 0.0));
        let used = s.vo.as_ref().map_or(s.prior, |(m, _)| *m);
        c.0 *= used;
        c.1 *= s.prior;
        c.2 *= true_step;
        c.3 += true_step.translation.vector.norm();
        if let Ok((m, cov)) = &s.vo {
            let e = m.translation.vector - true_step.translation.vector;
            for k in 0..3 {
                sq[k] += e[k] * e[k];
                sq_sigma[k] += e[k] * e[k] / cov[(k + 3, k + 3)].max(1e-300);
            }
            att += (m.rotation * true_step.rotation.inverse()).angle().powi(2);
            n += 1;
        }
    }
    if n > 0 {
        let nf = n as f64;
        report.step_error_cm = Some(sq.map(|v| 100.0 * (v / nf).sqrt()));
        report.step_error_over_sigma = Some(sq_sigma.map(|v| (v / nf).sqrt()));
        report.attitude_error_deg = Some((att / nf).sqrt().to_degrees());
    }
    let length: f64 = chains.values().map(|c| c.3).sum();
    if length > 0.0 {
        let err = |f: fn(&Chain) -> Isometry3<f64>| {
            chains.values().map(|c| (f(c).translation.vector - c.2.translation.vector).norm()).sum::<f64>() / length
                * 100.0
        };
        report.chain_error_pct_of_distance = Some(err(|c| c.0));
        report.odometry_chain_error_pct_of_distance = Some(err(|c| c.1));
        report.chain_length_m = Some(length);
    }
    report
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// One converged step 1 cm off forward and one failed step: half the steps converge, the
    /// forward error is 1 cm, and the chain's end error is the 1 cm over its 1.5 m.
    #[test]
    fn scoring_counts_steps_and_measures_errors_against_truth() {
        let step = |prev: &str, next: &str, vo| StepResult {
            prev: prev.into(),
            next: next.into(),
            prior: Isometry3::translation(0.5, 0.0, 0.0),
            vo,
            tracked: 40,
            chain: 0,
        };
        let cov = Matrix6::identity() * 1e-4;
        let steps = vec![
            step("a", "b", Ok((Isometry3::translation(1.01, 0.0, 0.0), cov))),
            step("b", "c", Err("too few inliers: 3 (needs 12)".into())),
        ];
        let pose = |id: &str, x: f64| dataset::telemetry::ImagePoseTruth {
            image: id.into(),
            t_s_rover: dataset::PoseRecord::from_isometry(&Isometry3::translation(x, 0.0, 0.0)),
        };
        let truth = Truth {
            summary: None,
            rover_poses: vec![],
            image_poses: vec![pose("a", 0.0), pose("b", 1.0), pose("c", 1.5)],
            dem: None,
            radio: None,
            camera_models: vec![],
            range_dir: None,
        };
        let r = score(&steps, Some(&truth));
        assert_eq!(r.steps, 2);
        assert!((r.convergence_rate - 0.5).abs() < 1e-12);
        let e = r.step_error_cm.unwrap();
        assert!((e[0] - 1.0).abs() < 1e-9 && e[1].abs() < 1e-12);
        // VO 1.01 + odometry 0.5 against truth 1.5: 1 cm over 1.5 m.
        assert!((r.chain_error_pct_of_distance.unwrap() - 1.0 / 1.5).abs() < 1e-9);
        // Odometry alone: 1.0 against 1.5.
        assert!((r.odometry_chain_error_pct_of_distance.unwrap() - 50.0 / 1.5).abs() < 1e-9);
        assert_eq!(r.failures.get("too few inliers"), Some(&1));
    }
}
