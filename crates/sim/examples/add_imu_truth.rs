//! Adds the IMU's true constant errors (`imu` of `truth/summary.ron`) to a dataset the simulator
//! wrote before it recorded them: the errors `roverloc simulate` draws for the scenario and seed
//! (the IMU has its own random stream, so nothing else of the dataset would differ). A
//! development tool for scoring the ground's gyro-bias estimate on long scenarios without
//! rendering them again.
//!
//! `cargo run --release -p sim --example add_imu_truth -- SCENARIO SEED DATASET`
#![allow(clippy::print_stdout, clippy::unwrap_used, clippy::expect_used, missing_docs)]

use std::path::PathBuf;

use dataset::truth::TruthSummary;
use sim::rover::RoverSim;
use sim::scenario::{derive_seed, seeds};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scenario = sim::Scenario::load(args.get(1).expect("SCENARIO"))?.with_seed(args.get(2).expect("SEED").parse()?);
    let root = PathBuf::from(args.get(3).expect("DATASET"));
    // The rover as `simulate` makes it; its IMU's errors are drawn in the constructor.
    let rover = RoverSim::new(scenario.scene.rover, scenario.noise.rover, derive_seed(scenario.seed, seeds::ROVER))?;
    let e = rover.imu_errors();
    let ds = dataset::Dataset::load(&root)?;
    let summary_file = ds.manifest.truth.as_ref().and_then(|t| t.summary.clone()).expect("a truth summary");
    let mut summary: TruthSummary = ron::from_str(&std::fs::read_to_string(root.join(&summary_file))?)?;
    summary.imu = Some(e.truth());
    let pretty = ron::ser::PrettyConfig::new();
    std::fs::write(root.join(&summary_file), ron::ser::to_string_pretty(&summary, pretty)?)?;
    let per_h = 3600f64.to_degrees();
    println!("{}: gyro bias {:?} °/h", root.display(), e.gyro_bias_rad_s.map(|v| v * per_h).as_slice());
    Ok(())
}
