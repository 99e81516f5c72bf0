//! Scene and noise configuration of the simulated rover.
//!
//! The *scene* ([`RoverConfig`]: geometry, speeds, where the site is on Mars) and the *noise*
//! ([`RoverNoiseConfig`]: slip, IMU, encoders, sun sightings) are kept apart, as COLMAP keeps scene
//! and noise options apart: the same scene can be driven with and without errors. Every struct
//! has a `Default` holding MER values (sources in `docs/notes/sim-rover.md`), every field carries
//! its unit in its name, and every struct deserialises from RON with missing fields defaulted.

use serde::{Deserialize, Serialize};

use super::RoverError;
use super::slip::SlipConfig;

/// The rocker-bogie geometry of the rover, in the rover frame (+X forward, +Y right, +Z down,
/// origin at the middle of the deck projected to the ground, which in this model is also the
/// centre of the middle-wheel axle line). Lengths in metres; heights are positive up, measured
/// from the ground plane on which the rover stands at rest on flat ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RoverGeometry {
    /// Wheel radius (MER: 0.125 m, a 0.25 m wheel).
    pub wheel_radius_m: f64,
    /// X of the front wheel axles.
    pub front_x_m: f64,
    /// X of the rear wheel axles (negative).
    pub rear_x_m: f64,
    /// Half the track: |Y| of every wheel centre.
    pub half_track_m: f64,
    /// X of the rocker pivot (the body differential axis).
    pub differential_x_m: f64,
    /// Height of the rocker pivot above the ground.
    pub differential_height_m: f64,
    /// X of the bogie pivot (between the middle and rear wheels).
    pub bogie_x_m: f64,
    /// Height of the bogie pivot above the ground.
    pub bogie_height_m: f64,
}

impl Default for RoverGeometry {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.125,
            front_x_m: 0.70,
            rear_x_m: -0.65,
            half_track_m: 0.58,
            differential_x_m: 0.10,
            differential_height_m: 0.45,
            bogie_x_m: -0.30,
            bogie_height_m: 0.30,
        }
    }
}

impl RoverGeometry {
    /// Checks the geometry: finite, positive, and in the order front > differential > middle (0)
    /// > bogie pivot > rear, pivots above the wheel centres.
    pub fn validate(&self) -> Result<(), RoverError> {
        let r = self.wheel_radius_m;
        positive("geometry.wheel_radius_m", r)?;
        positive("geometry.half_track_m", self.half_track_m)?;
        finite("geometry.front_x_m", self.front_x_m)?;
        finite("geometry.rear_x_m", self.rear_x_m)?;
        finite("geometry.differential_x_m", self.differential_x_m)?;
        finite("geometry.bogie_x_m", self.bogie_x_m)?;
        finite("geometry.differential_height_m", self.differential_height_m)?;
        finite("geometry.bogie_height_m", self.bogie_height_m)?;
        if self.front_x_m <= 2.0 * r {
            return Err(bad(
                "geometry.front_x_m",
                self.front_x_m,
                "front wheels must be ahead of the middle wheels by more than a wheel diameter",
            ));
        }
        if self.rear_x_m >= -2.0 * r {
            return Err(bad(
                "geometry.rear_x_m",
                self.rear_x_m,
                "rear wheels must be behind the middle wheels by more than a wheel diameter",
            ));
        }
        if !(self.bogie_x_m < 0.0 && self.bogie_x_m > self.rear_x_m) {
            return Err(bad(
                "geometry.bogie_x_m",
                self.bogie_x_m,
                "the bogie pivot must lie between the middle (x = 0) and rear wheels",
            ));
        }
        if !(self.differential_x_m > self.bogie_x_m && self.differential_x_m < self.front_x_m) {
            return Err(bad(
                "geometry.differential_x_m",
                self.differential_x_m,
                "the rocker pivot must lie between the bogie pivot and the front wheels",
            ));
        }
        if self.bogie_height_m <= r {
            return Err(bad(
                "geometry.bogie_height_m",
                self.bogie_height_m,
                "the bogie pivot must be above the wheel centres",
            ));
        }
        if self.differential_height_m <= r {
            return Err(bad(
                "geometry.differential_height_m",
                self.differential_height_m,
                "the rocker pivot must be above the wheel centres",
            ));
        }
        Ok(())
    }
}

/// The scene: the rover, how it drives, and where it is on Mars.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RoverConfig {
    /// Rocker-bogie geometry.
    pub geometry: RoverGeometry,
    /// Commanded driving speed of the rover origin along straights and arcs, m/s (MER: ≤ 0.05).
    pub drive_speed_m_s: f64,
    /// Commanded yaw rate of a turn in place, degrees per second.
    pub turn_rate_deg_s: f64,
    /// Rate of the IMU, encoder and truth samples, Hz (MER: 8 Hz).
    pub sample_rate_hz: f64,
    /// Magnitude of the local gravity (gravitation plus centrifugal), m/s².
    pub gravity_m_s2: f64,
    /// Planetocentric latitude of the landing site (origin of the S frame), degrees.
    pub lander_lat_deg: f64,
    /// East longitude of the landing site, degrees.
    pub lander_lon_east_deg: f64,
    /// Height of the landing site above the IAU ellipsoid, metres.
    pub lander_height_m: f64,
    /// Origin of the site frame in the S frame (north, east, down), metres; the site frame's axes
    /// are parallel to the S frame's.
    pub site_origin_s_m: [f64; 3],
    /// Pose of the rover before its first drive: north in the site frame, metres.
    pub initial_north_m: f64,
    /// Pose of the rover before its first drive: east in the site frame, metres.
    pub initial_east_m: f64,
    /// Pose of the rover before its first drive: heading from north toward east, degrees.
    pub initial_heading_deg: f64,
    /// A roll or pitch beyond this stops the drive with [`RoverError::TiltLimit`], degrees.
    pub max_tilt_deg: f64,
    /// Sun sightings are skipped when the sun is lower than this above the horizon, degrees.
    pub min_sun_elevation_deg: f64,
    /// A waypoint farther than this from the rover's estimate is refused, metres.
    pub max_waypoint_distance_m: f64,
    /// Upper bound on the samples of one drive (guards memory against a runaway plan).
    pub max_samples: usize,
    /// The onboard hazard avoidance that `AutoNav` commands drive under.
    pub autonav: super::autonav::AutoNavConfig,
}

impl Default for RoverConfig {
    fn default() -> Self {
        Self {
            geometry: RoverGeometry::default(),
            drive_speed_m_s: 0.05,
            turn_rate_deg_s: 2.0,
            sample_rate_hz: 8.0,
            gravity_m_s2: 3.71,
            // Spirit (MER-A) at Columbia Memorial Station, Gusev crater.
            lander_lat_deg: -14.5692,
            lander_lon_east_deg: 175.4729,
            lander_height_m: 0.0,
            site_origin_s_m: [0.0, 0.0, 0.0],
            initial_north_m: 0.0,
            initial_east_m: 0.0,
            initial_heading_deg: 0.0,
            max_tilt_deg: 45.0,
            min_sun_elevation_deg: 0.0,
            max_waypoint_distance_m: 1_000.0,
            max_samples: 1_000_000,
            autonav: super::autonav::AutoNavConfig::default(),
        }
    }
}

impl RoverConfig {
    /// Checks every field; the error names the first field at fault.
    pub fn validate(&self) -> Result<(), RoverError> {
        self.geometry.validate()?;
        positive("drive_speed_m_s", self.drive_speed_m_s)?;
        positive("turn_rate_deg_s", self.turn_rate_deg_s)?;
        positive("sample_rate_hz", self.sample_rate_hz)?;
        positive("gravity_m_s2", self.gravity_m_s2)?;
        finite("lander_lat_deg", self.lander_lat_deg)?;
        if self.lander_lat_deg.abs() > 90.0 {
            return Err(bad("lander_lat_deg", self.lander_lat_deg, "latitude must be within ±90°"));
        }
        finite("lander_lon_east_deg", self.lander_lon_east_deg)?;
        finite("lander_height_m", self.lander_height_m)?;
        for v in self.site_origin_s_m {
            finite("site_origin_s_m", v)?;
        }
        finite("initial_north_m", self.initial_north_m)?;
        finite("initial_east_m", self.initial_east_m)?;
        finite("initial_heading_deg", self.initial_heading_deg)?;
        positive("max_tilt_deg", self.max_tilt_deg)?;
        if self.max_tilt_deg >= 80.0 {
            return Err(bad("max_tilt_deg", self.max_tilt_deg, "must be below 80°"));
        }
        finite("min_sun_elevation_deg", self.min_sun_elevation_deg)?;
        positive("max_waypoint_distance_m", self.max_waypoint_distance_m)?;
        if self.max_samples == 0 {
            return Err(bad("max_samples", 0.0, "must be at least 1"));
        }
        self.autonav.validate()
    }

    /// The sample interval, seconds.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.sample_rate_hz
    }
}

/// Errors of the IMU, modelled on the Litton LN-200 (the MER IMU). Each run draws its constant
/// biases and scale-factor errors once, per axis, from zero-mean normals of these sigmas.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ImuNoiseConfig {
    /// Gyro bias (turn-on to turn-on), 1σ, degrees per hour.
    pub gyro_bias_sigma_deg_h: f64,
    /// Gyro angle random walk, degrees per √hour.
    pub gyro_arw_deg_sqrt_h: f64,
    /// Gyro scale-factor error, 1σ, parts per million.
    pub gyro_scale_factor_sigma_ppm: f64,
    /// Quantum of the delta-angle output, radians (0 = none).
    pub gyro_quantum_rad: f64,
    /// Accelerometer bias, 1σ, micro-g (1 µg = 9.80665e-6 m/s²).
    pub accel_bias_sigma_ug: f64,
    /// Accelerometer velocity random walk, m/s per √hour.
    pub accel_vrw_m_s_sqrt_h: f64,
    /// Accelerometer scale-factor error, 1σ, parts per million.
    pub accel_scale_factor_sigma_ppm: f64,
    /// Quantum of the delta-velocity output, m/s (0 = none).
    pub accel_quantum_m_s: f64,
}

impl Default for ImuNoiseConfig {
    fn default() -> Self {
        Self {
            gyro_bias_sigma_deg_h: 1.0,
            gyro_arw_deg_sqrt_h: 0.07,
            gyro_scale_factor_sigma_ppm: 100.0,
            gyro_quantum_rad: 2f64.powi(-19),
            accel_bias_sigma_ug: 300.0,
            accel_vrw_m_s_sqrt_h: 0.03,
            accel_scale_factor_sigma_ppm: 300.0,
            accel_quantum_m_s: 2f64.powi(-14),
        }
    }
}

impl ImuNoiseConfig {
    /// No IMU error at all.
    pub fn zero() -> Self {
        Self {
            gyro_bias_sigma_deg_h: 0.0,
            gyro_arw_deg_sqrt_h: 0.0,
            gyro_scale_factor_sigma_ppm: 0.0,
            gyro_quantum_rad: 0.0,
            accel_bias_sigma_ug: 0.0,
            accel_vrw_m_s_sqrt_h: 0.0,
            accel_scale_factor_sigma_ppm: 0.0,
            accel_quantum_m_s: 0.0,
        }
    }

    fn validate(&self) -> Result<(), RoverError> {
        non_negative("imu.gyro_bias_sigma_deg_h", self.gyro_bias_sigma_deg_h)?;
        non_negative("imu.gyro_arw_deg_sqrt_h", self.gyro_arw_deg_sqrt_h)?;
        non_negative("imu.gyro_scale_factor_sigma_ppm", self.gyro_scale_factor_sigma_ppm)?;
        non_negative("imu.gyro_quantum_rad", self.gyro_quantum_rad)?;
        non_negative("imu.accel_bias_sigma_ug", self.accel_bias_sigma_ug)?;
        non_negative("imu.accel_vrw_m_s_sqrt_h", self.accel_vrw_m_s_sqrt_h)?;
        non_negative("imu.accel_scale_factor_sigma_ppm", self.accel_scale_factor_sigma_ppm)?;
        non_negative("imu.accel_quantum_m_s", self.accel_quantum_m_s)?;
        Ok(())
    }
}

/// Errors of the wheel odometry: wheel radius, motor encoders, steering potentiometers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EncoderNoiseConfig {
    /// Relative error of each wheel's true radius against the nominal one, 1σ (0.01 = 1 %).
    pub wheel_radius_error_sigma: f64,
    /// Encoder counts per wheel revolution (motor encoder counts × gear reduction).
    pub counts_per_wheel_rev: u32,
    /// Constant offset of each steering potentiometer, 1σ, degrees.
    pub steer_offset_sigma_deg: f64,
    /// White noise of each steering reading, 1σ, degrees.
    pub steer_noise_sigma_deg: f64,
    /// Quantum of a steering reading, degrees (0 = none).
    pub steer_quantum_deg: f64,
}

impl Default for EncoderNoiseConfig {
    fn default() -> Self {
        Self {
            wheel_radius_error_sigma: 0.01,
            counts_per_wheel_rev: 64 * 1_500,
            steer_offset_sigma_deg: 0.1,
            steer_noise_sigma_deg: 0.05,
            steer_quantum_deg: 360.0 / 4096.0,
        }
    }
}

impl EncoderNoiseConfig {
    /// Exact odometry: no radius error, no steering error (the encoder still counts whole counts).
    pub fn zero() -> Self {
        Self {
            wheel_radius_error_sigma: 0.0,
            counts_per_wheel_rev: 64 * 1_500,
            steer_offset_sigma_deg: 0.0,
            steer_noise_sigma_deg: 0.0,
            steer_quantum_deg: 0.0,
        }
    }

    fn validate(&self) -> Result<(), RoverError> {
        non_negative("encoders.wheel_radius_error_sigma", self.wheel_radius_error_sigma)?;
        if self.wheel_radius_error_sigma > 0.2 {
            return Err(bad("encoders.wheel_radius_error_sigma", self.wheel_radius_error_sigma, "must be at most 0.2"));
        }
        if self.counts_per_wheel_rev == 0 {
            return Err(bad("encoders.counts_per_wheel_rev", 0.0, "must be at least 1"));
        }
        non_negative("encoders.steer_offset_sigma_deg", self.steer_offset_sigma_deg)?;
        non_negative("encoders.steer_noise_sigma_deg", self.steer_noise_sigma_deg)?;
        non_negative("encoders.steer_quantum_deg", self.steer_quantum_deg)?;
        Ok(())
    }
}

/// Errors of the Pancam sun sightings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SunNoiseConfig {
    /// Angular error of the measured sun direction, 1σ per axis across the line of sight, degrees.
    pub sigma_deg: f64,
}

impl Default for SunNoiseConfig {
    fn default() -> Self {
        Self { sigma_deg: 0.2 }
    }
}

/// All the errors of one simulated rover.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct RoverNoiseConfig {
    /// Wheel slip.
    pub slip: SlipConfig,
    /// IMU errors.
    pub imu: ImuNoiseConfig,
    /// Odometry errors.
    pub encoders: EncoderNoiseConfig,
    /// Sun-sighting errors.
    pub sun: SunNoiseConfig,
}

impl RoverNoiseConfig {
    /// No error anywhere: no slip, perfect IMU, exact wheels, exact sun sightings.
    pub fn zero() -> Self {
        Self {
            slip: SlipConfig::zero(),
            imu: ImuNoiseConfig::zero(),
            encoders: EncoderNoiseConfig::zero(),
            sun: SunNoiseConfig { sigma_deg: 0.0 },
        }
    }

    /// Checks every field; the error names the first field at fault.
    pub fn validate(&self) -> Result<(), RoverError> {
        self.slip.validate()?;
        self.imu.validate()?;
        self.encoders.validate()?;
        non_negative("sun.sigma_deg", self.sun.sigma_deg)?;
        if self.sun.sigma_deg > 10.0 {
            return Err(bad("sun.sigma_deg", self.sun.sigma_deg, "must be at most 10°"));
        }
        Ok(())
    }
}

pub(crate) fn bad(field: &'static str, value: f64, reason: &'static str) -> RoverError {
    RoverError::InvalidConfig { field, value, reason }
}

pub(crate) fn finite(field: &'static str, value: f64) -> Result<(), RoverError> {
    if value.is_finite() { Ok(()) } else { Err(bad(field, value, "must be finite")) }
}

pub(crate) fn positive(field: &'static str, value: f64) -> Result<(), RoverError> {
    if value.is_finite() && value > 0.0 { Ok(()) } else { Err(bad(field, value, "must be finite and positive")) }
}

pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<(), RoverError> {
    if value.is_finite() && value >= 0.0 { Ok(()) } else { Err(bad(field, value, "must be finite and not negative")) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_round_trip_through_ron() {
        RoverConfig::default().validate().unwrap();
        RoverNoiseConfig::default().validate().unwrap();
        RoverNoiseConfig::zero().validate().unwrap();
        let text = ron::to_string(&RoverNoiseConfig::default()).unwrap();
        let back: RoverNoiseConfig = ron::from_str(&text).unwrap();
        assert_eq!(back, RoverNoiseConfig::default());
        // Missing fields take their defaults.
        let partial: RoverConfig = ron::from_str("(drive_speed_m_s: 0.03)").unwrap();
        assert!((partial.drive_speed_m_s - 0.03).abs() < 1e-15);
        assert!((partial.geometry.wheel_radius_m - 0.125).abs() < 1e-15);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut c = RoverConfig::default();
        c.geometry.wheel_radius_m = -1.0;
        assert!(matches!(c.validate(), Err(RoverError::InvalidConfig { field: "geometry.wheel_radius_m", .. })));
        let c = RoverConfig { sample_rate_hz: f64::NAN, ..RoverConfig::default() };
        assert!(matches!(c.validate(), Err(RoverError::InvalidConfig { field: "sample_rate_hz", .. })));
        let mut c = RoverConfig::default();
        c.geometry.bogie_x_m = 0.2;
        assert!(matches!(c.validate(), Err(RoverError::InvalidConfig { field: "geometry.bogie_x_m", .. })));
        let mut n = RoverNoiseConfig::default();
        n.imu.gyro_arw_deg_sqrt_h = -0.1;
        assert!(matches!(n.validate(), Err(RoverError::InvalidConfig { field: "imu.gyro_arw_deg_sqrt_h", .. })));
        let mut n = RoverNoiseConfig::default();
        n.encoders.counts_per_wheel_rev = 0;
        let e = n.validate().unwrap_err();
        assert!(e.to_string().contains("encoders.counts_per_wheel_rev"), "{e}");
    }
}
