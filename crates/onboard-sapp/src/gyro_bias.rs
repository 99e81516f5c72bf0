//! Ground processing of the onboard solution: the gyro bias measured by the sun fixes, and the
//! solution computed again without it.
//!
//! Onboard, each drive starts from a heading that fuses the sun sightings at rest with the
//! heading the gyros carried from the previous fix, and the estimator treats what the gyros
//! carried as drifting independently on every drive. But a gyro bias is the same drive after
//! drive (the LN-200's wanders by ~0.1°/h in a run against its 1°/h turn-on to turn-on spread),
//! so every carried heading arrives off the same way: on gusev-1km seed 202 the carried heading
//! was 0.7–2.8° off at every fix, always positive, against sun headings of 0.8° 1-σ.
//!
//! Each fix after a carry compares the two. With `h` the carry's sensitivity to a bias `b` in
//! rover axes ([`GyroCarry`]: `h = gᵀ ∫ R dt`, `g` the heading's gradient at the carry's end),
//! the carried heading is `ψ_gyro = ψ_prev + Δψ + h · b + n`. A Kalman filter over the fixes with
//! the state `[ψ, b]` predicts each fix's heading from the previous one by the carried change
//! less `h · b` (process noise: angle random walk over the carry's duration, the scale factor
//! over the angle turned, the bias's wander over the carry) and updates it with the sun heading.
//! The bias is a constant of the state, so the filter's last estimate of it is the batch
//! estimate over all fixes. A sun heading more than [`REJECT_SIGMA`] σ from the prediction is
//! left out and named. [`recalibrate`] runs the estimator again with the bias taken out of every
//! delta-angle and the heading's drift σ shrunk to what the estimate leaves.
//!
//! The onboard solution stays the rover's own real-time estimate (`localization.onboard`); this
//! is what the ground makes of the same telemetry, as [`crate::relevel`] is.

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Matrix4x2, Vector2, Vector3, Vector4};

use crate::attitude::wrap_pi;
use crate::error::Result;
use crate::estimate::{HeadingSource, OnboardSolution, SappConfig, SappInput, estimate};

/// A sun heading this many σ from the filter's prediction is left out.
pub const REJECT_SIGMA: f64 = 5.0;

/// The gyro bias the sun fixes measured.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroBiasEstimate {
    /// The bias, rad/s in rover axes: the configuration's correction plus what the fixes showed.
    pub bias_rad_s: [f64; 3],
    /// Its covariance, (rad/s)², rover axes.
    pub covariance_rad2_s2: [[f64; 3]; 3],
    /// Sun headings that followed a gyro carry and weighed in.
    pub fixes_used: usize,
    /// Total time the gyros carried the heading between those fixes, seconds.
    pub carried_s: f64,
    /// Mean normalised innovation squared of the fixes used (1 when the error model is right).
    pub nis_mean: f64,
    /// Levellings at rest whose tilt, against the tilt the gyros carried there, weighed in.
    pub levellings_used: usize,
    /// Their mean normalised innovation squared per axis.
    pub tilt_nis_mean: f64,
    /// Sun headings left out, with why.
    pub rejected: Vec<String>,
}

impl GyroBiasEstimate {
    /// The 1-σ of each axis of the bias, rad/s.
    pub fn sigma_rad_s(&self) -> [f64; 3] {
        let c = &self.covariance_rad2_s2;
        [c[0][0].max(0.0).sqrt(), c[1][1].max(0.0).sqrt(), c[2][2].max(0.0).sqrt()]
    }
}

/// The gyro bias from the attitude fixes of `solution`, which `config` made (its
/// `gyro_bias_rad_s` already taken out): `None` when fewer than two sun headings followed a
/// gyro carry.
pub fn estimate_bias(solution: &OnboardSolution, config: &SappConfig) -> Option<GyroBiasEstimate> {
    let sig = config.gyro_bias_sigmas();
    let mut x = Vector4::zeros();
    let mut p = Matrix4::zeros();
    let mut started = false;
    let mut prev_heading = 0.0;
    let (mut used, mut carried, mut nis) = (0usize, 0.0, 0.0);
    let (mut levellings, mut tilt_nis) = (0usize, 0.0);
    let mut rejected = Vec::new();
    for f in &solution.attitude_fixes {
        // The heading observation of the fix, apart from the gyros: the sun's, or the configured.
        let observed = match (f.source, f.sun_heading_rad, f.sun_heading_sigma_rad) {
            (_, Some(z), Some(s)) => Some((z, s)),
            (HeadingSource::Configured, _, _) => Some((f.heading_rad, f.heading_sigma_rad)),
            _ => None,
        };
        let carry = f.gyro_carry.zip(f.gyro_heading_rad);
        if !started {
            let Some((z, s)) = observed else { continue };
            x = Vector4::new(z, 0.0, 0.0, 0.0);
            p = Matrix4::from_diagonal(&Vector4::new(s * s, sig[0].powi(2), sig[1].powi(2), sig[2].powi(2)));
            started = true;
            prev_heading = f.heading_rad;
            continue;
        }
        // Every fix after the first was carried to by the gyros (the estimator gives a fix no
        // gyro heading only before its first drive).
        let Some((c, psi_gyro)) = carry else {
            prev_heading = f.heading_rad;
            continue;
        };
        // The levelling at this fix against the tilt the gyros carried through the last drive
        // from its start: `y = −(Φẑ δψ₀ + M b)_xy + noise`, with `δψ₀ = ψ̂_prev − ψ_prev` the
        // heading error the drive started with (the state still holds ψ_prev).
        if let Some(y) = c.tilt_innovation_rad {
            let ht = Vector2::from(c.tilt_heading_sensitivity);
            let m = c.tilt_bias_sensitivity_s;
            let mut hm = Matrix2x4::zeros();
            for r in 0..2 {
                hm[(r, 0)] = ht[r];
                for k in 0..3 {
                    hm[(r, k + 1)] = -m[r][k];
                }
            }
            let predicted = -ht * wrap_pi(prev_heading - x[0]) + hm.fixed_view::<2, 3>(0, 1) * x.fixed_rows::<3>(1);
            let nu = Vector2::from(y) - predicted;
            let r = (2.0 * config.tilt_sigma_rad).powi(2)
                + config.gyro_arw_rad_sqrt_s.powi(2) * c.duration_s
                + (config.gyro_bias_instability_rad_s * c.duration_s).powi(2);
            let sm = hm * p * hm.transpose() + Matrix2::identity() * r;
            match sm.try_inverse() {
                Some(si) if nu.iter().all(|v| v.is_finite()) => {
                    let d2 = (nu.transpose() * si * nu).x;
                    if d2.sqrt() > REJECT_SIGMA * std::f64::consts::SQRT_2 {
                        rejected.push(format!(
                            "drive {} (site {}): levelled tilt {:.3}° from the gyros' prediction ({:.1} σ)",
                            f.drive_index,
                            f.site,
                            nu.norm().to_degrees(),
                            d2.sqrt()
                        ));
                    } else {
                        let k: Matrix4x2<f64> = p * hm.transpose() * si;
                        x += k * nu;
                        p -= k * hm * p;
                        p = (p + p.transpose()) * 0.5;
                        levellings += 1;
                        tilt_nis += d2 / 2.0;
                    }
                }
                _ => rejected.push(format!("drive {} (site {}): tilt innovation not usable", f.drive_index, f.site)),
            }
        }
        // Predict: ψ = ψ_prev + (ψ_gyro − ψ_prev,fused) − h·b.
        let h = Vector3::from(c.bias_sensitivity_s);
        let delta = wrap_pi(psi_gyro - prev_heading);
        let mut fm = Matrix4::identity();
        fm[(0, 1)] = -h.x;
        fm[(0, 2)] = -h.y;
        fm[(0, 3)] = -h.z;
        x[0] = wrap_pi(x[0] + delta - h.dot(&x.fixed_rows::<3>(1)));
        let q = config.gyro_arw_rad_sqrt_s.powi(2) * c.duration_s
            + (config.gyro_scale_sigma * c.turned_rad).powi(2)
            + (config.gyro_bias_instability_rad_s * h.norm()).powi(2);
        p = fm * p * fm.transpose();
        p[(0, 0)] += q;
        prev_heading = f.heading_rad;
        let Some((z, s)) = observed else { continue };
        let nu = wrap_pi(z - x[0]);
        let var = p[(0, 0)] + s * s;
        if !(var.is_finite() && var > 0.0 && nu.is_finite()) {
            rejected.push(format!("drive {} (site {}): innovation not finite", f.drive_index, f.site));
            continue;
        }
        if nu.abs() > REJECT_SIGMA * var.sqrt() {
            rejected.push(format!(
                "drive {} (site {}): sun heading {:.2}° from the gyros' prediction ({:.1} σ)",
                f.drive_index,
                f.site,
                nu.to_degrees(),
                nu.abs() / var.sqrt()
            ));
            continue;
        }
        let k: Vector4<f64> = p.column(0) / var;
        x += k * nu;
        x[0] = wrap_pi(x[0]);
        p -= k * p.row(0);
        p = (p + p.transpose()) * 0.5;
        used += 1;
        carried += c.duration_s;
        nis += nu * nu / var;
    }
    if used < 2 {
        return None;
    }
    let b0 = Vector3::from(config.gyro_bias_rad_s);
    let b = b0 + x.fixed_rows::<3>(1);
    // Symmetric: nalgebra's column-major array is the row-major one.
    let cov: [[f64; 3]; 3] = p.fixed_view::<3, 3>(1, 1).into_owned().into();
    Some(GyroBiasEstimate {
        bias_rad_s: [b.x, b.y, b.z],
        covariance_rad2_s2: cov,
        fixes_used: used,
        carried_s: carried,
        nis_mean: nis / used as f64,
        levellings_used: levellings,
        tilt_nis_mean: if levellings > 0 { tilt_nis / levellings as f64 } else { 0.0 },
        rejected,
    })
}

/// The onboard solution computed again on the ground with the gyro bias the sun fixes measured.
#[derive(Debug, Clone)]
pub struct Recalibration {
    /// The solution without the bias (the first pass's, when there was no estimate).
    pub solution: OnboardSolution,
    /// The bias taken out, when the fixes measured one.
    pub bias: Option<GyroBiasEstimate>,
    /// The configuration that made `solution`.
    pub config: SappConfig,
    /// What the recalibration says: no estimate and why, or the fixes it left out.
    pub warnings: Vec<String>,
}

/// Measures the gyro bias from the fixes of `first` ([`estimate`] of `input` with `config`) by
/// [`estimate_bias`], and runs the estimator again with the bias taken out and the bias's σ that
/// the estimate leaves (its wander included). Without an estimate (fewer than two sun fixes after
/// a carry) `first` is returned, and `warnings` says so.
pub fn recalibrate(input: &SappInput<'_>, config: &SappConfig, first: &OnboardSolution) -> Result<Recalibration> {
    let Some(bias) = estimate_bias(first, config) else {
        let warnings = vec![
            "gyro bias not estimated: fewer than two sun fixes followed a gyro carry; the solution keeps the onboard bias model"
                .to_string(),
        ];
        return Ok(Recalibration { solution: first.clone(), bias: None, config: *config, warnings });
    };
    let s = bias.sigma_rad_s();
    let wander = config.gyro_bias_instability_rad_s;
    let prior = config.gyro_bias_sigmas();
    let left = |k: usize| s[k].hypot(wander).min(prior[k]);
    let second = SappConfig {
        gyro_bias_rad_s: bias.bias_rad_s,
        gyro_bias_sigma_axes_rad_s: Some([left(0), left(1), left(2)]),
        ..*config
    };
    let solution = estimate(input, &second)?;
    let warnings = bias.rejected.iter().map(|r| format!("gyro bias estimate: {r}")).collect();
    Ok(Recalibration { solution, bias: Some(bias), config: second, warnings })
}
