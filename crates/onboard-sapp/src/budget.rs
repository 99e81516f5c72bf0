//! The onboard solution's error budget: its attitude and position errors as linear combinations
//! of independent error sources, so that errors shared between drives add up as they do.
//!
//! The sources, each zero-mean with its own 1-σ:
//! - the accelerometer bias (two horizontal components in rover axes, as the tilt it fakes at
//!   every levelling: the same on every drive);
//! - the gyro bias (three components in rover axes, the same on every drive);
//! - the error of each heading fix (one per sun fix, or the configured initial heading).
//!
//! With `ξ` the vector of sources, the attitude error (a small rotation in S axes) is `φ = Φ ξ`
//! and the position error `δp = Π ξ`. A step `Δp` along the estimated attitude moves the position
//! error by `φ × Δp`, so `Π += −[Δp]× Φ`; the gyro bias turns the attitude, `Φ_b += R Δt`. At a
//! levelling the tilt rows of `Φ` are replaced by the accelerometer's; at a heading fix the
//! heading row becomes the fix's weighted blend of the new sighting and the carried heading.
//! The position covariance is `Π diag(σ²) Πᵀ`. A heading fix that no longer weighs in the
//! carried heading stops accruing, and its part is folded into a fixed matrix.
//!
//! Derivation and the figures it was checked on: `docs/notes/onboard-sapp.md`, "Error model".

use nalgebra::{Matrix3, Vector3};

/// A heading fix whose weight in the carried heading falls below this is folded away.
const FOLD_BELOW: f64 = 1e-9;

/// One error source: its 1-σ, its share of the attitude error (rad per unit) and of the
/// position error (m per unit).
#[derive(Debug, Clone, Copy)]
struct Source {
    sigma: f64,
    phi: Vector3<f64>,
    pi: Vector3<f64>,
}

impl Source {
    fn new(sigma: f64) -> Self {
        Self { sigma, phi: Vector3::zeros(), pi: Vector3::zeros() }
    }
}

/// The error budget of a traverse, updated drive by drive and sample by sample.
#[derive(Debug, Clone)]
pub struct ErrorBudget {
    /// Accelerometer bias over g, rover x and y (rad of fake tilt).
    level: [Source; 2],
    /// Gyro bias, rover x, y, z (rad/s).
    gyro: [Source; 3],
    /// Heading fixes still weighing in the carried heading.
    headings: Vec<Source>,
    /// The position covariance of the heading fixes folded away, m².
    folded: Matrix3<f64>,
}

/// The turn from a horizontal specific-force error (rover axes, over g) to the tilt error it
/// fakes: a force error along +x reads as the rover pitched about y, and one along +y as rolled
/// about x (sign immaterial to the covariance, fixed for all drives alike).
fn fake_tilt() -> Matrix3<f64> {
    Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
}

impl ErrorBudget {
    /// A budget with no error yet: the tilt from the accelerometers has 1-σ `tilt_sigma_rad` per
    /// axis, the gyro bias `gyro_bias_sigma_rad_s` per axis.
    pub fn new(tilt_sigma_rad: f64, gyro_bias_sigma_rad_s: f64) -> Self {
        Self::with_gyro_sigmas(tilt_sigma_rad, [gyro_bias_sigma_rad_s; 3])
    }

    /// The same with the gyro bias's 1-σ given per rover axis (x, y, z), rad/s.
    pub fn with_gyro_sigmas(tilt_sigma_rad: f64, gyro_bias_sigma_rad_s: [f64; 3]) -> Self {
        Self {
            level: [Source::new(tilt_sigma_rad); 2],
            gyro: gyro_bias_sigma_rad_s.map(Source::new),
            headings: Vec::new(),
            folded: Matrix3::zeros(),
        }
    }

    fn sources(&self) -> impl Iterator<Item = &Source> {
        self.level.iter().chain(&self.gyro).chain(&self.headings)
    }

    fn sources_mut(&mut self) -> impl Iterator<Item = &mut Source> {
        self.level.iter_mut().chain(self.gyro.iter_mut()).chain(self.headings.iter_mut())
    }

    /// The rover levelled by the accelerometers with attitude `r_s_rover`: the tilt error is the
    /// accelerometer bias's alone; the heading error is kept.
    pub fn level(&mut self, r_s_rover: &Matrix3<f64>) {
        for s in self.sources_mut() {
            s.phi.x = 0.0;
            s.phi.y = 0.0;
        }
        let m = r_s_rover * fake_tilt();
        for (k, s) in self.level.iter_mut().enumerate() {
            let col = m.column(k);
            s.phi.x = col.x;
            s.phi.y = col.y;
        }
    }

    /// A heading fix of 1-σ `sigma_rad`, weighing `weight` in the heading that results (1 for a
    /// sun or configured heading alone; `w_s / (w_s + w_g)` fused with the carried one).
    pub fn fix_heading(&mut self, sigma_rad: f64, weight: f64) {
        let keep = 1.0 - weight;
        for s in self.sources_mut() {
            s.phi.z *= keep;
        }
        let mut fix = Source::new(sigma_rad);
        fix.phi.z = weight;
        self.headings.push(fix);
        let mut k = 0;
        while k < self.headings.len() {
            if self.headings[k].phi.z.abs() < FOLD_BELOW {
                let s = self.headings.swap_remove(k);
                self.folded += s.sigma.powi(2) * s.pi * s.pi.transpose();
            } else {
                k += 1;
            }
        }
    }

    /// A step `dp` (S axes, metres) along the attitude `r_mid` (mid-interval, S from rover) over
    /// `dt_s` seconds; `dp` is zero for an interval without odometry.
    pub fn step(&mut self, dp: &Vector3<f64>, r_mid: &Matrix3<f64>, dt_s: f64) {
        // The attitude error at mid-interval moves the step.
        for (k, s) in self.gyro.iter_mut().enumerate() {
            s.phi += r_mid.column(k) * (0.5 * dt_s);
        }
        if dp.iter().any(|v| *v != 0.0) {
            let cross = dp.cross_matrix();
            for s in self.sources_mut() {
                s.pi -= cross * s.phi;
            }
        }
        for (k, s) in self.gyro.iter_mut().enumerate() {
            s.phi += r_mid.column(k) * (0.5 * dt_s);
        }
    }

    /// The position covariance of the budget, S axes, m².
    pub fn position_cov(&self) -> Matrix3<f64> {
        self.sources().fold(self.folded, |acc, s| acc + s.sigma.powi(2) * s.pi * s.pi.transpose())
    }

    /// The 1-σ of the heading the budget implies, radians (the tests' check that fixes blend
    /// as the estimator weighs them).
    #[cfg(test)]
    fn heading_sigma(&self) -> f64 {
        self.sources().map(|s| (s.sigma * s.phi.z).powi(2)).sum::<f64>().sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same pitch-bias error on two drives adds up (twice the height error's σ of one),
    /// where two independent errors would add in quadrature (√2).
    #[test]
    fn a_shared_gyro_bias_adds_up_over_drives() {
        let sb = 1e-5;
        let mut b = ErrorBudget::new(0.0, sb);
        let level = Matrix3::identity();
        let dt = 1.0;
        let mut one = 0.0;
        for drive in 0..2 {
            b.level(&level);
            b.fix_heading(1e-3, 1.0);
            // 100 s at 0.1 m/s straight north on level ground.
            for _ in 0..100 {
                b.step(&Vector3::new(0.1, 0.0, 0.0), &level, dt);
            }
            if drive == 0 {
                one = b.position_cov()[(2, 2)].sqrt();
            }
        }
        // A pitch bias b over a drive of T = 100 s at v = 0.1 m/s: height error ∫ b t v dt = b v T²/2.
        let expect_one = sb * 0.1 * 100.0 * 100.0 / 2.0;
        assert!((one - expect_one).abs() < 1e-3 * expect_one, "one drive: {one} against {expect_one}");
        let two = b.position_cov()[(2, 2)].sqrt();
        assert!((two - 2.0 * one).abs() < 1e-9 * one, "two drives: {two} against 2 × {one}");
    }

    /// A heading fixed by the sun alone forgets the carried heading; a fused one keeps its share,
    /// and the implied heading σ is that of the inverse-variance blend.
    #[test]
    fn heading_fixes_blend_as_the_estimator_weighs_them() {
        let mut b = ErrorBudget::new(0.0, 0.0);
        b.fix_heading(0.01, 1.0);
        assert!((b.heading_sigma() - 0.01).abs() < 1e-15);
        // A second sighting of the same σ, fused with equal weights: σ/√2.
        b.fix_heading(0.01, 0.5);
        assert!((b.heading_sigma() - 0.01 / 2f64.sqrt()).abs() < 1e-12);
        // A step east then carries the heading error across track (north).
        b.step(&Vector3::new(0.0, 10.0, 0.0), &Matrix3::identity(), 1.0);
        let c = b.position_cov();
        assert!((c[(0, 0)].sqrt() - 10.0 * 0.01 / 2f64.sqrt()).abs() < 1e-12, "{c}");
        assert!(c[(1, 1)].abs() < 1e-18 && c[(2, 2)].abs() < 1e-18, "{c}");
        // A later fix by the sun alone folds both away and keeps their covariance.
        b.fix_heading(0.02, 1.0);
        assert_eq!(b.headings.len(), 1);
        assert!((b.position_cov() - c).norm() < 1e-15);
    }

    /// The accelerometer's tilt error acts the same on every drive: a rover levelled twice,
    /// driving forward both times, gets twice the height σ of one drive whatever its heading.
    #[test]
    fn the_levelling_error_follows_the_rover_axes() {
        let st = 1e-3;
        let mut b = ErrorBudget::new(st, 0.0);
        for (k, psi) in [0.0f64, 2.0].into_iter().enumerate() {
            let r = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), psi).matrix();
            b.level(&r);
            b.fix_heading(1e-3, 1.0);
            b.step(&(r * Vector3::new(5.0, 0.0, 0.0)), &r, 1.0);
            let sz = b.position_cov()[(2, 2)].sqrt();
            assert!((sz - (k + 1) as f64 * 5.0 * st).abs() < 1e-12, "drive {k}: {sz}");
        }
    }
}
