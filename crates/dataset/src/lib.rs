//! `dataset`: the on-disk rover dataset of roverloc — what the simulator writes, what importers of
//! real mission products write, and what every stage of the pipeline reads.
//!
//! A dataset is a directory:
//!
//! ```text
//! DATASET/
//!   dataset.ron            manifest (RON): landing site, cameras, sites, drives, images, orbital
//!                          images, landmarks, and the names of the files below
//!   images/*.png           8- or 16-bit grayscale PNG, one per image record
//!   telemetry/imu.csv      IMU increments        telemetry/encoders.csv   wheel counts, steering
//!   telemetry/sun.csv      sun observations
//!   orbital/*.png          orthorectified orbital images (georeference in the manifest)
//!   orbital/*.exr          orbital DTMs, float32 heights (georeference in the manifest)
//!   truth/                 synthetic data only: rover_poses.csv, image_poses.csv, summary.ron,
//!                          dem.f32 + dem.hdr (ENVI), camera_models.ron, range/*.exr
//! ```
//!
//! The format is specified in `docs/dataset.md`. [`Dataset::load`] validates everything and
//! names the file and the record of any problem; [`DatasetWriter`] writes a dataset in a staging
//! directory and moves it into place only once it validates.
//!
//! # Conventions
//!
//! Times are TDB seconds past J2000.0 (`tdb_s`). Poses are [`PoseRecord`]s: the child frame's
//! origin in the parent frame and a scalar-first (JPL) quaternion rotating child to parent
//! coordinates. Frames are those of `mars-frames`: S (north, east, down at the lander), site (one
//! per panorama), rover (+X forward, +Y right, +Z down). Camera models are in the rover frame, as
//! MER labels give them. Pixels follow the `camera` crate (JPL: `(sample, line)`, origin at the
//! centre of the first pixel).
//!
//! # Example
//!
//! ```
//! use dataset::telemetry::{ImuSample, imu_from_csv, imu_to_csv};
//! let samples = vec![ImuSample { tdb_s: 1.0e8, dt_s: 0.125, delta_angle_rad: [0.0; 3],
//!                                delta_velocity_m_s: [0.0, 0.0, -0.46375] }];
//! let text = imu_to_csv(&samples);
//! assert_eq!(imu_from_csv(&text, "imu.csv").unwrap(), samples);
//! ```

pub mod error;
pub mod import;
pub mod load;
pub mod manifest;
pub mod orbital_dtm;
pub mod png;
pub mod radio;
pub mod range;
pub mod telemetry;
pub mod truth;
pub mod write;

pub use error::{DatasetError, Result};
pub use load::{Dataset, LoadProblem, Truth};
pub use manifest::{Manifest, PoseRecord};
pub use write::DatasetWriter;
