//! `report.json`: what `roverloc run` writes. Its top-level and per-station field names are a
//! contract that other tools read: `scenario`, `traverse_length_m`, `localization` (one entry per
//! solution that ran: `onboard`, `vo`, `ba_incremental`, `ba_integrated`), `timings_s` per stage,
//! and `dataset`.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::score::LocalizationScore;

/// Slip on one soil, from truth.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SlipSummary {
    /// Soil.
    pub soil: String,
    /// Distance driven on it, metres.
    pub distance_m: f64,
    /// Mean longitudinal slip, percent.
    pub mean_slip_pct: f64,
    /// Largest slip, percent.
    pub max_slip_pct: f64,
}

/// What the dataset holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetSummary {
    /// Dataset name.
    pub name: String,
    /// Mission.
    pub mission: String,
    /// Images per camera id.
    pub images_per_camera: BTreeMap<String, usize>,
    /// Number of sites.
    pub sites: usize,
    /// Number of distinct sols with images or drives.
    pub sols: usize,
    /// Number of drives.
    pub drives: usize,
    /// IMU samples.
    pub imu_samples: usize,
    /// Encoder samples.
    pub encoder_samples: usize,
    /// Sun observations.
    pub sun_observations: usize,
    /// Orbital images.
    pub orbital_images: usize,
    /// Landmarks.
    pub landmarks: usize,
    /// Whether truth is present (then every solution is scored).
    pub has_truth: bool,
    /// Slip by soil, from truth (empty without truth).
    pub slip: Vec<SlipSummary>,
    /// Files the run could not use and left out (a missing or corrupted image, a telemetry
    /// table), each with why; the stages ran on the rest.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub left_out: Vec<dataset::LoadProblem>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Scenario name, for synthetic data.
    pub scenario: Option<String>,
    /// Path length of the whole traverse, metres (from truth; from the drives' commanded lengths without truth).
    pub traverse_length_m: f64,
    /// Scored solutions, by name (`onboard`, `vo`, `ba_incremental`, `ba_integrated`).
    pub localization: BTreeMap<String, LocalizationScore>,
    /// The onboard solution's S-frame attitude against truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude: Option<crate::stages::onboard::AttitudeScore>,
    /// The onboard stations' errors by component (north, east, down) and their predicted σ.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub onboard_station_errors: Vec<crate::stages::onboard::StationErrorNed>,
    /// The gyro bias the ground measured from the sun fixes; the later stages build on the
    /// onboard solution with it taken out.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onboard_gyro_bias: Option<crate::stages::onboard::GyroBiasReport>,
    /// Fallbacks the onboard estimator took (a site without a sun sighting, encoder gaps…).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub onboard_warnings: Vec<String>,
    /// The bundle adjustment of the rover's image network.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bundle: Option<crate::stages::ba::BundleScore>,
    /// Why there is no bundle adjustment, when it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bundle_error: Option<String>,
    /// Wall time per stage, seconds.
    pub timings_s: BTreeMap<String, f64>,
    /// The dataset.
    pub dataset: DatasetSummary,
    /// Global localization: radio and orbital-landmark fixes, scored (`stages::radio`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radio: Option<crate::stages::radio::RadioReport>,
    /// Tie points scored against truth, per kind (absent without true range images).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tiepoints: Option<crate::stages::tiepoints::TiepointsReport>,
    /// Visual odometry, when the dataset has VO pairs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vo: Option<crate::stages::vo::VoReport>,
    /// The sites' panoramas registered on the orbital image (`stages::orbital`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub orbital: Option<crate::stages::orbital::OrbitalReport>,
    /// Which stages ran, were skipped or failed, and why (`pipeline::StageStatus`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<crate::pipeline::StageStatus>,
    /// Landing-site maps: DTM, orthophoto and mosaic per site, scored (`stages::mapping`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mapping: Option<crate::stages::mapping::MappingStageReport>,
    /// The plan view's layers: paths and the orbital base map (`stages::plan`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plan: Option<crate::stages::plan::PlanSection>,
}
