//! `onboard-sapp`: the rover's onboard position and attitude estimate, as MER's Surface Attitude,
//! Position and Pointing (SAPP) software computes it (Li et al. 2004, "MER Onboard Rover
//! Localization"), from a dataset's raw telemetry.
//!
//! - **Attitude acquisition** at rest at each drive's start: tilt (roll, pitch) from the
//!   accelerometers ([`attitude::tilt_from_down`]); heading from the Pancam sun sightings, the
//!   time and the site through `mars-frames`' solar geometry ([`attitude::heading_from_sun`]),
//!   fused with the gyro-carried heading; without a sighting the gyro heading is kept and the
//!   solution says so in [`OnboardSolution::warnings`].
//! - **Attitude propagation** by the gyros at the IMU rate, less the rotation of Mars (≈ 7.088·10⁻⁵
//!   rad/s, which a navigation-grade gyro senses: 15 °/h against a 1 °/h bias).
//! - **Position propagation** at the IMU rate: each wheel's arc from its encoder counts and the
//!   wheel radius, the steering angles, the turn of all six wheels blended with the gyro's turn in
//!   tight turns (MER's straight/turn blend, [`odometry`]); no slip estimation (MER had none).
//! - **Site frames**: a new site at each panorama (the manifest's `sites`), each site's onboard
//!   pose in the S frame.
//! - **Output** ([`OnboardSolution`]): the pose of every IMU sample and every image, in the S frame
//!   and in its site frame, with a position covariance that grows with distance (the error model
//!   of [`SappConfig`], derived in `docs/notes/onboard-sapp.md`).
//!
//! # Conventions
//!
//! Rover frame +X forward, +Y right, +Z down (MER ROVER_NAV_FRAME); S and site frames +X north,
//! +Y east, +Z down, site axes parallel to S; `t_a_b` is the pose of `b` in `a`. Attitude
//! `r_s_rover = Rz(ψ) Ry(θ) Rx(φ)` (heading from north toward east, pitch nose up, roll right side
//! down). Times are TDB seconds past J2000.0; angles radians; lengths metres.
//!
//! # Example
//!
//! ```
//! use onboard_sapp::odometry::six_wheel_motion;
//! let wheels = [[0.7, -0.58], [0.0, -0.58], [-0.65, -0.58], [0.7, 0.58], [0.0, 0.58], [-0.65, 0.58]];
//! // All six wheels straight ahead, each rolling 1 cm: the rover moves 1 cm forward, no turn.
//! let m = six_wheel_motion(&wheels, &[0.0; 6], &[0.01; 6]).unwrap();
//! assert!((m.dx_m - 0.01).abs() < 1e-15 && m.dpsi_rad.abs() < 1e-15);
//! ```

pub mod attitude;
pub mod budget;
pub mod error;
pub mod estimate;
pub mod gyro_bias;
pub mod odometry;
pub mod relevel;

pub use error::{Result, SappError};
pub use estimate::{
    AttitudeFix, GyroCarry, HeadingSource, ImageEpoch, OnboardSolution, PoseWithCov, SampleEstimate, SappConfig,
    SappInput, SiteEstimate, estimate, estimate_dataset, with_dataset_input,
};

#[cfg(test)]
mod tests;
