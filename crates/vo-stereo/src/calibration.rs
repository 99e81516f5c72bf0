//! The stereo pair's disparity offset, estimated from the VO steps themselves.
//!
//! A real stereo calibration leaves the two principal points and the relative yaw of the cameras
//! known to a few hundredths of a pixel; their error along the baseline acts as one offset `δ` of
//! every disparity. Triangulated through the recorded models, a point at range `Z` then moves by
//! about `Z² δ / (f B)` along its ray: near and far points move differently, so no rigid motion
//! maps one pair's points onto the next pair's exactly, and the misfit grows with the step. The
//! chain's scale takes the mean of it (on `quick`, 0.1 px at 256² is ~0.5 % of the distance,
//! docs/notes/vo.md).
//!
//! Because the misfit depends on range and a rigid motion does not, `δ` is observable from the
//! steps alone. (This module fits it to the steps' 3-D points, weighted by their covariances;
//! those come from the measured disparities, which biases the fit by the points' own range error
//! — about −0.12 px on rendered traverses. The pipeline therefore fits the same model to the
//! pixels, [`crate::refine::disparity_offset_in_pixels`], and corrects the points by it with
//! [`with_disparity_offset`].) The offset is allowed to vary across the right image as a plane,
//! `δ(u, v) = δ₀ + δ_u u + δ_v v` (`u, v` in half-widths from the centre): a principal-point or
//! yaw error is `δ₀`, a focal-length difference of the two eyes `δ_u`, a roll of one eye against
//! the other `δ_v` — and on the ground `v` follows range, so a roll left out would pass for a
//! constant offset. With `X(δ) = X + s δ(u, v)` (`s` the triangulation's sensitivity to the right
//! pixel's x, [`crate::StereoPoint::d_position_d_disparity`]) the residual of Eq. 3 becomes
//! `e = X_k + s_k δ(u_k, v_k) − R (X_{k+1} + s_{k+1} δ(u_{k+1}, v_{k+1})) − t`.
//! [`estimate_disparity_offset`] solves for the three terms and every step's motion together by
//! Gauss–Newton, with the motions eliminated (a Schur complement on the three shared unknowns),
//! the inliers and weights those of each step's own estimate. A pure scale error (the baseline's
//! length) fits every step rigidly and is not observable this way; it does not bias `δ`.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Matrix6x3, Rotation3, SVector, Vector3};

use crate::VoError;
use crate::motion::{MotionEstimate, PointPair};

/// The estimated disparity offset of a stereo pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityOffset {
    /// Offset to add to a right pixel's x at the image's centre before triangulating with the
    /// recorded models, pixels (`δ₀`).
    pub offset_px: f64,
    /// Its 1-σ, pixels (scaled by the fit's χ² per degree of freedom where that exceeds 1).
    pub sigma_px: f64,
    /// Its change per half-width across and down the image (`δ_u`, `δ_v`), pixels.
    pub slope_px: [f64; 2],
    /// The right pixels' y offset the recorded models leave, `ε₀ + ε_u u + ε_v v` (vertical
    /// parallax: a principal point or a tilt of one eye about the baseline), pixels, as
    /// `[ε₀, ε_u, ε_v]`. Zero from the fit of 3-D points ([`estimate_disparity_offset`]).
    pub vertical_px: [f64; 3],
    /// Covariance of `[δ₀, δ_u, δ_v]`, px² (scaled as `sigma_px`).
    pub covariance: Matrix3<f64>,
    /// 1-σ of `[ε₀, ε_u, ε_v]`, pixels (scaled as `sigma_px`; zero from the 3-D fit).
    pub vertical_sigma_px: [f64; 3],
    /// Steps used.
    pub steps: usize,
    /// Point pairs used (the steps' inliers).
    pub points: usize,
    /// χ² per degree of freedom of the joint fit.
    pub chi2_per_dof: f64,
}

/// Settings of the estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationConfig {
    /// Mahalanobis² below which a pair is an inlier of its step's motion (as the motion's).
    pub inlier_chi2: f64,
    /// Fewest steps to estimate from.
    pub min_steps: usize,
    /// Largest offset believed, pixels: a calibration that far off is a broken camera model, not
    /// something to absorb.
    pub max_offset_px: f64,
    /// Fit the right pixels' vertical offset beside the disparity plane
    /// ([`DisparityOffset::vertical_px`]; the pixel fit only). Off, the vertical terms are held
    /// at zero and reported as zero.
    pub fit_vertical_parallax: bool,
}

impl DisparityOffset {
    /// No offset.
    pub fn zero() -> Self {
        Self {
            offset_px: 0.0,
            sigma_px: 0.0,
            slope_px: [0.0; 2],
            vertical_px: [0.0; 3],
            covariance: Matrix3::zeros(),
            vertical_sigma_px: [0.0; 3],
            steps: 0,
            points: 0,
            chi2_per_dof: 0.0,
        }
    }

    /// The offset at `uv` (half-widths from the centre), pixels.
    pub fn at(&self, uv: [f64; 2]) -> f64 {
        self.offset_px + self.slope_px[0] * uv[0] + self.slope_px[1] * uv[1]
    }

    /// The y offset at `uv`, pixels.
    pub fn at_y(&self, uv: [f64; 2]) -> f64 {
        self.vertical_px[0] + self.vertical_px[1] * uv[0] + self.vertical_px[2] * uv[1]
    }
}

/// `pairs` as the stereo pairs would have given them with `offset` added to every right pixel's
/// x: each point moved by `s δ(u, v)` along its triangulation's sensitivity
/// ([`PointPair::prev_d_disparity`], linear in the offset, which is hundredths of a pixel) and
/// the right pixels kept for the pixel refinement moved by `δ(u, v)`.
pub fn with_disparity_offset(pairs: &[PointPair], offset: &DisparityOffset) -> Vec<PointPair> {
    pairs
        .iter()
        .map(|p| {
            let (dp, dn) = (offset.at(p.prev_right_uv), offset.at(p.next_right_uv));
            let pixels = p.pixels.map(|mut px| {
                px.prev[1].x += dp;
                px.next[1].x += dn;
                px
            });
            PointPair { prev: p.prev + p.prev_d_disparity * dp, next: p.next + p.next_d_disparity * dn, pixels, ..*p }
        })
        .collect()
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self { inlier_chi2: 16.27, min_steps: 5, max_offset_px: 2.0, fit_vertical_parallax: false }
    }
}

struct StepFit<'a> {
    pairs: Vec<&'a PointPair>,
    weights: Vec<Matrix3<f64>>,
    r: Rotation3<f64>,
    t: Vector3<f64>,
}

/// Estimates the disparity offset shared by `steps` (each: its tracked point pairs and the motion
/// VO found from them).
///
/// # Errors
/// [`VoError::PoorGeometry`] when fewer than `min_steps` steps have inliers, when the offset is
/// not determined (no spread of range), does not converge, or comes out beyond `max_offset_px`.
pub fn estimate_disparity_offset(
    steps: &[(&[PointPair], &MotionEstimate)],
    cfg: &CalibrationConfig,
) -> Result<DisparityOffset, VoError> {
    let poor = |reason: String| VoError::PoorGeometry { reason };
    let mut fits: Vec<StepFit<'_>> = Vec::new();
    for (pairs, m) in steps {
        let r = m.t_prev_next.rotation.to_rotation_matrix();
        let t = m.t_prev_next.translation.vector;
        let mut kept = Vec::new();
        let mut weights = Vec::new();
        for p in pairs.iter() {
            let cov = p.prev_cov + r.matrix() * p.next_cov * r.matrix().transpose();
            let Some(w) = cov.try_inverse() else { continue };
            let e = p.prev - (r * p.next + t);
            let d2 = (e.transpose() * w * e)[0];
            if d2.is_finite() && d2 < cfg.inlier_chi2 && (p.prev_d_disparity + p.next_d_disparity).norm() > 0.0 {
                kept.push(p);
                weights.push(w);
            }
        }
        if kept.len() >= 3 {
            fits.push(StepFit { pairs: kept, weights, r, t });
        }
    }
    if fits.len() < cfg.min_steps {
        return Err(poor(format!("disparity offset: {} steps with inliers (needs {})", fits.len(), cfg.min_steps)));
    }
    let mut delta = Vector3::zeros();
    let mut information = Matrix3::zeros();
    let mut chi2 = 0.0;
    let mut converged = false;
    let basis = |uv: [f64; 2]| Vector3::new(1.0, uv[0], uv[1]);
    for _ in 0..20 {
        // Per step: H (motion), B (motion × δ), C (δ × δ), g (motion gradient), gd (δ gradient).
        let mut n_dd = Matrix3::zeros();
        let mut g_d = Vector3::zeros();
        let mut solved = Vec::with_capacity(fits.len());
        chi2 = 0.0;
        for f in &fits {
            let mut h = Matrix6::zeros();
            let mut b = Matrix6x3::zeros();
            let mut c = Matrix3::zeros();
            let mut g = SVector::<f64, 6>::zeros();
            let mut gd = Vector3::zeros();
            for (p, w) in f.pairs.iter().zip(&f.weights) {
                let (bp, bn) = (basis(p.prev_right_uv), basis(p.next_right_uv));
                let next = p.next + p.next_d_disparity * bn.dot(&delta);
                let rx = f.r * next;
                let e = p.prev + p.prev_d_disparity * bp.dot(&delta) - rx - f.t;
                let mut j = Matrix3x6::zeros();
                j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rx.cross_matrix());
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-Matrix3::identity()));
                let jd = p.prev_d_disparity * bp.transpose() - (f.r * p.next_d_disparity) * bn.transpose();
                let jtw = j.transpose() * w;
                h += jtw * j;
                b += jtw * jd;
                c += jd.transpose() * w * jd;
                g += jtw * e;
                gd += jd.transpose() * w * e;
                chi2 += (e.transpose() * w * e)[0];
            }
            let Some(hinv) = h.try_inverse() else {
                return Err(poor("disparity offset: a step's motion is singular".into()));
            };
            n_dd += c - b.transpose() * hinv * b;
            g_d += gd - b.transpose() * hinv * g;
            solved.push((hinv, b, g));
        }
        let n_dd = (n_dd + n_dd.transpose()) * 0.5;
        let Some(n_inv) = n_dd.cholesky().map(|c| c.inverse()) else {
            return Err(poor("disparity offset: not determined (no spread of range or of image position)".into()));
        };
        information = n_dd;
        let step = -(n_inv * g_d);
        if !step.iter().all(|v| v.is_finite()) {
            return Err(poor("disparity offset: not finite".into()));
        }
        delta += step;
        for (f, (hinv, b, g)) in fits.iter_mut().zip(solved) {
            let dx = -(hinv * (g + b * step));
            f.r = Rotation3::new(Vector3::new(dx[0], dx[1], dx[2])) * f.r;
            f.t += Vector3::new(dx[3], dx[4], dx[5]);
        }
        if step.norm() < 1e-7 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(poor("disparity offset: Gauss–Newton did not converge".into()));
    }
    let points: usize = fits.iter().map(|f| f.pairs.len()).sum();
    let dof = (3 * points).saturating_sub(6 * fits.len() + 3).max(1) as f64;
    let chi2_per_dof = chi2 / dof;
    let Some(covariance) = information.try_inverse().map(|c| c * chi2_per_dof.max(1.0)) else {
        return Err(poor("disparity offset: singular information".into()));
    };
    // The largest offset anywhere on the image (a corner) is what a calibration bounds.
    let worst = delta[0].abs() + delta[1].abs() + delta[2].abs();
    if worst.is_nan() || worst > cfg.max_offset_px {
        return Err(poor(format!(
            "disparity offset up to {worst:.3} px across the image, beyond the {} px a calibration leaves",
            cfg.max_offset_px
        )));
    }
    Ok(DisparityOffset {
        offset_px: delta[0],
        sigma_px: covariance[(0, 0)].sqrt(),
        slope_px: [delta[1], delta[2]],
        vertical_px: [0.0; 3],
        covariance,
        vertical_sigma_px: [0.0; 3],
        steps: fits.len(),
        points,
        chi2_per_dof,
    })
}

/// The right camera's model with `offset`'s correction built in, for images of `width × height`:
/// the model that predicts, for a point, the pixel the recorded model predicts less the
/// correction (`x − δ(u, v)`, `y − ε(u, v)`, `u, v` in half-widths from the centre). The
/// correction is affine in the pixel, so it is exact in the linear part of a CAHV-family model:
/// `H' = H − δ₀ A − (δ_u / s)(H − c_x A) − (δ_v / s)(V − c_y A)` and the same for `V` with `ε`
/// (`s` the half-width, `c` the image centre). `None` for a model outside the CAHV family.
pub fn right_model_corrected(
    model: &camera::CameraModel,
    offset: &DisparityOffset,
    width: usize,
    height: usize,
) -> Option<camera::CameraModel> {
    let s = 0.5 * width.max(1) as f64;
    let (cx, cy) = (0.5 * (width as f64 - 1.0), 0.5 * (height as f64 - 1.0));
    let fix = |a: &Vector3<f64>, h: &Vector3<f64>, v: &Vector3<f64>| {
        let (hc, vc) = (h - a * cx, v - a * cy);
        let d = [offset.offset_px, offset.slope_px[0], offset.slope_px[1]];
        let e = offset.vertical_px;
        (h - a * d[0] - hc * (d[1] / s) - vc * (d[2] / s), v - a * e[0] - hc * (e[1] / s) - vc * (e[2] / s))
    };
    let mut out = *model;
    match &mut out {
        camera::CameraModel::Cahv(m) => (m.h, m.v) = fix(&m.a, &m.h, &m.v),
        camera::CameraModel::Cahvor(m) => (m.h, m.v) = fix(&m.a, &m.h, &m.v),
        camera::CameraModel::Cahvore(m) => (m.h, m.v) = fix(&m.a, &m.h, &m.v),
        camera::CameraModel::Pinhole(_) => return None,
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::PairPixels;
    use nalgebra::{Isometry3, Point3, UnitQuaternion};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// The corrected right model predicts, for every point, the recorded model's pixel less the
    /// correction evaluated there, for a linear model and for a fisheye CAHVORE (a simulated
    /// right front Hazcam at 256²), to 1e-9 px.
    #[test]
    fn the_corrected_right_model_predicts_the_pixel_less_the_correction() {
        let fisheye = camera::CameraModel::Cahvore(camera::Cahvore {
            c: Vector3::new(0.45, 0.05, -0.52),
            a: Vector3::new(0.707_110_237_165_207, 4.5e-6, 0.707_103_325_176_622_3),
            h: Vector3::new(90.142_051_575_160_62, 116.220_582_488_625_2, 90.135_087_850_307_8),
            v: Vector3::new(7.901_398_032_923_236, 0.004_875_440_272_283_153, 172.260_428_652_599_67),
            o: Vector3::new(0.707_110_237_165_207, 4.5e-6, 0.707_103_325_176_622_3),
            r: Vector3::new(0.0, 0.015, 0.0),
            e: Vector3::new(0.0005, 0.004, -0.001),
            kind: camera::CahvoreType::Fisheye,
        });
        let d = DisparityOffset {
            offset_px: 0.04,
            slope_px: [-0.03, 0.02],
            vertical_px: [-0.09, 0.01, -0.04],
            ..DisparityOffset::zero()
        };
        for model in [crate::test_rig::hazcams().1, fisheye] {
            let corrected = right_model_corrected(&model, &d, 256, 256).unwrap();
            let mut n = 0;
            for i in 0..9 {
                for j in 0..9 {
                    // Points 1–4 m out over the lower field of view.
                    // (+z is down in the rover frame.)
                    let x = model.centre()
                        + Vector3::new(
                            1.0 + 0.35 * f64::from(i),
                            -1.5 + 0.375 * f64::from(j),
                            0.5 + 0.2 * f64::from(i % 3),
                        );
                    let (Ok(p), Ok(q)) = (model.project(&x), corrected.project(&x)) else { continue };
                    if !(0.0..256.0).contains(&p.x) || !(0.0..256.0).contains(&p.y) {
                        continue;
                    }
                    let uv = [(p.x - 127.5) / 128.0, (p.y - 127.5) / 128.0];
                    assert!((q.x - (p.x - d.at(uv))).abs() < 1e-9, "x at {p:?}: {q:?}");
                    assert!((q.y - (p.y - d.at_y(uv))).abs() < 1e-9, "y at {p:?}: {q:?}");
                    n += 1;
                }
            }
            assert!(n >= 20, "{n} points in view");
        }
    }

    /// A pinhole stereo pair along +Y (baseline `b`, focal `f` px) looking along +X: the point
    /// triangulated from true pixels with the right one moved by `bias` px, its covariance from
    /// `sigma` px, and its sensitivity to the right pixel, all in closed form.
    #[allow(clippy::type_complexity)]
    fn stereo(
        x: &Vector3<f64>,
        f: f64,
        b: f64,
        bias: [f64; 3],
        sigma: f64,
    ) -> (Vector3<f64>, Matrix3<f64>, Vector3<f64>, [f64; 2]) {
        // Left camera at the origin, right at (0, b, 0); u along +Y, v along +Z.
        let (z, y, v) = (x.x, x.y, x.z);
        let ul = f * y / z;
        // The image: 256 px wide, centre at u = 0; the bias a plane in the right pixel.
        let ur0 = f * (y - b) / z;
        let uv = [ur0 / 128.0, f * v / z / 128.0];
        let ur = ur0 + bias[0] + bias[1] * uv[0] + bias[2] * uv[1];
        let vv = f * v / z;
        let d = ul - ur;
        let depth = f * b / d;
        let p = Vector3::new(depth, ul * depth / f, vv * depth / f);
        // ∂p/∂ur: depth grows with ur (d shrinks).
        let dd = f * b / (d * d);
        let s = Vector3::new(dd, ul * dd / f, vv * dd / f);
        let sz = depth * depth / (f * b) * sigma * std::f64::consts::SQRT_2;
        let sl = depth / f * sigma;
        let cov = Matrix3::from_diagonal(&Vector3::new(sz * sz, sl * sl, sl * sl));
        (p, cov, s, uv)
    }

    fn motion_config() -> crate::MotionConfig {
        crate::MotionConfig {
            ransac_iterations: 200,
            inlier_chi2: 16.27,
            min_inliers: 8,
            max_rotation_sigma_rad: 0.05,
            max_translation_sigma_m: 0.1,
            seed: 1,
        }
    }

    /// 30 steps of 0.5 m along `(cos a, 0, sin a)` (`a` = `down_deg`: 0 along the optical axis,
    /// 45 as the Hazcam, looking 45° down, sees the rover drive) with a little sideways motion and
    /// turn, through a field of points 1–5 m ahead, triangulated through a calibration whose
    /// disparity is off by the plane `bias`, with `sigma` px of noise: each step's point pairs,
    /// Eq. 3's motion from them, and the true motion.
    #[allow(clippy::type_complexity)]
    fn biased_steps(
        bias: [f64; 3],
        sigma: f64,
        seed: u64,
        down_deg: f64,
    ) -> (Vec<Vec<PointPair>>, Vec<MotionEstimate>, Vec<Isometry3<f64>>) {
        let (sa, ca) = down_deg.to_radians().sin_cos();
        let (f, b) = (220.0, 0.1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
        let (mut steps_pairs, mut motions, mut truths) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..30 {
            let motion = Isometry3::from_parts(
                Vector3::new(0.5 * ca, 0.02 * (k as f64).sin(), 0.5 * sa).into(),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.02 * (k as f64 * 0.7).cos()),
            );
            let mut pairs = Vec::new();
            for i in 0..60 {
                let u = i as f64;
                let xn = Vector3::new(
                    1.0 + 4.0 * (u * 0.618).fract(),
                    -1.5 + 3.0 * (u * 0.414).fract(),
                    0.3 + 0.6 * (u * 0.732).fract(),
                );
                let xp = (motion * Point3::from(xn)).coords;
                let (pn, cn, sn, un) = stereo(&xn, f, b, bias, sigma);
                let (pp, cp, sp, up) = stereo(&xp, f, b, bias, sigma);
                let noise = |c: &Matrix3<f64>, g: &mut dyn FnMut() -> f64| {
                    Vector3::new(c[(0, 0)].sqrt() * g(), c[(1, 1)].sqrt() * g(), c[(2, 2)].sqrt() * g())
                };
                let pp = pp + noise(&cp, &mut g);
                let pn = pn + noise(&cn, &mut g);
                pairs.push(PointPair {
                    prev: pp,
                    prev_cov: cp,
                    next: pn,
                    next_cov: cn,
                    prev_d_disparity: sp,
                    next_d_disparity: sn,
                    prev_right_uv: up,
                    next_right_uv: un,
                    pixels: None,
                });
            }
            motions.push(crate::motion::estimate_motion(&pairs, &motion_config()).unwrap());
            steps_pairs.push(pairs);
            truths.push(motion);
        }
        (steps_pairs, motions, truths)
    }

    /// Steps through a calibration whose disparity is 0.12 px off at the centre, 0.05 px more per
    /// half-width across and 0.08 px less down, with 0.2 px noise: each term comes back within
    /// 3σ of its own σ, and the centre's σ is well under the offset.
    #[test]
    fn a_disparity_offset_is_recovered_from_the_misfit_of_rigid_steps() {
        let bias = [0.12, 0.05, -0.08];
        let (steps_pairs, motions, _) = biased_steps(bias, 0.2, 5, 0.0);
        let steps: Vec<(&[PointPair], &MotionEstimate)> =
            steps_pairs.iter().map(Vec::as_slice).zip(motions.iter()).collect();
        let d = estimate_disparity_offset(&steps, &CalibrationConfig::default()).unwrap();
        // The correction undoes the bias.
        let est = [d.offset_px, d.slope_px[0], d.slope_px[1]];
        for k in 0..3 {
            assert!((est[k] + bias[k]).abs() < 3.0 * d.covariance[(k, k)].sqrt(), "term {k}: {d:?}");
        }
        assert!(d.sigma_px < 0.03, "{d:?}");
        assert_eq!(d.steps, 30);
    }

    /// The mean and standard error of the steps' rotation errors per axis (rad).
    fn rotation_bias(motions: &[MotionEstimate], truths: &[Isometry3<f64>]) -> [(f64, f64); 3] {
        let e: Vec<Vector3<f64>> = motions
            .iter()
            .zip(truths)
            .map(|(m, t)| (m.t_prev_next.rotation * t.rotation.inverse()).scaled_axis())
            .collect();
        let n = e.len() as f64;
        [0, 1, 2].map(|k| {
            let mean = e.iter().map(|v| v[k]).sum::<f64>() / n;
            let sd = (e.iter().map(|v| (v[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            (mean, sd / n.sqrt())
        })
    }

    /// A focal-length difference of the eyes alone (0.1 px per half-width across) scales each
    /// point's range by a factor that grows across the image, so the steps' displacements grow
    /// across it too: seen by a camera looking 45° down on the drive, Eq. 3 turns every motion
    /// the same way, by more than 5 standard errors about some axis. Estimated from the steps,
    /// taken out of the points ([`with_disparity_offset`]) and the motions solved again, the mean rotation error about
    /// every axis is within 3σ of zero, σ the standard error of the mean together with what the
    /// estimate's own σ leaves (the bias is proportional to the offset left: `|before| σ_δ / δ`).
    #[test]
    fn taking_the_across_term_out_of_the_points_removes_the_steps_rotation_bias() {
        let (steps_pairs, motions, truths) = biased_steps([0.0, 0.1, 0.0], 0.1, 9, 45.0);
        let before = rotation_bias(&motions, &truths);
        assert!(before.iter().any(|(m, se)| m.abs() > 5.0 * se), "no rotation bias to remove: {before:?}");
        let steps: Vec<(&[PointPair], &MotionEstimate)> =
            steps_pairs.iter().map(Vec::as_slice).zip(motions.iter()).collect();
        let d = estimate_disparity_offset(&steps, &CalibrationConfig::default()).unwrap();
        assert!((d.slope_px[0] + 0.1).abs() < 3.0 * d.covariance[(1, 1)].sqrt(), "{d:?}");
        let again: Vec<MotionEstimate> = steps_pairs
            .iter()
            .map(|p| crate::motion::estimate_motion(&with_disparity_offset(p, &d), &motion_config()).unwrap())
            .collect();
        let after = rotation_bias(&again, &truths);
        eprintln!("rotation bias (mean, standard error; rad) {before:?} → {after:?}; {d:?}");
        let rel = d.covariance[(1, 1)].sqrt() / 0.1;
        for k in 0..3 {
            let sigma = after[k].1.hypot(before[k].0.abs() * rel);
            assert!(after[k].0.abs() < 3.0 * sigma, "axis {k}: bias left {:?} (σ {sigma})", after[k]);
        }
        assert!(after[0].0.abs() < 0.2 * before[0].0.abs(), "{before:?} → {after:?}");
    }

    /// The points move by their sensitivity times the offset at their right pixel, and the
    /// right pixels by the offset.
    #[test]
    fn an_offset_moves_points_along_their_sensitivity_and_right_pixels_along_x() {
        let px = PairPixels {
            prev: [nalgebra::Point2::new(10.0, 20.0), nalgebra::Point2::new(5.0, 20.0)],
            prev_cov: [nalgebra::Matrix2::identity(); 2],
            next: [nalgebra::Point2::new(12.0, 30.0), nalgebra::Point2::new(6.0, 30.0)],
            next_cov: [nalgebra::Matrix2::identity(); 2],
        };
        let p = PointPair {
            prev: Vector3::new(2.0, 0.0, 0.5),
            prev_cov: Matrix3::identity(),
            next: Vector3::new(1.5, 0.0, 0.5),
            next_cov: Matrix3::identity(),
            prev_d_disparity: Vector3::new(0.2, 0.01, 0.03),
            next_d_disparity: Vector3::new(0.1, 0.0, 0.02),
            prev_right_uv: [0.5, -0.2],
            next_right_uv: [-0.25, 0.4],
            pixels: Some(px),
        };
        let d = DisparityOffset { offset_px: 0.1, slope_px: [0.2, -0.4], ..DisparityOffset::zero() };
        let q = with_disparity_offset(&[p], &d)[0];
        let (dp, dn) = (0.1 + 0.2 * 0.5 + 0.4 * 0.2, 0.1 - 0.2 * 0.25 - 0.4 * 0.4);
        assert!((q.prev - (p.prev + p.prev_d_disparity * dp)).norm() < 1e-15);
        assert!((q.next - (p.next + p.next_d_disparity * dn)).norm() < 1e-15);
        let (qp, pp) = (q.pixels.unwrap(), p.pixels.unwrap());
        assert!((qp.prev[1].x - (pp.prev[1].x + dp)).abs() < 1e-12 && qp.prev[1].y == pp.prev[1].y);
        assert!((qp.next[1].x - (pp.next[1].x + dn)).abs() < 1e-12 && qp.next[0] == pp.next[0]);
    }

    #[test]
    fn too_few_steps_fail_by_name() {
        let steps: Vec<(&[PointPair], &MotionEstimate)> = Vec::new();
        let e = estimate_disparity_offset(&steps, &CalibrationConfig::default()).unwrap_err();
        assert!(e.to_string().contains("0 steps"), "{e}");
    }
}
