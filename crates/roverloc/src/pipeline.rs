//! The pipeline frame: load and validate a dataset, run the stages that exist, score them against
//! truth when it is present, and write `report.json`.
//!
//! Stages arrive with their issues (radio navigation, onboard estimate, visual odometry, bundle
//! adjustment, mapping); each adds its entry to `localization` and `timings_s`. Today the frame
//! loads, validates and summarises the dataset and its truth.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use dataset::Dataset;

use crate::report::{DatasetSummary, Report, SlipSummary};

/// Runs the pipeline on the dataset at `dataset_dir` and writes `out_dir/report.json`.
pub fn run(dataset_dir: &Path, out_dir: &Path) -> Result<Report> {
    let mut timings = BTreeMap::new();
    let t0 = Instant::now();
    let ds = Dataset::load(dataset_dir).with_context(|| format!("loading dataset {}", dataset_dir.display()))?;
    timings.insert("load".to_string(), t0.elapsed().as_secs_f64());

    // Truth is read for scoring only; nothing above this line or in any stage sees it.
    let t1 = Instant::now();
    let truth = ds.load_truth().with_context(|| format!("loading truth of {}", dataset_dir.display()))?;
    timings.insert("load_truth".to_string(), t1.elapsed().as_secs_f64());

    let t2 = Instant::now();
    // A dataset the onboard estimator cannot use (no sun sighting, no telemetry) is still
    // summarised: the report says why there is no onboard solution.
    let mut localization = BTreeMap::new();
    let mut mapping_poses = crate::stages::mapping::PoseSource::new();
    let (attitude, onboard_station_errors, onboard_warnings) = match crate::stages::onboard::run(&ds, truth.as_ref()) {
        Ok(onboard) => {
            mapping_poses = crate::stages::mapping::onboard_poses(&onboard.solution);
            if let Some(score) = onboard.localization {
                localization.insert("onboard".to_string(), score);
            }
            (onboard.attitude, onboard.station_errors, onboard.solution.warnings)
        }
        Err(e) => (None, Vec::new(), vec![format!("no onboard solution: {e}")]),
    };
    timings.insert("onboard".to_string(), t2.elapsed().as_secs_f64());

    let m = &ds.manifest;
    let mut images_per_camera = BTreeMap::new();
    for img in &m.images {
        *images_per_camera.entry(img.camera.clone()).or_insert(0) += 1;
    }
    let sols: BTreeSet<u32> = m.images.iter().map(|i| i.sol).chain(m.drives.iter().map(|d| d.sol)).collect();
    let summary = truth.as_ref().and_then(|t| t.summary.as_ref());
    let slip = summary
        .map(|s| {
            s.slip
                .iter()
                .map(|x| SlipSummary {
                    soil: x.soil.clone(),
                    distance_m: x.distance_m,
                    mean_slip_pct: 100.0 * x.mean_slip,
                    max_slip_pct: 100.0 * x.max_slip,
                })
                .collect()
        })
        .unwrap_or_default();
    let traverse_length_m =
        summary.map_or_else(|| m.drives.iter().map(|d| d.commanded_length_m).sum(), |s| s.traverse_length_m);
    let t2 = Instant::now();
    let radio = crate::stages::radio::run(&ds, truth.as_ref());
    timings.insert("radio".to_string(), t2.elapsed().as_secs_f64());
    let t2 = Instant::now();
    let mapping_config = crate::stages::mapping::MappingConfig::default();
    let mapping = crate::stages::mapping::run(&ds, &mapping_poses, "onboard", truth.as_ref(), out_dir, &mapping_config);
    timings.insert("mapping".to_string(), t2.elapsed().as_secs_f64());
    let report = Report {
        scenario: m.scenario.clone(),
        traverse_length_m,
        localization,
        attitude,
        onboard_station_errors,
        onboard_warnings,
        timings_s: timings,
        dataset: DatasetSummary {
            name: m.name.clone(),
            mission: m.mission.clone(),
            images_per_camera,
            sites: m.sites.len(),
            sols: sols.len(),
            drives: m.drives.len(),
            imu_samples: ds.imu.len(),
            encoder_samples: ds.encoders.len(),
            sun_observations: ds.sun.len(),
            orbital_images: m.orbital_images.len(),
            landmarks: m.landmarks.len(),
            has_truth: truth.is_some(),
            slip,
        },
        radio,
        mapping: Some(mapping),
    };
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let path = out_dir.join("report.json");
    let tmp = out_dir.join("report.json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(&report)?).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))?;
    Ok(report)
}
