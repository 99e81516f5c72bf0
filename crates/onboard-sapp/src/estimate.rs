//! The SAPP propagation: attitude acquisition at each drive's start, 8 Hz attitude and position
//! propagation through the drive, site frames, and the poses of every sample and image with a
//! covariance that grows with distance.

use std::collections::BTreeMap;

use dataset::Dataset;
use dataset::manifest::{DriveRecord, LandingSite, RoverConstants, SiteRecord};
use dataset::telemetry::{EncoderSample, ImuSample, SunObservation};
use mars_frames::local::LocalFrame;
use mars_frames::rotation::RotationModel;
use mars_frames::shape::Planetocentric;
use mars_frames::time::epoch_from_tdb_seconds;
use mars_frames::{Pose, Rover, S, Site};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::attitude::{
    Tilt, attitude, heading_from_sun, heading_of, mars_rate_s, rotation_of, sun_direction_s, sun_heading_sigma,
    tilt_from_down, tilt_of, wrap_pi,
};
use crate::budget::ErrorBudget;
use crate::error::{Result, SappError};
use crate::odometry::{PlanarMotion, STEER_INDEX, blended_turn, chord_mid_axes, six_wheel_motion};

/// Two telemetry times closer than this are the same instant, seconds.
pub const SAME_TIME_S: f64 = 1e-4;

/// The knobs of the estimator and its error model (units in every name). Defaults: an LN-200
/// class IMU, 0.2° sun sightings, MER odometry without slip estimation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SappConfig {
    /// Length of the start of each drive whose accelerometer increments give the tilt, seconds.
    pub level_window_s: f64,
    /// Length of the end of each drive whose accelerometer increments give the tilt there,
    /// seconds (the rover still moving: the odometry's change of velocity is taken out). The
    /// images after the last drive, which no next drive levels, take that tilt.
    pub end_level_window_s: f64,
    /// 1-σ of the tilt from the accelerometers (bias 300 µg of 3.71 m/s² ≈ 0.05°), radians; the
    /// bias is the same at every levelling.
    pub tilt_sigma_rad: f64,
    /// 1-σ gyro bias the attitude error grows by, rad/s per axis (LN-200: 1 °/h), the same on
    /// every drive.
    pub gyro_bias_sigma_rad_s: f64,
    /// 1-σ gyro scale-factor error (LN-200: 100 ppm), applied to the angle turned.
    pub gyro_scale_sigma: f64,
    /// 1-σ scale error of the odometry (wheel radius and the slip SAPP does not estimate), a
    /// fraction of the displacement, fully correlated over the traverse.
    pub odometry_scale_sigma: f64,
    /// Random-walk part of the odometry error, m²/m of path, per horizontal axis.
    pub odometry_random_walk_m2_per_m: f64,
    /// Sun sightings lower than this are not used (refraction, terrain), radians.
    pub min_sun_elevation_rad: f64,
    /// Sun sightings higher than this are not used (heading ill-defined near the zenith), radians.
    pub max_sun_elevation_rad: f64,
    /// A heading to start from when the first drive has no usable sun sighting, radians.
    pub initial_heading_rad: Option<f64>,
    /// Its 1-σ, radians.
    pub initial_heading_sigma_rad: f64,
    /// A gyro bias known on the ground, rad/s in rover axes, taken out of every delta-angle
    /// (zero onboard; [`crate::gyro_bias::recalibrate`] sets it from the sun fixes).
    pub gyro_bias_rad_s: [f64; 3],
    /// Per-axis 1-σ of the gyro bias left after that correction, rad/s in rover axes; `None`:
    /// `gyro_bias_sigma_rad_s` on every axis.
    pub gyro_bias_sigma_axes_rad_s: Option<[f64; 3]>,
    /// Gyro angle random walk, rad/√s (LN-200: 0.07°/√h): the noise of the heading the gyros
    /// carry between fixes, for the bias estimate.
    pub gyro_arw_rad_sqrt_s: f64,
    /// How far the gyro bias may wander from a constant between two heading fixes, rad/s 1-σ
    /// (the LN-200's in-run bias stability, ~0.1°/h): the bias estimate takes it as noise.
    pub gyro_bias_instability_rad_s: f64,
}

impl SappConfig {
    /// The 1-σ gyro bias per rover axis, rad/s.
    pub fn gyro_bias_sigmas(&self) -> [f64; 3] {
        self.gyro_bias_sigma_axes_rad_s.unwrap_or([self.gyro_bias_sigma_rad_s; 3])
    }
}

impl Default for SappConfig {
    fn default() -> Self {
        Self {
            level_window_s: 2.0,
            end_level_window_s: 10.0,
            tilt_sigma_rad: 0.05f64.to_radians(),
            gyro_bias_sigma_rad_s: 1.0f64.to_radians() / 3600.0,
            gyro_scale_sigma: 100e-6,
            odometry_scale_sigma: 0.05,
            odometry_random_walk_m2_per_m: 1e-3,
            min_sun_elevation_rad: 5f64.to_radians(),
            max_sun_elevation_rad: 85f64.to_radians(),
            initial_heading_rad: None,
            initial_heading_sigma_rad: 10f64.to_radians(),
            gyro_bias_rad_s: [0.0; 3],
            gyro_bias_sigma_axes_rad_s: None,
            gyro_arw_rad_sqrt_s: 0.07f64.to_radians() / 60.0,
            gyro_bias_instability_rad_s: 0.1f64.to_radians() / 3600.0,
        }
    }
}

/// The time and site of an image (all the estimator needs of an image record).
#[derive(Debug, Clone, PartialEq)]
pub struct ImageEpoch {
    /// Image id.
    pub id: String,
    /// Exposure time, TDB seconds.
    pub tdb_s: f64,
    /// The site frame its pose is given in.
    pub site: u32,
}

/// Everything the estimator reads: the manifest's landing site, rover constants, sites, drives
/// and image times, and the three telemetry streams.
#[derive(Debug, Clone, Copy)]
pub struct SappInput<'a> {
    /// Landing site (S-frame origin, rotation model).
    pub landing_site: &'a LandingSite,
    /// Odometry constants.
    pub rover: Option<&'a RoverConstants>,
    /// Sites.
    pub sites: &'a [SiteRecord],
    /// Drives, in time order.
    pub drives: &'a [DriveRecord],
    /// Image times and sites.
    pub images: &'a [ImageEpoch],
    /// IMU increments.
    pub imu: &'a [ImuSample],
    /// Encoder samples.
    pub encoders: &'a [EncoderSample],
    /// Sun sightings.
    pub sun: &'a [SunObservation],
}

/// A rover pose with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCov {
    /// The rover in the S frame.
    pub t_s_rover: Pose<S, Rover>,
    /// The rover in its site frame (axes parallel to S).
    pub t_site_rover: Pose<Site, Rover>,
    /// The site frame of `t_site_rover`.
    pub site: u32,
    /// Covariance of the position in the S frame (relative to the lander), m².
    pub position_cov_s_m2: Matrix3<f64>,
    /// 1-σ heading, radians.
    pub heading_sigma_rad: f64,
    /// 1-σ roll and pitch, radians.
    pub tilt_sigma_rad: f64,
    /// Path length driven since the landing (odometry), metres.
    pub distance_m: f64,
}

impl PoseWithCov {
    /// 1-σ of the 3-D position: the square root of the covariance's trace, metres.
    pub fn sigma_m(&self) -> f64 {
        self.position_cov_s_m2.trace().max(0.0).sqrt()
    }
}

/// The estimate at one IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleEstimate {
    /// The sample's time (end of its interval), TDB seconds.
    pub tdb_s: f64,
    /// Index of the drive in the manifest's list.
    pub drive_index: usize,
    /// The pose.
    pub pose: PoseWithCov,
}

/// Where a drive's starting heading came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HeadingSource {
    /// Sun sightings at rest (this many).
    Sun {
        /// Sightings used.
        sightings: usize,
    },
    /// Sun sightings fused with the gyro-propagated heading.
    SunAndGyro {
        /// Sightings used.
        sightings: usize,
    },
    /// The heading carried from the previous drive by the gyros (no usable sighting).
    Gyro,
    /// The configured initial heading.
    Configured,
}

/// The attitude acquired at rest at one drive's start.
#[derive(Debug, Clone, PartialEq)]
pub struct AttitudeFix {
    /// Index of the drive.
    pub drive_index: usize,
    /// Its site.
    pub site: u32,
    /// Drive start, TDB seconds.
    pub tdb_s: f64,
    /// Roll and pitch from the accelerometers.
    pub tilt: Tilt,
    /// The heading adopted, radians.
    pub heading_rad: f64,
    /// Its 1-σ, radians.
    pub heading_sigma_rad: f64,
    /// Where it came from.
    pub source: HeadingSource,
    /// The sun heading alone, when there was one, radians.
    pub sun_heading_rad: Option<f64>,
    /// The gyro-propagated heading before the fix, when there was one, radians.
    pub gyro_heading_rad: Option<f64>,
    /// Times of the sun sightings used, TDB seconds.
    pub sun_tdb_s: Vec<f64>,
    /// The 1-σ of the sun heading alone, radians, when there was one.
    pub sun_heading_sigma_rad: Option<f64>,
    /// How the gyros carried the heading to this fix from the previous one, when they did.
    pub gyro_carry: Option<GyroCarry>,
}

/// How the gyros carried the heading from one attitude fix to the next: what a gyro bias `b`
/// (rover axes) did to the carried heading, to first order `δψ = h · b`, and what else the carry
/// was exposed to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroCarry {
    /// `h = ∂ψ/∂b`, seconds: the integral over the carry of the heading row of the attitude.
    pub bias_sensitivity_s: [f64; 3],
    /// Time the gyros were integrated, seconds.
    pub duration_s: f64,
    /// Angle turned about the rover's z axis, |Δθ_z| summed, radians (for the scale factor).
    pub turned_rad: f64,
    /// The tilt the accelerometers levelled at this fix against the tilt the gyros carried here
    /// from the last drive's start: the turn from the carried attitude to the levelled one, S
    /// x and y, radians (`None` when the fix was not levelled).
    pub tilt_innovation_rad: Option<[f64; 2]>,
    /// What a bias did to that carried tilt: S rows x and y of the last drive's attitude error
    /// per unit bias (rover axes), seconds.
    pub tilt_bias_sensitivity_s: [[f64; 3]; 2],
    /// What a heading error at the last drive's start did to it (Mars' rate taken out through
    /// the wrong heading), S x and y, radians per radian.
    pub tilt_heading_sensitivity: [f64; 2],
}

impl GyroCarry {
    fn empty() -> Self {
        Self {
            bias_sensitivity_s: [0.0; 3],
            duration_s: 0.0,
            turned_rad: 0.0,
            tilt_innovation_rad: None,
            tilt_bias_sensitivity_s: [[0.0; 3]; 2],
            tilt_heading_sensitivity: [0.0; 2],
        }
    }
}

/// The gradient of [`heading_of`] with respect to a small rotation `δφ` of the attitude in S
/// axes, `ψ(exp(δφ) R) ≈ ψ(R) + g · δφ` (the rover's +X axis `x = R x̂` turned by `δφ × x`).
pub fn heading_gradient(r_s_rover: &UnitQuaternion<f64>) -> Vector3<f64> {
    let x = r_s_rover * Vector3::x();
    let h2 = x.x * x.x + x.y * x.y;
    if h2 < 1e-12 {
        return Vector3::z();
    }
    Vector3::new(-x.x * x.z / h2, -x.y * x.z / h2, 1.0)
}

/// One site frame as the onboard estimate places it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiteEstimate {
    /// Site id.
    pub id: u32,
    /// Its parent site (`None`: the S frame).
    pub parent: Option<u32>,
    /// The site in the S frame (axes parallel to S).
    pub t_s_site: Pose<S, Site>,
    /// The site in its parent (`t_parent_site`, for the manifest's `telemetry_pose`).
    pub t_parent_site: Pose<Site, Site>,
    /// Covariance of its origin in the S frame, m².
    pub position_cov_s_m2: Matrix3<f64>,
    /// Odometry path length to it, metres.
    pub distance_m: f64,
    /// When the site was begun (its first image or drive), TDB seconds.
    pub tdb_s: f64,
}

impl SiteEstimate {
    /// 1-σ of the 3-D position (square root of the covariance's trace), metres.
    pub fn sigma_m(&self) -> f64 {
        self.position_cov_s_m2.trace().max(0.0).sqrt()
    }
}

/// The onboard solution.
#[derive(Debug, Clone, PartialEq)]
pub struct OnboardSolution {
    /// The pose at every IMU sample of every drive.
    pub samples: Vec<SampleEstimate>,
    /// The pose of every image the telemetry covers, by image id.
    pub image_poses: BTreeMap<String, PoseWithCov>,
    /// The site frames, by id.
    pub sites: BTreeMap<u32, SiteEstimate>,
    /// The attitude acquired at each drive's start.
    pub attitude_fixes: Vec<AttitudeFix>,
    /// Fallbacks taken and inputs skipped, in words (a site without a sun sighting, encoder gaps…).
    pub warnings: Vec<String>,
}

/// The estimator state at one instant.
#[derive(Debug, Clone, Copy)]
struct State {
    tdb_s: f64,
    acquisition: bool,
    drive: usize,
    p_s: Vector3<f64>,
    q: UnitQuaternion<f64>,
    cov: Matrix3<f64>,
    sigma_heading: f64,
    sigma_tilt: f64,
    distance_m: f64,
}

/// Runs the estimator on a loaded dataset.
pub fn estimate_dataset(ds: &Dataset, config: &SappConfig) -> Result<OnboardSolution> {
    with_dataset_input(ds, |input| estimate(input, config))
}

/// Calls `f` with the estimator's input drawn from `ds`.
pub fn with_dataset_input<T>(ds: &Dataset, f: impl FnOnce(&SappInput<'_>) -> T) -> T {
    let m = &ds.manifest;
    let images: Vec<ImageEpoch> =
        m.images.iter().map(|i| ImageEpoch { id: i.id.clone(), tdb_s: i.tdb_s, site: i.site }).collect();
    f(&SappInput {
        landing_site: &m.landing_site,
        rover: m.rover.as_ref(),
        sites: &m.sites,
        drives: &m.drives,
        images: &images,
        imu: &ds.imu,
        encoders: &ds.encoders,
        sun: &ds.sun,
    })
}

fn bad(
    stream: &'static str,
    index: usize,
    tdb_s: f64,
    field: &'static str,
    value: f64,
    reason: &'static str,
) -> SappError {
    SappError::BadSample { stream, index, tdb_s, field, value, reason }
}

fn check_order(stream: &'static str, times: impl Iterator<Item = f64>) -> Result<()> {
    let mut prev = f64::NEG_INFINITY;
    for (index, t) in times.enumerate() {
        if !t.is_finite() {
            return Err(bad(stream, index, t, "tdb_s", t, "not finite"));
        }
        if t <= prev {
            return Err(SappError::TimeOrder { stream, index, tdb_s: t, previous_tdb_s: prev });
        }
        prev = t;
    }
    Ok(())
}

fn validate(input: &SappInput<'_>) -> Result<()> {
    check_order("imu", input.imu.iter().map(|s| s.tdb_s))?;
    check_order("encoders", input.encoders.iter().map(|s| s.tdb_s))?;
    check_order("sun", input.sun.iter().map(|s| s.tdb_s))?;
    for (i, s) in input.imu.iter().enumerate() {
        if !(s.dt_s.is_finite() && s.dt_s > 0.0) {
            return Err(bad("imu", i, s.tdb_s, "dt_s", s.dt_s, "must be finite and positive"));
        }
        for (k, v) in s.delta_angle_rad.iter().enumerate() {
            if !v.is_finite() {
                let f = ["dtheta_x_rad", "dtheta_y_rad", "dtheta_z_rad"][k];
                return Err(bad("imu", i, s.tdb_s, f, *v, "not finite"));
            }
        }
        for (k, v) in s.delta_velocity_m_s.iter().enumerate() {
            if !v.is_finite() {
                let f = ["dv_x_m_s", "dv_y_m_s", "dv_z_m_s"][k];
                return Err(bad("imu", i, s.tdb_s, f, *v, "not finite"));
            }
        }
    }
    for (i, s) in input.encoders.iter().enumerate() {
        for v in s.steer_rad {
            if !v.is_finite() {
                return Err(bad("encoders", i, s.tdb_s, "steer_rad", v, "not finite"));
            }
        }
    }
    for (i, s) in input.sun.iter().enumerate() {
        let n = Vector3::from(s.direction_rover).norm();
        if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
            return Err(bad("sun", i, s.tdb_s, "direction_rover (norm)", n, "must be a unit vector"));
        }
        if !(s.sigma_rad.is_finite() && s.sigma_rad > 0.0) {
            return Err(bad("sun", i, s.tdb_s, "sigma_rad", s.sigma_rad, "must be finite and positive"));
        }
    }
    Ok(())
}

fn check_rover(rover: Option<&RoverConstants>) -> Result<&RoverConstants> {
    let r = rover.ok_or(SappError::NoRoverConstants)?;
    let positive = |field, value: f64| {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(SappError::BadRoverConstant { field, value, reason: "must be finite and positive" })
        }
    };
    positive("wheel_radius_m", r.wheel_radius_m)?;
    positive("encoder_counts_per_rev", r.encoder_counts_per_rev)?;
    for w in &r.wheel_positions_rover_m {
        for v in w {
            if !v.is_finite() {
                return Err(SappError::BadRoverConstant {
                    field: "wheel_positions_rover_m",
                    value: *v,
                    reason: "must be finite",
                });
            }
        }
    }
    Ok(r)
}

/// The encoder sample at `t` (within [`SAME_TIME_S`]).
fn encoder_at(encoders: &[EncoderSample], t: f64) -> Option<&EncoderSample> {
    let i = encoders.partition_point(|e| e.tdb_s < t - SAME_TIME_S);
    encoders.get(i).filter(|e| (e.tdb_s - t).abs() <= SAME_TIME_S)
}

/// The last encoder sample at or before `t`.
fn encoder_before(encoders: &[EncoderSample], t: f64) -> Option<&EncoderSample> {
    let i = encoders.partition_point(|e| e.tdb_s <= t + SAME_TIME_S);
    i.checked_sub(1).and_then(|i| encoders.get(i))
}

/// Odometry of one drive: the planar motion of each IMU sample (`None` where the encoders have
/// no sample at its time; the counts missed are applied at the next sample that has one).
fn drive_odometry(
    rover: &RoverConstants,
    encoders: &[EncoderSample],
    samples: &[ImuSample],
    start: &EncoderSample,
    warnings: &mut Vec<String>,
    drive_label: &str,
) -> Vec<Option<PlanarMotion>> {
    let per_count = std::f64::consts::TAU * rover.wheel_radius_m / rover.encoder_counts_per_rev;
    let wheels: [[f64; 2]; 6] = rover.wheel_positions_rover_m.map(|p| [p[0], p[1]]);
    let mut prev = *start;
    let mut out = Vec::with_capacity(samples.len());
    let mut gap_from: Option<f64> = None;
    for s in samples {
        let Some(e) = encoder_at(encoders, s.tdb_s) else {
            gap_from.get_or_insert(s.tdb_s - s.dt_s);
            out.push(None);
            continue;
        };
        if let Some(from) = gap_from.take() {
            warnings.push(format!(
                "{drive_label}: no encoder samples from {from:.3} to {:.3} s TDB; the wheels' counts over the gap are applied at {:.3} s",
                s.tdb_s - s.dt_s,
                s.tdb_s
            ));
        }
        let arc: [f64; 6] = std::array::from_fn(|i| (e.wheel_counts[i] - prev.wheel_counts[i]) as f64 * per_count);
        let steer: [f64; 6] = std::array::from_fn(|i| STEER_INDEX[i].map_or(0.0, |k| e.steer_rad[k]));
        out.push(six_wheel_motion(&wheels, &steer, &arc));
        prev = *e;
    }
    if let Some(from) = gap_from {
        warnings.push(format!(
            "{drive_label}: no encoder samples from {from:.3} s TDB to the drive's end; the position is held over that time"
        ));
    }
    out
}

/// Runs the estimator.
///
/// At each drive's start the rover is at rest where the previous drive left it: the tilt comes
/// from the accelerometers over the drive's first [`SappConfig::level_window_s`] (gyro-rotated to
/// the start and with the odometry's velocity at the window's end taken out), the heading from the
/// sun sightings taken since the previous drive, fused with the gyro-carried heading. Through the
/// drive, the gyros (less Mars' rotation) propagate the attitude and the six-wheel odometry the
/// position at every IMU sample. An image between drives takes the position where the rover
/// stands and the attitude acquired there (at the next drive's start).
pub fn estimate(input: &SappInput<'_>, config: &SappConfig) -> Result<OnboardSolution> {
    validate(input)?;
    let mut warnings = Vec::new();
    let ls = input.landing_site;
    let [lat, lon, radius] = ls.lander_ocentric_deg_deg_m;
    let frame = LocalFrame::at(Planetocentric::from_degrees(lat, lon, radius)?.to_xyz())?;
    let model = RotationModel::by_name(&ls.rotation_model)?;
    let rover = if input.drives.is_empty() { None } else { Some(check_rover(input.rover)?) };

    let mut states: Vec<State> = Vec::with_capacity(input.imu.len() + input.drives.len());
    let mut fixes = Vec::new();
    let mut p_s = Vector3::zeros();
    let mut q: Option<UnitQuaternion<f64>> = None;
    let mut sigma_heading: f64 = 0.0;
    let mut distance_m = 0.0;
    // Covariance: the scale term is rebuilt from the displacement, the random walk from the
    // path; the attitude's errors, shared between drives where they are, are the budget's.
    let bias_sigma = config.gyro_bias_sigmas();
    let mut budget = ErrorBudget::with_gyro_sigmas(config.tilt_sigma_rad, bias_sigma);
    let gyro_bias = Vector3::from(config.gyro_bias_rad_s);
    // The heading's drift rate, and the tilt's, from the bias left (rover z; x and y).
    let (heading_rate_sigma, tilt_rate_sigma) = (bias_sigma[2], bias_sigma[0].max(bias_sigma[1]));
    // What the gyros did to the heading since the last fix (`GyroCarry`).
    let mut carry = GyroCarry::empty();
    // The attitude the gyros carried to the last drive's end, before any levelling there.
    let mut carried_end: Option<UnitQuaternion<f64>> = None;
    let mut prev_end = f64::NEG_INFINITY;
    let mut imu_used = 0usize;
    let h = crate::attitude::horizontal();

    for (di, d) in input.drives.iter().enumerate() {
        let Some(rover) = rover else { break };
        let label = format!("drive {} of site {} (sol {})", d.id, d.site, d.sol);
        let lo = input.imu.partition_point(|s| s.tdb_s <= d.start_tdb_s + SAME_TIME_S);
        let hi = input.imu.partition_point(|s| s.tdb_s <= d.end_tdb_s + SAME_TIME_S);
        let samples = &input.imu[lo..hi];
        if samples.is_empty() {
            // A drive shorter than one IMU interval over which no wheel turned (the rover was
            // commanded and did not move: the target was already reached, or fault protection
            // stopped it at once) changes nothing; anything else without IMU data is missing data.
            let dt = input.imu.first().map_or(0.0, |s| s.dt_s);
            let counts = |t: f64| encoder_before(input.encoders, t).map(|e| e.wheel_counts);
            let at_start = counts(d.start_tdb_s);
            let still = at_start.is_some() && at_start == counts(d.end_tdb_s);
            if d.end_tdb_s - d.start_tdb_s < dt && still {
                warnings.push(format!(
                    "{label}: lasted {:.3} s, less than one IMU interval, and no wheel turned: the rover did not move; the drive is skipped",
                    d.end_tdb_s - d.start_tdb_s
                ));
                continue;
            }
            return Err(SappError::NoImu {
                drive: d.id,
                site: d.site,
                start_tdb_s: d.start_tdb_s,
                end_tdb_s: d.end_tdb_s,
            });
        }
        imu_used += samples.len();
        for w in samples.windows(2) {
            let start_next = w[1].tdb_s - w[1].dt_s;
            if (start_next - w[0].tdb_s).abs() > SAME_TIME_S.max(1e-3 * w[1].dt_s) {
                return Err(SappError::ImuGap {
                    drive: d.id,
                    site: d.site,
                    from_tdb_s: w[0].tdb_s,
                    to_tdb_s: start_next,
                });
            }
        }
        let start_enc = encoder_before(input.encoders, d.start_tdb_s).ok_or(SappError::NoEncoders {
            drive: d.id,
            site: d.site,
            start_tdb_s: d.start_tdb_s,
        })?;
        let motions = drive_odometry(rover, input.encoders, samples, start_enc, &mut warnings, &label);
        let epoch0 = epoch_from_tdb_seconds(d.start_tdb_s)?;
        let omega_s = mars_rate_s(&model, epoch0, &frame);

        // Tilt from the accelerometers over the window, in the start's rover axes. Mars' rate
        // needs the attitude: the previous drive's, or on the first drive a first pass without
        // it gives tilt and sun heading, and a second pass uses them.
        let level = |q_guess: Option<UnitQuaternion<f64>>| {
            let mut r_rel = UnitQuaternion::identity();
            let mut f_sum = Vector3::zeros();
            let mut window_s = 0.0;
            let mut v_end = Vector3::zeros();
            for (s, m) in samples.iter().zip(&motions) {
                if window_s > 0.0 && s.tdb_s > d.start_tdb_s + config.level_window_s {
                    break;
                }
                let w_b = q_guess.map_or(Vector3::zeros(), |q0| (q0 * r_rel).inverse() * omega_s);
                let dtheta = Vector3::from(s.delta_angle_rad) - (w_b + gyro_bias) * s.dt_s;
                let mid = r_rel * rotation_of(&(dtheta * 0.5));
                f_sum += mid * Vector3::from(s.delta_velocity_m_s);
                r_rel *= rotation_of(&dtheta);
                window_s += s.dt_s;
                v_end = m.map_or(Vector3::zeros(), |m| r_rel * Vector3::new(m.dx_m, m.dy_m, 0.0) / s.dt_s);
            }
            tilt_from_down(&(v_end - f_sum))
        };
        let first_move = samples
            .iter()
            .zip(&motions)
            .find(|(_, m)| m.is_some_and(|m| m.dx_m != 0.0 || m.dy_m != 0.0 || m.dpsi_rad != 0.0))
            .map_or(d.end_tdb_s, |(s, _)| s.tdb_s - s.dt_s);
        let at_rest: Vec<&SunObservation> = input
            .sun
            .iter()
            .filter(|s| s.tdb_s > prev_end + SAME_TIME_S && s.tdb_s <= first_move + SAME_TIME_S)
            .collect();
        let mut tilt = level(q);
        if q.is_none()
            && let Some(t) = tilt
            && let Some((psi, _, _)) = sun_heading(&at_rest, t, &frame, config, &mut Vec::new(), &label)?
        {
            tilt = level(Some(attitude(psi, t))).or(tilt);
        }
        let levelled = tilt.is_some();
        let tilt = match tilt {
            Some(t) => t,
            None => match q {
                Some(q0) => {
                    warnings.push(format!(
                        "{label}: no gravity direction from the accelerometers; tilt carried by the gyros"
                    ));
                    tilt_of(&q0)
                }
                None => return Err(SappError::NoTilt { drive: d.id, site: d.site, reason: "zero specific force" }),
            },
        };

        // Heading from the sun sightings at rest since the previous drive.
        let sun_fix = sun_heading(&at_rest, tilt, &frame, config, &mut warnings, &label)?;
        let sun = sun_fix.as_ref().map(|(p, s, _)| (*p, *s));
        let sun_tdb = sun_fix.map(|(_, _, t)| t).unwrap_or_default();
        let gyro = q.map(|q0| (heading_of(&q0), sigma_heading));
        if levelled && let Some(ce) = carried_end {
            let w = (attitude(heading_of(&ce), tilt) * ce.inverse()).scaled_axis();
            carry.tilt_innovation_rad = w.iter().all(|v| v.is_finite()).then_some([w.x, w.y]);
        }
        let gyro_carry = q.map(|_| carry);
        carry = GyroCarry::empty();
        // The heading, and the fix it takes in (its σ and weight) for the error budget.
        let mut fix = None;
        let (heading, sigma, source) = match (sun, gyro) {
            (Some((ps, ss)), Some((pg, sg))) => {
                let (ws, wg) = (ss.powi(-2), sg.max(1e-12).powi(-2));
                let psi = ps + wg / (ws + wg) * wrap_pi(pg - ps);
                fix = Some((ss, ws / (ws + wg)));
                (psi, (ws + wg).powi(-1).sqrt(), HeadingSource::SunAndGyro { sightings: sun_tdb.len() })
            }
            (Some((ps, ss)), None) => {
                fix = Some((ss, 1.0));
                (ps, ss, HeadingSource::Sun { sightings: sun_tdb.len() })
            }
            (None, Some((pg, sg))) => {
                warnings.push(format!(
                    "{label}: no usable sun sighting at rest; heading propagated by the gyros from the previous drive (σ {:.2}°)",
                    sg.to_degrees()
                ));
                (pg, sg, HeadingSource::Gyro)
            }
            (None, None) => match config.initial_heading_rad {
                Some(psi) => {
                    warnings.push(format!("{label}: no usable sun sighting; the configured initial heading is used"));
                    fix = Some((config.initial_heading_sigma_rad, 1.0));
                    (psi, config.initial_heading_sigma_rad, HeadingSource::Configured)
                }
                None => return Err(SappError::NoHeading { drive: d.id, site: d.site, start_tdb_s: d.start_tdb_s }),
            },
        };
        let heading = wrap_pi(heading);
        fixes.push(AttitudeFix {
            drive_index: di,
            site: d.site,
            tdb_s: d.start_tdb_s,
            tilt,
            heading_rad: heading,
            heading_sigma_rad: sigma,
            source,
            sun_heading_rad: sun.map(|s| s.0),
            gyro_heading_rad: gyro.map(|g| g.0),
            sun_tdb_s: sun_tdb,
            sun_heading_sigma_rad: sun.map(|s| s.1),
            gyro_carry,
        });
        let mut qd = attitude(heading, tilt);
        if levelled {
            budget.level(qd.to_rotation_matrix().matrix());
        }
        if let Some((sigma_fix, weight)) = fix {
            budget.fix_heading(sigma_fix, weight);
        }
        sigma_heading = sigma;
        let mut sigma_tilt = config.tilt_sigma_rad;
        let scale_cov = |p: &Vector3<f64>| config.odometry_scale_sigma.powi(2) * p * p.transpose();
        let cov_of = |p: &Vector3<f64>, budget: &ErrorBudget, dist: f64| {
            scale_cov(p) + budget.position_cov() + h * (config.odometry_random_walk_m2_per_m * dist)
        };
        states.push(State {
            tdb_s: d.start_tdb_s,
            acquisition: true,
            drive: di,
            p_s,
            q: qd,
            cov: cov_of(&p_s, &budget, distance_m),
            sigma_heading,
            sigma_tilt,
            distance_m,
        });

        // Propagation at the IMU rate. `integral` is what a bias b does to the attitude over the
        // drive, `δφ = integral · b`: `δφ̇ = R b − ω_M × δφ` (Mars' rate is taken out through the
        // estimated attitude, so an attitude error leaks its rate in).
        let mut integral = Matrix3::zeros();
        let omega_cross = omega_s.cross_matrix();
        // And what a heading error at the start does: `δφ = heading_turn · δψ`.
        let mut heading_turn = Vector3::z();
        for (s, m) in samples.iter().zip(&motions) {
            let dtheta = Vector3::from(s.delta_angle_rad) - (qd.inverse() * omega_s + gyro_bias) * s.dt_s;
            let q_mid = qd * rotation_of(&(dtheta * 0.5));
            let mut dp = Vector3::zeros();
            if let Some(m) = m {
                let (turn, _) = blended_turn(m, dtheta.z);
                let [cx, cy] = chord_mid_axes(m, turn);
                dp = q_mid * Vector3::new(cx, cy, 0.0);
                p_s += dp;
                distance_m += m.dx_m.hypot(m.dy_m);
            }
            let r_mid = q_mid.to_rotation_matrix();
            budget.step(&dp, r_mid.matrix(), s.dt_s);
            integral += (r_mid.matrix() - omega_cross * integral) * s.dt_s;
            heading_turn -= omega_cross * heading_turn * s.dt_s;
            carry.duration_s += s.dt_s;
            carry.turned_rad += dtheta.z.abs();
            qd *= rotation_of(&dtheta);
            sigma_heading += heading_rate_sigma * s.dt_s + config.gyro_scale_sigma * dtheta.z.abs();
            sigma_tilt += tilt_rate_sigma * s.dt_s;
            states.push(State {
                tdb_s: s.tdb_s,
                acquisition: false,
                drive: di,
                p_s,
                q: qd,
                cov: cov_of(&p_s, &budget, distance_m),
                sigma_heading,
                sigma_tilt,
                distance_m,
            });
        }
        // The heading moved by g · δφ (g at the end).
        let h = integral.transpose() * heading_gradient(&qd);
        for (c, hk) in carry.bias_sensitivity_s.iter_mut().zip(h.iter()) {
            *c += hk;
        }
        carry.tilt_bias_sensitivity_s = [
            [integral[(0, 0)], integral[(0, 1)], integral[(0, 2)]],
            [integral[(1, 0)], integral[(1, 1)], integral[(1, 2)]],
        ];
        carry.tilt_heading_sensitivity = [heading_turn.x, heading_turn.y];
        carried_end = Some(qd);
        // Levelled again at the drive's end; the heading is the gyros'.
        let drive_states = &states[states.len() - samples.len()..];
        if let Some(t_end) = level_at_end(samples, &motions, drive_states, config.end_level_window_s) {
            qd = attitude(heading_of(&qd), t_end);
            budget.level(qd.to_rotation_matrix().matrix());
            sigma_tilt = config.tilt_sigma_rad;
            let last = drive_states[drive_states.len() - 1];
            states.push(State { acquisition: true, q: qd, cov: cov_of(&p_s, &budget, distance_m), sigma_tilt, ..last });
        }
        q = Some(qd);
        prev_end = samples.last().map_or(d.end_tdb_s, |s| s.tdb_s);
    }
    if imu_used < input.imu.len() {
        warnings.push(format!("{} IMU samples lie outside every drive and were not used", input.imu.len() - imu_used));
    }

    // Site frames: each begins where the rover is at its first image or drive.
    let mut sites = BTreeMap::new();
    for site in input.sites {
        let first_image = input.images.iter().filter(|i| i.site == site.id).map(|i| i.tdb_s).reduce(f64::min);
        let first_drive = input.drives.iter().filter(|d| d.site == site.id).map(|d| d.start_tdb_s).reduce(f64::min);
        let Some(t) = [first_image, first_drive].into_iter().flatten().reduce(f64::min) else {
            warnings.push(format!("site {}: no image or drive; no site frame estimated", site.id));
            continue;
        };
        let Some(st) = state_at(&states, t) else {
            warnings.push(format!("site {}: no drive telemetry at all; no site frame estimated", site.id));
            continue;
        };
        sites.insert(
            site.id,
            SiteEstimate {
                id: site.id,
                parent: site.parent,
                t_s_site: Pose::from_parts(UnitQuaternion::identity(), st.p_s),
                t_parent_site: Pose::identity(),
                position_cov_s_m2: st.cov,
                distance_m: st.distance_m,
                tdb_s: t,
            },
        );
    }
    let t_s_sites: BTreeMap<u32, Pose<S, Site>> = sites.iter().map(|(k, v)| (*k, v.t_s_site)).collect();
    for s in sites.values_mut() {
        if let Some(parent) = s.parent {
            match t_s_sites.get(&parent) {
                Some(tp) => s.t_parent_site = (tp.inverse() * s.t_s_site).relabel(),
                None => warnings.push(format!("site {}: its parent site {parent} has no estimate", s.id)),
            }
        } else {
            s.t_parent_site = s.t_s_site.relabel();
        }
    }

    let pose_of = |st: &State, site: u32| -> Option<PoseWithCov> {
        let t_s_site = t_s_sites.get(&site)?;
        let t_s_rover: Pose<S, Rover> = Pose::from_parts(st.q, st.p_s);
        Some(PoseWithCov {
            t_s_rover,
            t_site_rover: t_s_site.inverse() * t_s_rover,
            site,
            position_cov_s_m2: st.cov,
            heading_sigma_rad: st.sigma_heading,
            tilt_sigma_rad: st.sigma_tilt,
            distance_m: st.distance_m,
        })
    };
    let mut samples = Vec::with_capacity(states.len());
    for st in states.iter().filter(|s| !s.acquisition) {
        let site = input.drives.get(st.drive).map_or(0, |d| d.site);
        if let Some(pose) = pose_of(st, site) {
            samples.push(SampleEstimate { tdb_s: st.tdb_s, drive_index: st.drive, pose });
        }
    }
    let mut image_poses = BTreeMap::new();
    let mut unposed = 0usize;
    for img in input.images {
        match state_at(&states, img.tdb_s).and_then(|st| pose_of(&st, img.site)) {
            Some(p) => {
                image_poses.insert(img.id.clone(), p);
            }
            None => unposed += 1,
        }
    }
    if unposed > 0 {
        warnings
            .push(format!("{unposed} images have no onboard pose (no drive telemetry, or their site has no estimate)"));
    }
    for w in &warnings {
        tracing::warn!("{w}");
    }
    Ok(OnboardSolution { samples, image_poses, sites, attitude_fixes: fixes, warnings })
}

/// The tilt at a drive's end, in the end's rover axes, from the accelerometer increments over the
/// drive's last `window_s`: `g T = Δv − ∫ f dt`, with the specific force taken into S by each
/// sample's propagated attitude and `Δv` the odometry's velocity change from the window's first
/// moving interval to its last (mid-interval to mid-interval, the force integrated over the same
/// span), then brought into the end's axes by the propagated attitude there. The propagated
/// attitude's own tilt error is common to the window and cancels; its change over the window is
/// the gyros'. `None` when the window holds fewer than two moving intervals (a drive that ended
/// at rest is levelled by the next drive's start) or the result is not finite.
fn level_at_end(
    samples: &[ImuSample],
    motions: &[Option<PlanarMotion>],
    states: &[State],
    window_s: f64,
) -> Option<Tilt> {
    let (n, end) = (samples.len().min(motions.len()).min(states.len()), samples.last()?.tdb_s);
    let lo = samples[..n].partition_point(|s| s.tdb_s <= end - window_s);
    let moving = |k: &usize| motions[*k].is_some_and(|m| m.dx_m != 0.0 || m.dy_m != 0.0);
    let a = (lo..n).find(moving)?;
    let b = (lo..n).rfind(moving)?;
    if b <= a + 1 {
        return None;
    }
    // The attitude at the middle of interval k.
    let mid = |k: usize| if k == 0 { states[0].q } else { states[k - 1].q.slerp(&states[k].q, 0.5) };
    let velocity = |k: usize| {
        let m = motions[k]?;
        Some(mid(k) * Vector3::new(m.dx_m, m.dy_m, 0.0) / samples[k].dt_s)
    };
    let force = |k: usize| mid(k) * Vector3::from(samples[k].delta_velocity_m_s);
    let mut f_int = 0.5 * (force(a) + force(b));
    for k in a + 1..b {
        f_int += force(k);
    }
    let g_t = velocity(b)? - velocity(a)? - f_int;
    let down_end = states[n - 1].q.inverse() * g_t;
    tilt_from_down(&down_end).filter(|t| t.roll_rad.is_finite() && t.pitch_rad.is_finite())
}

/// The heading from sun sightings with the rover at `tilt`: the weighted circular mean, its 1-σ
/// and the times used; `None` when no sighting is usable (each skipped one gets a warning).
fn sun_heading(
    sightings: &[&SunObservation],
    tilt: Tilt,
    frame: &LocalFrame,
    config: &SappConfig,
    warnings: &mut Vec<String>,
    label: &str,
) -> Result<Option<(f64, f64, Vec<f64>)>> {
    let mut sum = (0.0, 0.0, 0.0);
    let mut used = Vec::new();
    for s in sightings {
        let sun_s = sun_direction_s(epoch_from_tdb_seconds(s.tdb_s)?, frame);
        let el = (-sun_s.z).clamp(-1.0, 1.0).asin();
        if el < config.min_sun_elevation_rad || el > config.max_sun_elevation_rad {
            warnings.push(format!(
                "{label}: sun sighting at {:.3} s TDB skipped: sun elevation {:.1}° outside {:.0}°..{:.0}°",
                s.tdb_s,
                el.to_degrees(),
                config.min_sun_elevation_rad.to_degrees(),
                config.max_sun_elevation_rad.to_degrees()
            ));
            continue;
        }
        let Some(psi) = heading_from_sun(&Vector3::from(s.direction_rover).normalize(), &sun_s, tilt) else {
            warnings.push(format!("{label}: sun sighting at {:.3} s TDB skipped: sun at the zenith", s.tdb_s));
            continue;
        };
        let w = sun_heading_sigma(s.sigma_rad, el, config.tilt_sigma_rad).powi(-2);
        sum = (sum.0 + w * psi.sin(), sum.1 + w * psi.cos(), sum.2 + w);
        used.push(s.tdb_s);
    }
    Ok((!used.is_empty()).then(|| (sum.0.atan2(sum.1), sum.2.powi(-1).sqrt(), used)))
}

/// The state at time `t`: inside a drive, interpolated between its samples; between drives, the
/// next drive's acquisition (the rover stands where the last drive left it, with the attitude
/// acquired there); after the last drive, its end. `None` without any state.
fn state_at(states: &[State], t: f64) -> Option<State> {
    let i = states.partition_point(|s| s.tdb_s < t - SAME_TIME_S);
    let Some(next) = states.get(i) else { return states.last().copied() };
    if next.acquisition || (next.tdb_s - t).abs() <= SAME_TIME_S || i == 0 {
        return Some(*next);
    }
    let prev = states[i - 1];
    let f = ((t - prev.tdb_s) / (next.tdb_s - prev.tdb_s)).clamp(0.0, 1.0);
    Some(State {
        tdb_s: t,
        p_s: prev.p_s + (next.p_s - prev.p_s) * f,
        q: prev.q.slerp(&next.q, f),
        distance_m: prev.distance_m + (next.distance_m - prev.distance_m) * f,
        ..*next
    })
}
