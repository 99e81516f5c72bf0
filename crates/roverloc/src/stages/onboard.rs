//! The onboard (SAPP) stage: run `onboard-sapp` on the dataset's telemetry, and score its sites
//! and its attitude against truth.
//!
//! Truth is read here only to score: the station truth is `truth/summary.ron` (`sites[].t_s_site`,
//! `distance_m`), the attitude truth `truth/rover_poses.csv` at each attitude fix.

use dataset::{Dataset, Truth};
use nalgebra::UnitQuaternion;
use onboard_sapp::attitude::{heading_of, wrap_pi};
use onboard_sapp::{HeadingSource, OnboardSolution, SappConfig};
use serde::Serialize;

use crate::score::{LocalizationScore, StationEstimate, StationTruth, score};

/// The attitude acquired at one drive's start, against truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttitudeFixScore {
    /// The drive's start site.
    pub site: u32,
    /// Time of the fix, TDB seconds.
    pub tdb_s: f64,
    /// `sun`, `sun_and_gyro`, `gyro` or `configured`.
    pub source: String,
    /// Estimated minus true heading (S frame), degrees.
    pub heading_error_deg: f64,
    /// Predicted 1-σ of the heading, degrees.
    pub heading_sigma_deg: f64,
    /// The sun heading alone minus truth, degrees, when there was a sighting.
    pub sun_heading_error_deg: Option<f64>,
    /// The gyro-carried heading minus truth, degrees, when there was one.
    pub gyro_heading_error_deg: Option<f64>,
    /// Angle between the estimated and true down directions (roll and pitch together), degrees.
    pub tilt_error_deg: f64,
}

/// The S-frame attitude of the onboard solution against truth (a JSON contract).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AttitudeScore {
    /// RMS heading error over the fixes, degrees.
    pub heading_error_deg_rms: f64,
    /// Largest |heading error|, degrees.
    pub heading_error_deg_max: f64,
    /// RMS tilt error, degrees.
    pub tilt_error_deg_rms: f64,
    /// RMS heading error at the last sample of every drive (the gyro-propagated heading), degrees.
    pub drive_end_heading_error_deg_rms: Option<f64>,
    /// One entry per drive start.
    pub per_site: Vec<AttitudeFixScore>,
}

/// One station's onboard error by component (estimate minus truth, S frame), beside the
/// `localization.onboard` station of the same site.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationErrorNed {
    /// Site id.
    pub site: u32,
    /// Error north, east, down, metres.
    pub error_ned_m: [f64; 3],
    /// Predicted 1-σ north, east, down, metres.
    pub sigma_ned_m: [f64; 3],
    /// Horizontal error less the error of the start (site 0), metres: the part the odometry made.
    pub horizontal_error_from_start_m: f64,
}

/// The gyro bias the ground measured from the sun fixes (`onboard_sapp::gyro_bias`), and the
/// recalibrated solution's headings against truth (a JSON contract: `onboard_gyro_bias`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GyroBiasReport {
    /// The bias estimated, rover axes (x forward, y right, z down), degrees per hour.
    pub bias_deg_h: [f64; 3],
    /// Its 1-σ per axis, degrees per hour.
    pub sigma_deg_h: [f64; 3],
    /// Sun fixes after a gyro carry that weighed in.
    pub fixes_used: usize,
    /// Time the gyros carried the heading between them, hours.
    pub carried_h: f64,
    /// Mean normalised innovation squared of those fixes (1 when the error model is right).
    pub nis_mean: f64,
    /// Levellings at rest whose tilt, against the tilt the gyros carried there, weighed in.
    pub levellings_used: usize,
    /// Their mean normalised innovation squared per axis.
    pub tilt_nis_mean: f64,
    /// Sun fixes and levellings left out, and why.
    pub rejected: Vec<String>,
    /// The true bias, degrees per hour, when the truth records it.
    pub true_bias_deg_h: Option<[f64; 3]>,
    /// Estimate minus truth over the 1-σ, per axis.
    pub error_over_sigma: Option<[f64; 3]>,
    /// The recalibrated solution's heading at the drive starts against truth, RMS degrees (the
    /// onboard one's is `attitude.heading_error_deg_rms`).
    pub heading_error_deg_rms: Option<f64>,
    /// The same at the drives' ends (the heading the gyros carried), RMS degrees.
    pub drive_end_heading_error_deg_rms: Option<f64>,
}

/// What the stage gives the pipeline.
#[derive(Debug, Clone)]
pub struct OnboardStage {
    /// The solution (the rover's own; `localization.onboard`).
    pub solution: OnboardSolution,
    /// The ground's: the same telemetry with the gyro bias the sun fixes measured taken out
    /// (`solution` where there was no estimate). Later stages build on it.
    pub ground: OnboardSolution,
    /// The bias estimate and what it did, when there was one.
    pub gyro_bias: Option<GyroBiasReport>,
    /// What the ground's recalibration says (no estimate and why, fixes left out).
    pub ground_warnings: Vec<String>,
    /// Its stations scored against truth, when there is truth.
    pub localization: Option<LocalizationScore>,
    /// Its attitude scored against truth, when there is truth.
    pub attitude: Option<AttitudeScore>,
    /// Its station errors by component, when there is truth.
    pub station_errors: Vec<StationErrorNed>,
}

fn source_name(s: HeadingSource) -> &'static str {
    match s {
        HeadingSource::Sun { .. } => "sun",
        HeadingSource::SunAndGyro { .. } => "sun_and_gyro",
        HeadingSource::Gyro => "gyro",
        HeadingSource::Configured => "configured",
    }
}

fn rms(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (n, s) = v.fold((0usize, 0.0), |(n, s), x| (n + 1, s + x * x));
    (n > 0).then(|| (s / n as f64).sqrt())
}

/// The true rover attitude at `t` (the truth sample nearest in time, within 1 ms).
fn true_attitude(truth: &Truth, t: f64) -> Option<UnitQuaternion<f64>> {
    let poses = &truth.rover_poses;
    let i = poses.partition_point(|p| p.tdb_s < t - 1e-3);
    poses.get(i).filter(|p| (p.tdb_s - t).abs() <= 1e-3).map(|p| p.t_s_rover.to_isometry().rotation)
}

/// Scores the solution's attitude fixes against the true rover poses.
pub fn score_attitude(solution: &OnboardSolution, truth: &Truth) -> Option<AttitudeScore> {
    let mut per_site = Vec::new();
    for f in &solution.attitude_fixes {
        let Some(q_true) = true_attitude(truth, f.tdb_s) else { continue };
        let psi_true = heading_of(&q_true);
        let est = onboard_sapp::attitude::attitude(f.heading_rad, f.tilt);
        let down_est = est.inverse() * nalgebra::Vector3::z();
        let down_true = q_true.inverse() * nalgebra::Vector3::z();
        let err = |psi: f64| wrap_pi(psi - psi_true).to_degrees();
        per_site.push(AttitudeFixScore {
            site: f.site,
            tdb_s: f.tdb_s,
            source: source_name(f.source).to_string(),
            heading_error_deg: err(f.heading_rad),
            heading_sigma_deg: f.heading_sigma_rad.to_degrees(),
            sun_heading_error_deg: f.sun_heading_rad.map(err),
            gyro_heading_error_deg: f.gyro_heading_rad.map(err),
            tilt_error_deg: down_est.angle(&down_true).to_degrees(),
        });
    }
    if per_site.is_empty() {
        return None;
    }
    // The gyro-propagated heading at each drive's last sample.
    let mut ends = Vec::new();
    for w in solution.samples.windows(2) {
        if w[0].drive_index != w[1].drive_index {
            ends.push(w[0]);
        }
    }
    ends.extend(solution.samples.last().copied());
    let drive_end = rms(ends.iter().filter_map(|s| {
        let q_true = true_attitude(truth, s.tdb_s)?;
        Some(wrap_pi(heading_of(&s.pose.t_s_rover.rotation()) - heading_of(&q_true)).to_degrees())
    }));
    Some(AttitudeScore {
        heading_error_deg_rms: rms(per_site.iter().map(|s| s.heading_error_deg)).unwrap_or(0.0),
        heading_error_deg_max: per_site.iter().map(|s| s.heading_error_deg.abs()).fold(0.0, f64::max),
        tilt_error_deg_rms: rms(per_site.iter().map(|s| s.tilt_error_deg)).unwrap_or(0.0),
        drive_end_heading_error_deg_rms: drive_end,
        per_site,
    })
}

/// The stations (site origins) of `solution` — the onboard one, or any in its form such as VO's —
/// scored against the truth's sites; `None` without a truth summary.
pub fn score_stations(solution: &OnboardSolution, truth: Option<&Truth>) -> Option<LocalizationScore> {
    let summary = truth?.summary.as_ref()?;
    let estimates: Vec<StationEstimate> = solution
        .sites
        .values()
        .map(|s| {
            let p = s.t_s_site.translation();
            StationEstimate::with_covariance(s.id, [p.x, p.y, p.z], &s.position_cov_s_m2)
        })
        .collect();
    let truths: Vec<StationTruth> = summary
        .sites
        .iter()
        .map(|s| StationTruth { site: s.id, position_s_m: s.t_s_site.position_m, distance_m: s.distance_m })
        .collect();
    Some(score(&estimates, &truths))
}

/// Runs the onboard estimator on `ds` and scores it against `truth` when present.
pub fn run(ds: &Dataset, truth: Option<&Truth>) -> Result<OnboardStage, onboard_sapp::SappError> {
    let config = SappConfig::default();
    let solution = onboard_sapp::estimate_dataset(ds, &config)?;
    let recal =
        onboard_sapp::with_dataset_input(ds, |input| onboard_sapp::gyro_bias::recalibrate(input, &config, &solution))?;
    let gyro_bias = recal.bias.as_ref().map(|b| {
        let per_h = 3600f64.to_degrees();
        let sigma = b.sigma_rad_s();
        let true_bias = truth.and_then(|t| t.summary.as_ref()).and_then(|s| s.imu).map(|i| i.gyro_bias_rad_s);
        let after = truth.and_then(|t| score_attitude(&recal.solution, t));
        GyroBiasReport {
            bias_deg_h: b.bias_rad_s.map(|v| v * per_h),
            sigma_deg_h: sigma.map(|v| v * per_h),
            fixes_used: b.fixes_used,
            carried_h: b.carried_s / 3600.0,
            nis_mean: b.nis_mean,
            levellings_used: b.levellings_used,
            tilt_nis_mean: b.tilt_nis_mean,
            rejected: b.rejected.clone(),
            true_bias_deg_h: true_bias.map(|t| t.map(|v| v * per_h)),
            error_over_sigma: true_bias
                .map(|t| std::array::from_fn(|k| (b.bias_rad_s[k] - t[k]) / sigma[k].max(1e-30))),
            heading_error_deg_rms: after.as_ref().map(|a| a.heading_error_deg_rms),
            drive_end_heading_error_deg_rms: after.and_then(|a| a.drive_end_heading_error_deg_rms),
        }
    });
    let localization = score_stations(&solution, truth);
    let attitude = truth.and_then(|t| score_attitude(&solution, t));
    let mut station_errors = Vec::new();
    if let Some(summary) = truth.and_then(|t| t.summary.as_ref()) {
        let error = |id: u32| {
            let est = solution.sites.get(&id)?;
            let t = summary.sites.iter().find(|s| s.id == id)?;
            Some((est, est.t_s_site.translation() - nalgebra::Vector3::from(t.t_s_site.position_m)))
        };
        let e0 = error(0).map_or(nalgebra::Vector3::zeros(), |(_, e)| e);
        for id in solution.sites.keys() {
            let Some((est, e)) = error(*id) else { continue };
            let c = est.position_cov_s_m2;
            let rel = e - e0;
            station_errors.push(StationErrorNed {
                site: *id,
                error_ned_m: [e.x, e.y, e.z],
                sigma_ned_m: [c[(0, 0)].max(0.0).sqrt(), c[(1, 1)].max(0.0).sqrt(), c[(2, 2)].max(0.0).sqrt()],
                horizontal_error_from_start_m: rel.x.hypot(rel.y),
            });
        }
    }
    Ok(OnboardStage {
        solution,
        ground: recal.solution,
        gyro_bias,
        ground_warnings: recal.warnings,
        localization,
        attitude,
        station_errors,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use std::collections::BTreeMap;

    use dataset::PoseRecord;
    use dataset::telemetry::RoverPoseTruth;
    use nalgebra::{Isometry3, Translation3};
    use onboard_sapp::AttitudeFix;
    use onboard_sapp::attitude::{Tilt, attitude};

    use super::*;

    #[test]
    fn attitude_errors_are_estimate_minus_truth() {
        let tilt = Tilt { roll_rad: 0.02, pitch_rad: -0.03 };
        let truth_q = attitude(1.0, tilt);
        let truth = Truth {
            summary: None,
            rover_poses: vec![RoverPoseTruth {
                tdb_s: 100.0,
                t_s_rover: PoseRecord::from_isometry(&Isometry3::from_parts(Translation3::identity(), truth_q)),
            }],
            image_poses: Vec::new(),
            dem: None,
            radio: None,
            camera_models: Vec::new(),
            range_dir: None,
            site_dems: Default::default(),
            site_orthos: Default::default(),
        };
        let fix = |t: f64, heading: f64| AttitudeFix {
            drive_index: 0,
            site: 0,
            tdb_s: t,
            tilt: Tilt { roll_rad: 0.02 + 0.001, pitch_rad: -0.03 },
            heading_rad: heading,
            heading_sigma_rad: 0.01,
            source: HeadingSource::Sun { sightings: 1 },
            sun_heading_rad: Some(heading),
            gyro_heading_rad: None,
            sun_tdb_s: vec![t],
            sun_heading_sigma_rad: Some(0.01),
            gyro_carry: None,
        };
        let solution = OnboardSolution {
            samples: Vec::new(),
            image_poses: BTreeMap::new(),
            sites: BTreeMap::new(),
            // The second fix has no truth sample at its time and is left out.
            attitude_fixes: vec![fix(100.0, 1.0 + 0.5f64.to_radians()), fix(500.0, 0.0)],
            warnings: Vec::new(),
        };
        let s = score_attitude(&solution, &truth).unwrap();
        assert_eq!(s.per_site.len(), 1);
        assert!((s.heading_error_deg_max - 0.5).abs() < 1e-9 && (s.heading_error_deg_rms - 0.5).abs() < 1e-9);
        // A 1 mrad roll error at pitch θ tilts the down direction by 1 mrad · cos θ.
        assert!((s.tilt_error_deg_rms - (0.001 * 0.03f64.cos()).to_degrees()).abs() < 1e-7, "{}", s.tilt_error_deg_rms);
        assert_eq!(s.per_site[0].source, "sun");
    }
}
