//! The simulated rover: MER rocker-bogie kinematics, drives through arcs, turns in place and
//! waypoints, wheel slip, and the telemetry a rover records — LN-200-like IMU increments, wheel
//! encoder counts and steering angles, Pancam sun sightings — with the truth at every sample.
//!
//! Derivations, parameter values and their sources: `docs/notes/sim-rover.md`.
//!
//! # Conventions
//!
//! - **Site frame** (`mars_frames::Site`): the frame drives are commanded in; origin at
//!   [`RoverConfig::site_origin_s_m`] in the S frame, axes parallel to the S frame (+X north,
//!   +Y east, +Z down). The ground ([`crate::Ground`], S frame) is queried through it.
//! - **Rover frame** (`mars_frames::Rover`, MER ROVER_NAV_FRAME): +X forward, +Y right, +Z down;
//!   origin at the middle of the rover deck projected to the ground. In this model the middle
//!   wheels sit under the deck's middle, so the origin is also the centre of the middle-wheel
//!   axle line, on the ground when the rover stands on a plane with its rockers level.
//! - **Attitude**: `r_site_rover = Rz(ψ) Ry(θ) Rx(φ)`: heading ψ from north toward east, pitch θ
//!   positive nose up, roll φ positive right side down.
//! - **Time**: every sample carries `tdb_s`, seconds past J2000.0 TDB; samples are at the fixed
//!   rate [`RoverConfig::sample_rate_hz`] from the drive's start epoch.
//! - **Wheels**: per-wheel arrays are in the order LF, LM, LR, RF, RM, RR
//!   ([`geometry::WHEEL_NAMES`]); corner-wheel arrays LF, LR, RF, RR.
//! - **Randomness**: one `ChaCha8Rng` per purpose, seeded with the rover seed and a fixed stream
//!   ([`streams`]). Same configuration, seed and plans ⇒ identical records.
//!
//! # Example
//!
//! ```
//! use sim::{Ground, Soil};
//! use sim::rover::{DriveCommand, DrivePlan, RoverConfig, RoverNoiseConfig, RoverSim};
//!
//! struct Flat;
//! impl Ground for Flat {
//!     fn elevation_m(&self, _: f64, _: f64) -> f64 { 0.0 }
//!     fn soil(&self, _: f64, _: f64) -> Soil { Soil::Hard }
//! }
//!
//! let mut rover = RoverSim::new(RoverConfig::default(), RoverNoiseConfig::zero(), 7).unwrap();
//! let plan = DrivePlan::new(vec![DriveCommand::Straight { distance_m: 1.0 }]);
//! let epoch = mars_frames::time::parse_utc("2004-01-15T12:00:00Z").unwrap();
//! let record = rover.drive(&Flat, &plan, epoch).unwrap();
//! let end = record.truth.last().unwrap().t_site_rover.translation();
//! assert!((end.x - 1.0).abs() < 1e-9);
//! ```

pub mod autonav;
pub mod config;
pub mod drive;
pub mod encoders;
pub mod geometry;
pub mod imu;
pub mod slip;
pub mod sun;
pub mod suspension;

#[cfg(test)]
mod tests;

use mars_frames::FramesError;
use mars_frames::local::LocalFrame;
use mars_frames::pose::{Pose, Rover, Site};
use mars_frames::shape::{Ellipsoid, Planetographic};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use autonav::AutoNavConfig;
pub use config::{EncoderNoiseConfig, ImuNoiseConfig, RoverConfig, RoverGeometry, RoverNoiseConfig, SunNoiseConfig};
pub use drive::{DriveCommand, DrivePlan, PlanarPose};
pub use encoders::{EncoderSample, OdometryErrors};
pub use imu::{ImuErrors, ImuSample};
pub use slip::{SlipConfig, SoilSlip};
pub use sun::SunObservation;

use crate::{Ground, Soil};
use encoders::EncoderModel;
use imu::ImuModel;
use slip::SlipProcess;
use suspension::SuspensionState;

/// Stream numbers of the per-purpose random generators.
pub mod streams {
    /// Slip noise.
    pub const SLIP: u64 = 0x52_01;
    /// IMU constants and white noise.
    pub const IMU: u64 = 0x52_02;
    /// Wheel radii, potentiometer offsets and noise.
    pub const ENCODERS: u64 = 0x52_03;
    /// Sun-sighting noise.
    pub const SUN: u64 = 0x52_04;
}

/// Everything that can go wrong in the rover simulation; each variant names what is at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum RoverError {
    /// A configuration field out of its range.
    #[error("invalid rover configuration: {field} = {value}: {reason}")]
    InvalidConfig {
        /// The field, as a path (`geometry.wheel_radius_m`).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A drive command with a bad argument.
    #[error("drive command {index}: {field} = {value}: {reason}")]
    InvalidCommand {
        /// Index of the command in the plan.
        index: usize,
        /// The argument.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A waypoint the rover refuses to drive to.
    #[error("waypoint of command {index} at (north {north_m} m, east {east_m} m) is {distance_m} m away: {reason}")]
    UnreachableWaypoint {
        /// Index of the command in the plan.
        index: usize,
        /// Waypoint north, site frame, metres.
        north_m: f64,
        /// Waypoint east, site frame, metres.
        east_m: f64,
        /// Its distance from the rover's estimate, metres.
        distance_m: f64,
        /// Why it is refused.
        reason: &'static str,
    },
    /// The ground is NaN (off its extent) under a wheel.
    #[error("the ground is undefined (NaN, off its extent) under the rover at site north {north_m} m, east {east_m} m")]
    OffGround {
        /// North, site frame, metres.
        north_m: f64,
        /// East, site frame, metres.
        east_m: f64,
    },
    /// The suspension found no configuration with all six wheels on the ground.
    #[error(
        "rocker-bogie contact did not converge at site north {north_m} m, east {east_m} m (residual {residual_m} m)"
    )]
    SuspensionNotConverged {
        /// North, site frame, metres.
        north_m: f64,
        /// East, site frame, metres.
        east_m: f64,
        /// Largest wheel-height residual at the last iteration, metres.
        residual_m: f64,
    },
    /// The rover tilted beyond `max_tilt_deg` (MER stops a drive on a tilt fault).
    #[error(
        "tilt limit of {limit_deg}° exceeded (roll {roll_deg}°, pitch {pitch_deg}°) at site north {north_m} m, east {east_m} m, t = {tdb_s} s TDB"
    )]
    TiltLimit {
        /// Roll, degrees.
        roll_deg: f64,
        /// Pitch, degrees.
        pitch_deg: f64,
        /// The limit, degrees.
        limit_deg: f64,
        /// North, site frame, metres.
        north_m: f64,
        /// East, site frame, metres.
        east_m: f64,
        /// Time, seconds past J2000.0 TDB.
        tdb_s: f64,
    },
    /// A plan that would need more samples than allowed.
    #[error("the plan needs {samples} samples, more than max_samples = {max}")]
    PlanTooLong {
        /// Samples needed.
        samples: usize,
        /// The limit.
        max: usize,
    },
    /// The landing site could not be placed on Mars.
    #[error("landing site: {0}")]
    Frames(#[from] FramesError),
}

/// The truth at one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthSample {
    /// Time, seconds past J2000.0 TDB.
    pub tdb_s: f64,
    /// The rover's pose in the site frame (`p_site = t_site_rover · p_rover`), metres.
    pub t_site_rover: Pose<Site, Rover>,
    /// Heading ψ, radians, from north toward east.
    pub heading_rad: f64,
    /// Pitch θ, radians, nose up positive.
    pub pitch_rad: f64,
    /// Roll φ, radians, right side down positive.
    pub roll_rad: f64,
    /// Mean velocity of the rover origin over the interval ending here, site frame, m/s.
    pub velocity_site_m_s: Vector3<f64>,
    /// Rocker angles (left, right) relative to the body, radians, front end up positive.
    pub rocker_rad: [f64; 2],
    /// Bogie angles (left, right) relative to their rockers, radians, front end up positive.
    pub bogie_rad: [f64; 2],
    /// Longitudinal slip ratio of each wheel over the interval ending here (`1 − v_ground /
    /// v_wheel` along the wheel's heading; 0 while the wheel stands still).
    pub wheel_slip: [f64; 6],
    /// Soil under each wheel.
    pub wheel_soil: [Soil; 6],
    /// True path length of the rover origin since the start of the drive, metres.
    pub distance_m: f64,
    /// Path length the rover commanded (what odometry with exact wheels would report), metres.
    pub commanded_distance_m: f64,
    /// Index of the plan command being executed (the last one once the plan is done).
    pub command_index: usize,
    /// Largest distance of a wheel from the ground in the solved suspension, metres (see
    /// [`suspension::CONTACT_ACCEPT_M`]).
    pub contact_residual_m: f64,
}

/// Everything one drive records.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveRecord {
    /// Start of the drive, seconds past J2000.0 TDB.
    pub start_tdb_s: f64,
    /// Sample interval, seconds.
    pub dt_s: f64,
    /// Truth at every sample, the first at the start epoch.
    pub truth: Vec<TruthSample>,
    /// IMU increments, one per interval (so one fewer than truth samples).
    pub imu: Vec<ImuSample>,
    /// Odometry at every sample, the first at the start epoch.
    pub encoders: Vec<EncoderSample>,
    /// Sun sightings made during the drive.
    pub sun: Vec<SunObservation>,
    /// Encoder counts per wheel revolution.
    pub counts_per_wheel_rev: u32,
    /// Nominal wheel radius the odometry assumes, metres.
    pub wheel_radius_m: f64,
    /// Rotation rate of Mars in the site frame at the start, rad/s.
    pub omega_mars_site_rad_s: Vector3<f64>,
    /// The IMU's constant errors (truth).
    pub imu_errors: ImuErrors,
    /// The odometry's constant errors (truth).
    pub odometry_errors: OdometryErrors,
    /// Set when the rover's fault protection stopped the drive before its plan was done.
    #[serde(default)]
    pub halted: Option<DriveHalt>,
}

/// Why and when a drive stopped early.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveHalt {
    /// When, seconds past J2000.0 TDB (the last sample of the drive).
    pub tdb_s: f64,
    /// Index of the command that was being driven.
    pub command_index: usize,
    /// What stopped it.
    pub reason: String,
}

/// A simulated rover: its configuration, its instruments with their drawn errors, and where it
/// stands between drives.
#[derive(Debug, Clone)]
pub struct RoverSim {
    config: RoverConfig,
    noise: RoverNoiseConfig,
    lander: LocalFrame,
    imu: ImuModel,
    encoders: EncoderModel,
    slip: SlipProcess,
    sun_rng: ChaCha8Rng,
    pose: PlanarPose,
    suspension: Option<SuspensionState>,
    steer_rad: [f64; 6],
}

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl RoverSim {
    /// A rover with the scene `config` and the errors `noise`, every random draw from `seed`.
    pub fn new(config: RoverConfig, noise: RoverNoiseConfig, seed: u64) -> Result<Self, RoverError> {
        config.validate()?;
        noise.validate()?;
        let e = Ellipsoid::mars_iau();
        let lat = config.lander_lat_deg.to_radians();
        let lon = config.lander_lon_east_deg.to_radians();
        let geodetic = e.geodetic_lat(lat);
        let origin = e.to_xyz(&Planetographic {
            lat_rad: geodetic,
            lon_west_rad: mars_frames::shape::wrap_two_pi(-lon),
            height_m: config.lander_height_m,
        });
        let lander = LocalFrame::at(origin)?;
        Ok(Self {
            config,
            noise,
            lander,
            imu: ImuModel::new(noise.imu, stream(seed, streams::IMU)),
            encoders: EncoderModel::new(noise.encoders, stream(seed, streams::ENCODERS)),
            slip: SlipProcess::new(noise.slip, stream(seed, streams::SLIP)),
            sun_rng: stream(seed, streams::SUN),
            pose: PlanarPose {
                north_m: config.initial_north_m,
                east_m: config.initial_east_m,
                heading_deg: config.initial_heading_deg,
            },
            suspension: None,
            steer_rad: [0.0; 6],
        })
    }

    /// The scene configuration.
    pub fn config(&self) -> &RoverConfig {
        &self.config
    }

    /// The noise configuration.
    pub fn noise(&self) -> &RoverNoiseConfig {
        &self.noise
    }

    /// The landing site's local frame (origin of the S frame).
    pub fn lander_frame(&self) -> &LocalFrame {
        &self.lander
    }

    /// Where the rover stands now (true), site frame.
    pub fn pose(&self) -> PlanarPose {
        self.pose
    }

    /// The rover's full pose standing on `ground` where it is now, wheels straight: the
    /// suspension solved at its planar pose, so that images taken before its first drive (the
    /// landing panorama) see the ground from the tilt the rover really has, as the accelerometers
    /// will measure it.
    pub fn standing_pose(&self, ground: &dyn Ground) -> Result<Pose<Site, Rover>, RoverError> {
        let site_ground = suspension::SiteGround::new(ground, self.config.site_origin_s_m);
        let heading = self.pose.heading_deg.to_radians();
        let s = suspension::solve(
            &self.config.geometry,
            &site_ground,
            self.pose.north_m,
            self.pose.east_m,
            heading,
            &[0.0; geometry::WHEELS],
            None,
        )?;
        Ok(Pose::from_parts(
            suspension::r_site_rover(heading, s.pitch_rad, s.roll_rad),
            Vector3::new(self.pose.north_m, self.pose.east_m, s.z_m),
        ))
    }

    /// The IMU's drawn constant errors.
    pub fn imu_errors(&self) -> &ImuErrors {
        self.imu.errors()
    }

    /// The odometry's drawn constant errors.
    pub fn odometry_errors(&self) -> &OdometryErrors {
        self.encoders.errors()
    }
}
