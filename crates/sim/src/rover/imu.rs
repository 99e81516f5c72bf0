//! The IMU: an LN-200-like strapdown unit whose axes are the rover frame's (+X forward, +Y
//! right, +Z down), at the rover origin.
//!
//! Each sample holds the *integrated increments* over the interval that ends at its time, as the
//! LN-200 outputs them: the delta-angle `Δθ = ∫ ω_ib dt` (inertial angular rate of the rover, so
//! Mars' spin is in it) and the delta-velocity `Δv = ∫ f dt` (specific force `f = a − g_grav`;
//! at rest on level ground `f = (0, 0, −g)`: the accelerometers feel the ground pushing *up*,
//! along −Z). True increments, with ω_M the rotation of Mars and g the local gravity along +Z of
//! the site frame:
//!
//! - `Δθ = log(R_kᵀ R_{k+1}) + R_midᵀ ω_M,site Δt`
//! - `Δv = R_midᵀ [ (v_{k+1} − v_k) + (2 ω_M,site × v̄ − g ẑ) Δt ]` (Coriolis included,
//!   centrifugal inside `g`)
//!
//! Measured, per axis: `Δθ̃ = (1 + k_g) Δθ + b_g Δt + N_g √Δt · n` and
//! `Δṽ = (1 + k_a) Δv + b_a Δt + N_a √Δt · n`, with constant bias `b`, scale factor `k` (drawn once per rover), angle / velocity
//! random walk `N` and unit white noise `n`, then quantised with the remainder carried into the
//! next sample (so quantisation adds no drift).

use nalgebra::{UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::config::ImuNoiseConfig;

/// Standard gravity, m/s², for converting micro-g.
pub const STANDARD_GRAVITY_M_S2: f64 = 9.806_65;

/// One IMU output: increments over `(tdb_s − dt_s, tdb_s]`, rover-frame axes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// End of the interval, seconds past J2000.0 TDB.
    pub tdb_s: f64,
    /// Length of the interval, seconds.
    pub dt_s: f64,
    /// Delta-angle (integrated inertial angular rate), radians, rover axes.
    pub delta_angle_rad: Vector3<f64>,
    /// Delta-velocity (integrated specific force), m/s, rover axes.
    pub delta_velocity_m_s: Vector3<f64>,
}

/// The constant errors drawn for one IMU (truth, for scoring an estimator).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuErrors {
    /// Gyro bias, rad/s, rover axes.
    pub gyro_bias_rad_s: Vector3<f64>,
    /// Gyro scale-factor error (fraction).
    pub gyro_scale_factor: Vector3<f64>,
    /// Accelerometer bias, m/s², rover axes.
    pub accel_bias_m_s2: Vector3<f64>,
    /// Accelerometer scale-factor error (fraction).
    pub accel_scale_factor: Vector3<f64>,
    /// Angle random walk, rad/√s.
    pub gyro_arw_rad_sqrt_s: f64,
    /// Velocity random walk, (m/s)/√s.
    pub accel_vrw_m_s_sqrt_s: f64,
}

impl ImuErrors {
    /// The constant errors as the dataset's truth records them (`truth/summary.ron`, `imu`).
    pub fn truth(&self) -> dataset::truth::ImuErrorTruth {
        dataset::truth::ImuErrorTruth {
            gyro_bias_rad_s: self.gyro_bias_rad_s.into(),
            gyro_scale_factor: self.gyro_scale_factor.into(),
            accel_bias_m_s2: self.accel_bias_m_s2.into(),
            accel_scale_factor: self.accel_scale_factor.into(),
        }
    }
}

/// The true increments of one interval, rover axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueIncrements {
    /// Delta-angle, radians.
    pub delta_angle_rad: Vector3<f64>,
    /// Delta-velocity, m/s.
    pub delta_velocity_m_s: Vector3<f64>,
}

/// The true IMU increments between two samples of the rover's attitude `r_site_rover` and
/// velocity in the site frame (axes of the S frame, +Z down).
pub fn true_increments(
    r_k: &UnitQuaternion<f64>,
    r_k1: &UnitQuaternion<f64>,
    v_k_site: &Vector3<f64>,
    v_k1_site: &Vector3<f64>,
    dt_s: f64,
    omega_mars_site_rad_s: &Vector3<f64>,
    gravity_m_s2: f64,
) -> TrueIncrements {
    let relative = r_k.inverse() * r_k1;
    let rotation = relative.scaled_axis();
    let r_mid = r_k * UnitQuaternion::from_scaled_axis(rotation * 0.5);
    let delta_angle_rad = rotation + r_mid.inverse() * (omega_mars_site_rad_s * dt_s);
    let v_mean = (v_k_site + v_k1_site) * 0.5;
    let dv_site = (v_k1_site - v_k_site)
        + (2.0 * omega_mars_site_rad_s.cross(&v_mean) - Vector3::new(0.0, 0.0, gravity_m_s2)) * dt_s;
    TrueIncrements { delta_angle_rad, delta_velocity_m_s: r_mid.inverse() * dv_site }
}

/// The IMU error model with its drawn constants and running state.
#[derive(Debug, Clone)]
pub struct ImuModel {
    config: ImuNoiseConfig,
    errors: ImuErrors,
    carry_angle: Vector3<f64>,
    carry_velocity: Vector3<f64>,
    rng: ChaCha8Rng,
}

fn normal3(rng: &mut ChaCha8Rng, sigma: f64) -> Vector3<f64> {
    let mut v = Vector3::zeros();
    for x in v.iter_mut() {
        let z: f64 = rng.sample(StandardNormal);
        *x = sigma * z;
    }
    v
}

fn quantise(value: Vector3<f64>, carry: &mut Vector3<f64>, quantum: f64) -> Vector3<f64> {
    if quantum <= 0.0 {
        return value;
    }
    let total = value + *carry;
    let out = total.map(|x| (x / quantum).round() * quantum);
    *carry = total - out;
    out
}

impl ImuModel {
    /// Draws the constant errors of one IMU from `rng`, which then feeds its white noise.
    pub fn new(config: ImuNoiseConfig, mut rng: ChaCha8Rng) -> Self {
        let deg = std::f64::consts::PI / 180.0;
        let errors = ImuErrors {
            gyro_bias_rad_s: normal3(&mut rng, config.gyro_bias_sigma_deg_h * deg / 3600.0),
            gyro_scale_factor: normal3(&mut rng, config.gyro_scale_factor_sigma_ppm * 1e-6),
            accel_bias_m_s2: normal3(&mut rng, config.accel_bias_sigma_ug * 1e-6 * STANDARD_GRAVITY_M_S2),
            accel_scale_factor: normal3(&mut rng, config.accel_scale_factor_sigma_ppm * 1e-6),
            gyro_arw_rad_sqrt_s: config.gyro_arw_deg_sqrt_h * deg / 60.0,
            accel_vrw_m_s_sqrt_s: config.accel_vrw_m_s_sqrt_h / 60.0,
        };
        Self { config, errors, carry_angle: Vector3::zeros(), carry_velocity: Vector3::zeros(), rng }
    }

    /// The drawn constant errors.
    pub fn errors(&self) -> &ImuErrors {
        &self.errors
    }

    /// The measured sample for true increments over an interval of `dt_s` ending at `tdb_s`.
    pub fn measure(&mut self, tdb_s: f64, dt_s: f64, truth: &TrueIncrements) -> ImuSample {
        let e = self.errors;
        let sqrt_dt = dt_s.max(0.0).sqrt();
        let angle = truth.delta_angle_rad.component_mul(&(Vector3::repeat(1.0) + e.gyro_scale_factor))
            + e.gyro_bias_rad_s * dt_s
            + normal3(&mut self.rng, e.gyro_arw_rad_sqrt_s * sqrt_dt);
        let velocity = truth.delta_velocity_m_s.component_mul(&(Vector3::repeat(1.0) + e.accel_scale_factor))
            + e.accel_bias_m_s2 * dt_s
            + normal3(&mut self.rng, e.accel_vrw_m_s_sqrt_s * sqrt_dt);
        ImuSample {
            tdb_s,
            dt_s,
            delta_angle_rad: quantise(angle, &mut self.carry_angle, self.config.gyro_quantum_rad),
            delta_velocity_m_s: quantise(velocity, &mut self.carry_velocity, self.config.accel_quantum_m_s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn quantisation_carries_its_remainder() {
        let mut carry = Vector3::zeros();
        let q = 1e-3;
        let mut sum = Vector3::zeros();
        for _ in 0..1000 {
            sum += quantise(Vector3::new(0.3e-3, -0.7e-3, 1.1e-3), &mut carry, q);
        }
        assert!((sum - Vector3::new(0.3, -0.7, 1.1)).amax() <= q);
    }

    #[test]
    fn a_rotation_about_z_is_seen_on_z() {
        let r0 = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3);
        let r1 = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.31);
        let t = true_increments(&r0, &r1, &Vector3::zeros(), &Vector3::zeros(), 0.125, &Vector3::zeros(), 3.71);
        assert!((t.delta_angle_rad - Vector3::new(0.0, 0.0, 0.01)).norm() < 1e-15);
        assert!((t.delta_velocity_m_s - Vector3::new(0.0, 0.0, -3.71 * 0.125)).norm() < 1e-15);
        let mut m = ImuModel::new(ImuNoiseConfig::zero(), ChaCha8Rng::seed_from_u64(1));
        let s = m.measure(10.0, 0.125, &t);
        assert!((s.delta_angle_rad - t.delta_angle_rad).norm() < 1e-18);
    }
}
