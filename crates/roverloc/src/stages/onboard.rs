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

/// What the stage gives the pipeline.
#[derive(Debug, Clone)]
pub struct OnboardStage {
    /// The solution (for later stages).
    pub solution: OnboardSolution,
    /// Its stations scored against truth, when there is truth.
    pub localization: Option<LocalizationScore>,
    /// Its attitude scored against truth, when there is truth.
    pub attitude: Option<AttitudeScore>,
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

/// Runs the onboard estimator on `ds` and scores it against `truth` when present.
pub fn run(ds: &Dataset, truth: Option<&Truth>) -> Result<OnboardStage, onboard_sapp::SappError> {
    let solution = onboard_sapp::estimate_dataset(ds, &SappConfig::default())?;
    let localization = truth.and_then(|t| t.summary.as_ref()).map(|summary| {
        let estimates: Vec<StationEstimate> = solution
            .sites
            .values()
            .map(|s| {
                let p = s.t_s_site.translation();
                StationEstimate { site: s.id, position_s_m: [p.x, p.y, p.z], sigma_m: Some(s.sigma_m()) }
            })
            .collect();
        let truths: Vec<StationTruth> = summary
            .sites
            .iter()
            .map(|s| StationTruth { site: s.id, position_s_m: s.t_s_site.position_m, distance_m: s.distance_m })
            .collect();
        score(&estimates, &truths)
    });
    let attitude = truth.and_then(|t| score_attitude(&solution, t));
    Ok(OnboardStage { solution, localization, attitude })
}
