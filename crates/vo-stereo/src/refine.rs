//! The motion refined in pixel space: a two-pair bundle adjustment of the step.
//!
//! Eq. 3 weights each point pair by the inverse of its triangulated 3-D covariances, and those
//! are evaluated at the measured disparity: a point measured nearer than it is gets a smaller
//! covariance, hence more weight, than one measured farther (the depth σ goes as `1/d²`, the
//! weight as `d⁴`). The weights are thereby correlated with the errors, and the estimate is biased
//! at second order in the pixel noise: a Monte-Carlo of a 256² Hazcam pair at 0.15 px noise gives
//! steps 0.33 % short and a disparity-offset-like misfit that grows with range
//! (`tests/motion_bias.rs`, `docs/notes/vo.md`). The noise is homogeneous in the images, not in
//! space, so the remedy is to estimate where it is homogeneous: the motion and every point
//! together, by the reprojection error of the four pixels of each pair (earlier left and right,
//! later left and right), each with its own 2×2 covariance.
//!
//! Unknowns: the motion `(R, t)` (`p_prev = R p_next + t`, perturbed as [`crate::motion`]:
//! `R ← Exp(δθ) R`, `t ← t + δt`) and each point `X` in the earlier rover frame. The later pair
//! sees `Y = Rᵀ (X − t)`: `∂Y/∂X = Rᵀ`, `∂Y/∂δθ = Rᵀ [X − t]ₓ`, `∂Y/∂δt = −Rᵀ`. The points are
//! eliminated per point (a Schur complement on the six motion unknowns), so a step of `n` points
//! costs `O(n)`. The motion's covariance is the inverse of the reduced normal matrix, scaled by the
//! χ² per degree of freedom (`5n − 6`) where that exceeds 1.

use camera::CameraModel;
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x6, Matrix6, Point2, Rotation3, SVector, Vector2, Vector3};

use crate::VoError;
use crate::motion::{MotionConfig, MotionEstimate, PointPair};

/// Where a point pair was measured: its pixels in the four images of the step and their
/// covariances (px²). Index 0 is the left image, 1 the right.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairPixels {
    /// Pixels in the earlier pair.
    pub prev: [Point2<f64>; 2],
    /// Their covariances.
    pub prev_cov: [Matrix2<f64>; 2],
    /// Pixels in the later pair.
    pub next: [Point2<f64>; 2],
    /// Their covariances.
    pub next_cov: [Matrix2<f64>; 2],
}

/// The camera models of a step's two pairs (rover frames), left then right.
#[derive(Debug, Clone, Copy)]
pub struct StepModels<'a> {
    /// The earlier pair.
    pub prev: [&'a CameraModel; 2],
    /// The later pair.
    pub next: [&'a CameraModel; 2],
}

/// χ² of a point's eight pixel residuals with its three coordinates fitted (5 degrees of freedom)
/// at 99.9 %.
pub const POINT_CHI2_5DOF: f64 = 20.52;

struct PointFit {
    x: Vector3<f64>,
    pix: PairPixels,
    w: [[Matrix2<f64>; 2]; 2],
    /// The right pixels in half-widths from the centre (earlier, later), where a disparity
    /// offset plane is evaluated.
    uv: [[f64; 2]; 2],
}

/// One observation: the residual (measured − predicted) and the Jacobians on the point and the
/// motion, or `None` when the point does not project.
type Obs = (Vector2<f64>, Matrix2x3<f64>, nalgebra::Matrix2x6<f64>);

fn observations(p: &PointFit, models: &StepModels<'_>, r: &Rotation3<f64>, t: &Vector3<f64>) -> Option<[Obs; 4]> {
    let rt = r.matrix().transpose();
    let y = rt * (p.x - t);
    let mut out = [(Vector2::zeros(), Matrix2x3::zeros(), nalgebra::Matrix2x6::zeros()); 4];
    for eye in 0..2 {
        let a = models.prev[eye].project_with_jacobians(&p.x).ok()?;
        out[eye] = (p.pix.prev[eye] - a.pixel, a.d_pixel_d_point, nalgebra::Matrix2x6::zeros());
        let b = models.next[eye].project_with_jacobians(&y).ok()?;
        let d = b.d_pixel_d_point * rt;
        let mut jm = nalgebra::Matrix2x6::zeros();
        jm.fixed_view_mut::<2, 3>(0, 0).copy_from(&(d * (p.x - t).cross_matrix()));
        jm.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-d));
        out[2 + eye] = (p.pix.next[eye] - b.pixel, d, jm);
    }
    out.iter().all(|(e, _, _)| e.iter().all(|v| v.is_finite())).then_some(out)
}

fn weight(p: &PointFit, k: usize) -> &Matrix2<f64> {
    &p.w[k / 2][k % 2]
}

fn point_chi2(p: &PointFit, obs: &[Obs; 4]) -> f64 {
    (0..4).map(|k| (obs[k].0.transpose() * weight(p, k) * obs[k].0)[0]).sum()
}

/// A solution: the motion, the reduced normal matrix (the points eliminated) and the χ².
type Solution = (Rotation3<f64>, Vector3<f64>, Matrix6<f64>, f64);

/// Gauss–Newton over the motion and the points; `None` when the normal matrix is singular or a
/// point stops projecting.
fn solve(
    points: &mut [PointFit],
    models: &StepModels<'_>,
    mut r: Rotation3<f64>,
    mut t: Vector3<f64>,
) -> Option<Solution> {
    let mut s = Matrix6::zeros();
    let mut chi2 = 0.0;
    for it in 0..15 {
        s = Matrix6::zeros();
        let mut g = SVector::<f64, 6>::zeros();
        chi2 = 0.0;
        let mut per_point = Vec::with_capacity(points.len());
        for p in points.iter() {
            let obs = observations(p, models, &r, &t)?;
            let (mut hpp, mut hpm, mut bp) = (Matrix3::zeros(), Matrix3x6::zeros(), Vector3::zeros());
            for (k, (e, jx, jm)) in obs.iter().enumerate() {
                let w = weight(p, k);
                hpp += jx.transpose() * w * jx;
                hpm += jx.transpose() * w * jm;
                bp += jx.transpose() * w * e;
                s += jm.transpose() * w * jm;
                g += jm.transpose() * w * e;
                chi2 += (e.transpose() * w * e)[0];
            }
            let hpp_inv = hpp.try_inverse()?;
            s -= hpm.transpose() * hpp_inv * hpm;
            g -= hpm.transpose() * hpp_inv * bp;
            per_point.push((hpp_inv, hpm, bp));
        }
        let dm = s.try_inverse()? * g;
        if !dm.iter().all(|v| v.is_finite()) {
            return None;
        }
        for (p, (hpp_inv, hpm, bp)) in points.iter_mut().zip(&per_point) {
            p.x += hpp_inv * (bp - hpm * dm);
        }
        r = Rotation3::new(Vector3::new(dm[0], dm[1], dm[2])) * r;
        t += Vector3::new(dm[3], dm[4], dm[5]);
        if it > 0 && dm.norm() < 1e-10 {
            break;
        }
    }
    Some((r, t, s, chi2))
}

/// The inliers of the motion `(r, t)` among `pairs` (its Mahalanobis test, `cfg.inlier_chi2`)
/// that carry their pixels, each started from its two triangulations fused with their 3-D
/// covariances.
fn point_fits(pairs: &[PointPair], r: &Rotation3<f64>, t: &Vector3<f64>, cfg: &MotionConfig) -> Vec<PointFit> {
    let inverse = |c: &Matrix2<f64>| c.try_inverse().filter(|w| w.iter().all(|v| v.is_finite()));
    pairs
        .iter()
        .filter(|p| crate::motion::mahalanobis2(p, r, t) < cfg.inlier_chi2)
        .filter_map(|p| {
            let pix = p.pixels?;
            let w = [
                [inverse(&pix.prev_cov[0])?, inverse(&pix.prev_cov[1])?],
                [inverse(&pix.next_cov[0])?, inverse(&pix.next_cov[1])?],
            ];
            let (wa, wb) =
                (p.prev_cov.try_inverse()?, (r.matrix() * p.next_cov * r.matrix().transpose()).try_inverse()?);
            let x = (wa + wb).try_inverse()? * (wa * p.prev + wb * (r * p.next + t));
            Some(PointFit { x, pix, w, uv: [p.prev_right_uv, p.next_right_uv] })
        })
        .collect()
}

/// The step's motion refined from `start` (Eq. 3's estimate) by the reprojection error of every
/// inlier's four pixels, the points estimated with it. The inliers are first those of `start` (its
/// Mahalanobis test, `cfg.inlier_chi2`), then those whose eight residuals stay under
/// [`POINT_CHI2_5DOF`]; pairs without [`PointPair::pixels`] are left out.
///
/// # Errors
/// [`VoError::TooFewInliers`] below `cfg.min_inliers`; [`VoError::PoorGeometry`] when the normal
/// matrix is singular or the motion's σ exceeds the limits of `cfg`.
pub fn refine_in_pixels(
    pairs: &[PointPair],
    models: &StepModels<'_>,
    start: &MotionEstimate,
    cfg: &MotionConfig,
) -> Result<MotionEstimate, VoError> {
    let needed = cfg.min_inliers.max(3);
    let mut r = start.t_prev_next.rotation.to_rotation_matrix();
    let mut t = start.t_prev_next.translation.vector;
    let mut points = point_fits(pairs, &r, &t, cfg);
    const SINGULAR: &str = "singular normal matrix in the pixel refinement";
    let mut solved = None;
    // Solve, drop the points whose residuals fail their test at the solution, and solve again
    // while that changes the set (at most three re-selections).
    for round in 0..4 {
        if points.len() < needed {
            return Err(VoError::TooFewInliers { found: points.len(), needed });
        }
        let Some((r1, t1, s, chi2)) = solve(&mut points, models, r, t) else {
            return Err(VoError::PoorGeometry { reason: SINGULAR.into() });
        };
        (r, t) = (r1, t1);
        solved = Some((s, chi2));
        let before = points.len();
        if round < 3 {
            points.retain(|p| observations(p, models, &r, &t).is_some_and(|o| point_chi2(p, &o) < POINT_CHI2_5DOF));
        }
        if points.len() == before {
            break;
        }
    }
    let Some((s, chi2)) = solved else {
        return Err(VoError::PoorGeometry { reason: SINGULAR.into() });
    };
    let inliers = points.len();
    crate::motion::finish(&r, &t, &s, chi2, inliers, (5 * inliers).saturating_sub(6), cfg, SINGULAR)
}

/// One step for [`disparity_offset_in_pixels`]: its point pairs, the motion found from them and
/// the camera models of its two pairs.
#[derive(Debug, Clone, Copy)]
pub struct PixelStep<'a> {
    /// The tracked point pairs (with their pixels).
    pub pairs: &'a [PointPair],
    /// The step's motion (Eq. 3 or refined): the start, and its inliers the points used.
    pub motion: &'a MotionEstimate,
    /// The four camera models.
    pub models: StepModels<'a>,
}

/// A step's share of the joint fit: its motion, points, and what the back-substitution needs.
struct StepState<'a> {
    models: StepModels<'a>,
    points: Vec<PointFit>,
    r: Rotation3<f64>,
    t: Vector3<f64>,
}

/// Terms of the right pixels' correction: `x` by `δ₀ + δ_u u + δ_v v`, `y` by
/// `ε₀ + ε_u u + ε_v v`.
const TERMS: usize = 6;
type Terms = SVector<f64, TERMS>;

/// A point eliminated from a step's normal equations: `H_pp⁻¹`, `H_pm`, `H_pδ`, `b_p`.
type PointElim = (Matrix3<f64>, Matrix3x6<f64>, nalgebra::SMatrix<f64, 3, TERMS>, Vector3<f64>);

/// A step's motion eliminated onto the offset: `H_mm⁻¹`, `H_mδ`, `g_m` and its points'.
type StepElim = (Matrix6<f64>, nalgebra::SMatrix<f64, 6, TERMS>, SVector<f64, 6>, Vec<PointElim>);

/// The rows of the correction at `uv` (half-widths from the centre): the x term's and the y
/// term's coefficients on `[δ₀, δ_u, δ_v, ε₀, ε_u, ε_v]`.
fn basis(uv: [f64; 2]) -> (Terms, Terms) {
    let mut bx = Terms::zeros();
    let mut by = Terms::zeros();
    bx[0] = 1.0;
    bx[1] = uv[0];
    bx[2] = uv[1];
    by[3] = 1.0;
    by[4] = uv[0];
    by[5] = uv[1];
    (bx, by)
}

/// A step's observations with the correction `d` added to its right pixels (the measured right
/// pixel plus the correction is what the recorded models predict), and each one's Jacobian on
/// the correction's terms (minus their coefficients).
fn offset_observations(
    p: &PointFit,
    models: &StepModels<'_>,
    r: &Rotation3<f64>,
    t: &Vector3<f64>,
    d: &Terms,
    vertical: bool,
) -> Option<[(Obs, nalgebra::SMatrix<f64, 2, TERMS>); 4]> {
    let obs = observations(p, models, r, t)?;
    Some([0, 1, 2, 3].map(|k| {
        let (mut e, jx, jm) = obs[k];
        let mut jd = nalgebra::SMatrix::<f64, 2, TERMS>::zeros();
        if k % 2 == 1 {
            let (bx, mut by) = basis(p.uv[k / 2]);
            if !vertical {
                by = Terms::zeros();
            }
            e.x += bx.dot(d);
            e.y += by.dot(d);
            jd.set_row(0, &(-bx.transpose()));
            jd.set_row(1, &(-by.transpose()));
        }
        ((e, jx, jm), jd)
    }))
}

/// The stereo pair's disparity offset `δ(u, v) = δ₀ + δ_u u + δ_v v` estimated with every step's
/// motion and every inlier's point by the reprojection error of their pixels, with the right
/// pixels' vertical offset `ε₀ + ε_u u + ε_v v` beside it (the vertical parallax the recorded
/// models leave, which a fisheye's curved epipolar lines otherwise pass into the x terms:
/// [`crate::DisparityOffset::vertical_px`]) — the same fit as
/// [`crate::calibration::estimate_disparity_offset`], but where the noise is homogeneous, so that
/// the weights do not come from the measured disparities (the bias [`refine_in_pixels`] removes
/// from a step reads, in a fit of 3-D points, as an offset that grows down the image). The points
/// are eliminated per point and then the motions per step (nested Schur complements onto the
/// six shared unknowns), so the cost is linear in the points. The inliers are each step's
/// motion's, then those whose eight residuals stay under [`POINT_CHI2_5DOF`] at the joint
/// solution (re-selected at most three times). The covariance is the inverse of the reduced
/// normal matrix, scaled by the χ² per degree of freedom where that exceeds 1.
///
/// # Errors
/// [`VoError::PoorGeometry`] when fewer than `calib.min_steps` steps keep `cfg.min_inliers`
/// points, when the normal matrix is singular, or when the offset comes out beyond
/// `calib.max_offset_px`.
pub fn disparity_offset_in_pixels(
    steps: &[PixelStep<'_>],
    cfg: &MotionConfig,
    calib: &crate::CalibrationConfig,
) -> Result<crate::DisparityOffset, VoError> {
    let poor = |reason: String| VoError::PoorGeometry { reason };
    let needed = cfg.min_inliers.max(3);
    let mut states: Vec<StepState<'_>> = steps
        .iter()
        .filter_map(|s| {
            let r = s.motion.t_prev_next.rotation.to_rotation_matrix();
            let t = s.motion.t_prev_next.translation.vector;
            let points = point_fits(s.pairs, &r, &t, cfg);
            (points.len() >= needed).then_some(StepState { models: s.models, points, r, t })
        })
        .collect();
    if states.len() < calib.min_steps.max(1) {
        return Err(poor(format!(
            "{} steps with {needed} or more inliers carrying pixels, {} needed",
            states.len(),
            calib.min_steps
        )));
    }
    let vertical = calib.fit_vertical_parallax;
    let mut d = Terms::zeros();
    let singular = || poor("singular normal matrix in the pixel fit of the disparity offset".into());
    let (mut a_dd, mut chi2) = (nalgebra::SMatrix::<f64, TERMS, TERMS>::zeros(), 0.0);
    for round in 0..4 {
        for _ in 0..10 {
            a_dd = nalgebra::SMatrix::<f64, TERMS, TERMS>::zeros();
            let mut b_d = Terms::zeros();
            chi2 = 0.0;
            // Per step: the points eliminated, then the motion.
            let mut backsub: Vec<StepElim> = Vec::with_capacity(states.len());
            for st in &states {
                let (mut hmm, mut hmd, mut hdd) = (
                    Matrix6::zeros(),
                    nalgebra::SMatrix::<f64, 6, TERMS>::zeros(),
                    nalgebra::SMatrix::<f64, TERMS, TERMS>::zeros(),
                );
                let (mut gm, mut gd) = (SVector::<f64, 6>::zeros(), Terms::zeros());
                let mut elim = Vec::with_capacity(st.points.len());
                for p in &st.points {
                    let obs = offset_observations(p, &st.models, &st.r, &st.t, &d, vertical).ok_or_else(singular)?;
                    let (mut hpp, mut hpm, mut hpd, mut bp) = (
                        Matrix3::zeros(),
                        Matrix3x6::zeros(),
                        nalgebra::SMatrix::<f64, 3, TERMS>::zeros(),
                        Vector3::zeros(),
                    );
                    for (k, ((e, jx, jm), jd)) in obs.iter().enumerate() {
                        let w = weight(p, k);
                        hpp += jx.transpose() * w * jx;
                        hpm += jx.transpose() * w * jm;
                        hpd += jx.transpose() * w * jd;
                        bp += jx.transpose() * w * e;
                        hmm += jm.transpose() * w * jm;
                        hmd += jm.transpose() * w * jd;
                        hdd += jd.transpose() * w * jd;
                        gm += jm.transpose() * w * e;
                        gd += jd.transpose() * w * e;
                        chi2 += (e.transpose() * w * e)[0];
                    }
                    let hpp_inv = hpp.try_inverse().ok_or_else(singular)?;
                    hmm -= hpm.transpose() * hpp_inv * hpm;
                    hmd -= hpm.transpose() * hpp_inv * hpd;
                    hdd -= hpd.transpose() * hpp_inv * hpd;
                    gm -= hpm.transpose() * hpp_inv * bp;
                    gd -= hpd.transpose() * hpp_inv * bp;
                    elim.push((hpp_inv, hpm, hpd, bp));
                }
                let hmm_inv = hmm.try_inverse().ok_or_else(singular)?;
                a_dd += hdd - hmd.transpose() * hmm_inv * hmd;
                b_d += gd - hmd.transpose() * hmm_inv * gm;
                backsub.push((hmm_inv, hmd, gm, elim));
            }
            if !vertical {
                // The vertical terms held at zero: unit rows with nothing to fit.
                for k in 3..TERMS {
                    a_dd[(k, k)] = 1.0;
                }
            }
            let dd = a_dd.try_inverse().ok_or_else(singular)? * b_d;
            if !dd.iter().all(|v| v.is_finite()) {
                return Err(singular());
            }
            d += dd;
            for (st, (hmm_inv, hmd, gm, elim)) in states.iter_mut().zip(&backsub) {
                let dm = hmm_inv * (gm - hmd * dd);
                for (p, (hpp_inv, hpm, hpd, bp)) in st.points.iter_mut().zip(elim) {
                    p.x += hpp_inv * (bp - hpm * dm - hpd * dd);
                }
                st.r = Rotation3::new(Vector3::new(dm[0], dm[1], dm[2])) * st.r;
                st.t += Vector3::new(dm[3], dm[4], dm[5]);
            }
            if dd.norm() < 1e-7 {
                break;
            }
        }
        if round == 3 {
            break;
        }
        // Re-select each step's points by their residuals at the joint solution.
        let mut changed = false;
        for st in &mut states {
            let before = st.points.len();
            let (models, r, t) = (st.models, st.r, st.t);
            st.points.retain(|p| {
                offset_observations(p, &models, &r, &t, &d, vertical).is_some_and(|o| {
                    (0..4).map(|k| (o[k].0.0.transpose() * weight(p, k) * o[k].0.0)[0]).sum::<f64>() < POINT_CHI2_5DOF
                })
            });
            changed |= st.points.len() != before;
        }
        states.retain(|st| st.points.len() >= needed);
        if states.len() < calib.min_steps.max(1) {
            return Err(poor(format!("{} steps left after re-selecting the inliers", states.len())));
        }
        if !changed {
            break;
        }
    }
    let points: usize = states.iter().map(|s| s.points.len()).sum();
    let dof = (5 * points).saturating_sub(6 * states.len() + if vertical { TERMS } else { 3 }).max(1);
    let chi2_per_dof = chi2 / dof as f64;
    let full = a_dd.try_inverse().ok_or_else(singular)? * chi2_per_dof.max(1.0);
    if d.iter().any(|v| v.abs() > calib.max_offset_px) {
        return Err(poor(format!("right-pixel correction {:?} px beyond {} px", d.as_slice(), calib.max_offset_px)));
    }
    let sigma = |k: usize| full[(k, k)].max(0.0).sqrt();
    Ok(crate::DisparityOffset {
        offset_px: d[0],
        sigma_px: sigma(0),
        slope_px: [d[1], d[2]],
        vertical_px: [d[3], d[4], d[5]],
        covariance: full.fixed_view::<3, 3>(0, 0).into_owned(),
        vertical_sigma_px: if vertical { [sigma(3), sigma(4), sigma(5)] } else { [0.0; 3] },
        steps: states.len(),
        points,
        chi2_per_dof,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::motion::estimate_motion;
    use crate::stereo::triangulate;
    use crate::test_rig::hazcams;
    use nalgebra::Isometry3;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn cfg() -> MotionConfig {
        MotionConfig {
            ransac_iterations: 200,
            inlier_chi2: 16.27,
            min_inliers: 8,
            max_rotation_sigma_rad: 0.05,
            max_translation_sigma_m: 0.1,
            seed: 7,
        }
    }

    /// A step of `motion` over ground points 1.6–4.6 m ahead and ±2 m across, 0.5 m below the
    /// cameras, seen in all four images with `sigma` px of noise on every pixel; the pairs as VO
    /// builds them (triangulated with the floor `sigma`, pixels kept).
    fn step(
        models: &(CameraModel, CameraModel),
        motion: &Isometry3<f64>,
        sigma: f64,
        rng: &mut ChaCha8Rng,
        n: usize,
    ) -> Vec<PointPair> {
        biased_step(models, motion, sigma, rng, n, &[0.0; TERMS], 0.0)
    }

    /// [`step`] through a calibration whose right pixels' x are off by the plane `bias`
    /// (`[δ₀, δ_u, δ_v]`, the measured right pixel plus the plane is the recorded models'
    /// prediction), the right pixels' `uv` kept, the points up to `relief_m` above the ground
    /// (rocks).
    fn biased_step(
        models: &(CameraModel, CameraModel),
        motion: &Isometry3<f64>,
        sigma: f64,
        rng: &mut ChaCha8Rng,
        n: usize,
        bias: &[f64; TERMS],
        relief_m: f64,
    ) -> Vec<PointPair> {
        let bias = Terms::from_column_slice(bias);
        let (l, r) = models;
        let c = Matrix2::identity() * sigma.max(0.01).powi(2);
        let mut g = || -> f64 { StandardNormal.sample(rng) };
        let mut pairs = Vec::new();
        let mut tries = 0;
        while pairs.len() < n && tries < 100 * n {
            tries += 1;
            let prev = Vector3::new(
                1.6 + 3.0 * (0.5 * g()).tanh().abs(),
                2.0 * (0.5 * g()).tanh(),
                0.5 - relief_m * (0.5 * g()).tanh().abs(),
            );
            let next = motion.inverse_transform_point(&prev.into()).coords;
            let mut pix = Vec::new();
            let mut uv = Vec::new();
            for (k, (m, x)) in [(l, prev), (r, prev), (l, next), (r, next)].into_iter().enumerate() {
                match m.project(&x) {
                    Ok(p) if p.x > 5.0 && p.x < 250.0 && p.y > 5.0 && p.y < 250.0 => {
                        let w = [(p.x - 127.5) / 128.0, (p.y - 127.5) / 128.0];
                        let (bx, by) = basis(w);
                        let (ox, oy) = if k % 2 == 1 { (bx.dot(&bias), by.dot(&bias)) } else { (0.0, 0.0) };
                        pix.push(Point2::new(p.x - ox + sigma * g(), p.y - oy + sigma * g()));
                        uv.push(w);
                    }
                    _ => break,
                }
            }
            if pix.len() < 4 {
                continue;
            }
            let (Some(a), Some(b)) = (
                triangulate(l, r, &pix[0], &pix[1], &c, &c, [0.3, 30.0]),
                triangulate(l, r, &pix[2], &pix[3], &c, &c, [0.3, 30.0]),
            ) else {
                continue;
            };
            pairs.push(PointPair {
                prev: a.0,
                prev_cov: a.1,
                next: b.0,
                next_cov: b.1,
                prev_d_disparity: a.2,
                next_d_disparity: b.2,
                prev_right_uv: uv[1],
                next_right_uv: uv[3],
                pixels: Some(PairPixels {
                    prev: [pix[0], pix[1]],
                    prev_cov: [c, c],
                    next: [pix[2], pix[3]],
                    next_cov: [c, c],
                }),
            });
        }
        pairs
    }

    /// Noise-free pixels: the refinement lands on the motion to 1e-6 from Eq. 3's estimate.
    #[test]
    fn exact_pixels_give_the_exact_motion() {
        let models = hazcams();
        let truth = Isometry3::new(Vector3::new(0.7, 0.03, -0.01), Vector3::new(0.004, -0.006, 0.05));
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(2);
        let pairs = step(&models, &truth, 0.0, &mut rng, 40);
        assert!(pairs.len() >= 30, "{}", pairs.len());
        let start = estimate_motion(&pairs, &cfg()).unwrap();
        let sm = StepModels { prev: [&models.0, &models.1], next: [&models.0, &models.1] };
        let m = refine_in_pixels(&pairs, &sm, &start, &cfg()).unwrap();
        assert!((m.t_prev_next.translation.vector - truth.translation.vector).norm() < 1e-6);
        assert!((m.t_prev_next.rotation * truth.rotation.inverse()).angle() < 1e-6);
        assert_eq!(m.inliers, pairs.len());
    }

    /// The bias this module removes, on 120 steps of 0.75 m at 0.3 px of pixel noise: Eq. 3's
    /// steps come out short by more than 6 standard errors of their mean (weights from the
    /// measured disparities), the refined ones within 3 standard errors of the truth; the
    /// refinement's scatter is no larger than Eq. 3's (+10 %).
    #[test]
    fn the_refinement_removes_the_bias_of_weights_from_measured_disparities() {
        let models = hazcams();
        let truth = Isometry3::translation(0.75, 0.0, 0.0);
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
        let sm = StepModels { prev: [&models.0, &models.1], next: [&models.0, &models.1] };
        let (mut eq3, mut pix) = (Vec::new(), Vec::new());
        for _ in 0..120 {
            let pairs = step(&models, &truth, 0.3, &mut rng, 60);
            let Ok(start) = estimate_motion(&pairs, &cfg()) else { continue };
            let Ok(m) = refine_in_pixels(&pairs, &sm, &start, &cfg()) else { continue };
            eq3.push(start.t_prev_next.translation.x - 0.75);
            pix.push(m.t_prev_next.translation.x - 0.75);
        }
        assert!(eq3.len() >= 110, "{} steps", eq3.len());
        let stats = |v: &[f64]| {
            let n = v.len() as f64;
            let mean = v.iter().sum::<f64>() / n;
            let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            (mean, sd, sd / n.sqrt())
        };
        let (m3, sd3, se3) = stats(&eq3);
        let (mp, sdp, sep) = stats(&pix);
        assert!(m3 < -6.0 * se3, "Eq. 3 bias {m3} m (standard error {se3})");
        assert!(mp.abs() < 3.0 * sep, "refined bias {mp} m (standard error {sep})");
        assert!(sdp < 1.1 * sd3, "scatter {sdp} vs {sd3}");
    }

    /// 80 steps of 0.75 m with a little sideways motion and turn through `bias` ([`biased_step`],
    /// 0.15 px noise, 60 points, 0.4 m of relief), each with Eq. 3's motion (the steps where it
    /// fails left out).
    fn biased_drive(
        models: &(CameraModel, CameraModel),
        bias: &[f64; TERMS],
        seed: u64,
    ) -> Vec<(Vec<PointPair>, MotionEstimate)> {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        let mut steps = Vec::new();
        for k in 0..80 {
            let truth = Isometry3::new(
                Vector3::new(0.75, 0.05 * (f64::from(k) * 0.9).sin(), 0.0),
                Vector3::new(0.0, 0.0, 0.03 * (f64::from(k) * 0.5).cos()),
            );
            let pairs = biased_step(models, &truth, 0.15, &mut rng, 60, bias, 0.4);
            let Ok(m) = estimate_motion(&pairs, &cfg()) else { continue };
            steps.push((pairs, m));
        }
        steps
    }

    /// 80 steps of 0.75 m over ground with rocks up to 0.4 m high, through a calibration whose
    /// disparity is 0.1 px off at the centre, 0.05 px more per half-width across and 0.08 px less
    /// down, at 0.15 px of pixel noise: the fit in pixels recovers each term within 3σ of its
    /// own σ (which is under 0.05 px), where the fit of the 3-D points (weights from the measured
    /// disparities) fails or misses a term by more than 3σ.
    #[test]
    fn the_disparity_offset_in_pixels_is_free_of_the_weights_bias() {
        let models = hazcams();
        let bias = [0.1, 0.05, -0.08, 0.0, 0.0, 0.0];
        let sm = StepModels { prev: [&models.0, &models.1], next: [&models.0, &models.1] };
        let steps = biased_drive(&models, &bias, 4);
        assert!(steps.len() >= 76, "{} steps", steps.len());
        let calib = crate::CalibrationConfig::default();
        let pixel_steps: Vec<PixelStep<'_>> =
            steps.iter().map(|(p, m)| PixelStep { pairs: p, motion: m, models: sm }).collect();
        let d = disparity_offset_in_pixels(&pixel_steps, &cfg(), &calib).unwrap();
        let three_d: Vec<(&[PointPair], &MotionEstimate)> = steps.iter().map(|(p, m)| (p.as_slice(), m)).collect();
        let terms = |d: &crate::DisparityOffset| [d.offset_px, d.slope_px[0], d.slope_px[1]];
        let e = terms(&d);
        eprintln!("pixels {e:?} (σ {:?}), true {bias:?}", d.covariance.diagonal().map(f64::sqrt));
        for k in 0..3 {
            let sigma = d.covariance[(k, k)].sqrt();
            assert!(sigma < 0.05, "term {k}: σ {sigma}");
            assert!((e[k] - bias[k]).abs() < 3.0 * sigma, "term {k}: {d:?}");
        }
        assert_eq!(d.vertical_px, [0.0; 3], "the vertical terms are held at zero unless asked for");
        // Fitted beside the plane, the vertical terms that are not there come out as nothing, and
        // the plane's terms stay within 3σ.
        let dv = disparity_offset_in_pixels(
            &pixel_steps,
            &cfg(),
            &crate::CalibrationConfig { fit_vertical_parallax: true, ..calib },
        )
        .unwrap();
        for (k, (v, sigma)) in dv.vertical_px.iter().zip(dv.vertical_sigma_px).enumerate() {
            assert!(sigma < 0.05 && v.abs() < 3.0 * sigma, "vertical term {k}: {v} (σ {sigma})");
        }
        let ev = terms(&dv);
        for k in 0..3 {
            assert!((ev[k] - bias[k]).abs() < 3.0 * dv.covariance[(k, k)].sqrt(), "term {k} with the vertical: {dv:?}");
        }
        // Both fits give the offset to add to the measured right pixels: the plane `bias`.
        match crate::estimate_disparity_offset(&three_d, &calib) {
            Ok(d3) => {
                let e3 = terms(&d3);
                eprintln!("3-D points {e3:?} (σ {:?})", d3.covariance.diagonal().map(f64::sqrt));
                assert!((0..3).any(|k| (e3[k] - bias[k]).abs() > 3.0 * d3.covariance[(k, k)].sqrt()), "{d3:?}");
            }
            Err(err) => eprintln!("3-D points: {err}"),
        }
    }

    /// A right eye whose recorded model leaves a vertical parallax of 0.06 px (0.02 more per
    /// half-width across, 0.03 less down) besides the disparity plane, at 0.15 px of pixel
    /// noise: the six terms come back within 3σ, each σ under 0.05 px. (On gusev-1km seed 101
    /// the right Hazcam's calibration leaves +0.05 to +0.07 px of vertical parallax,
    /// `docs/notes/vo.md`.)
    #[test]
    fn the_right_eyes_vertical_parallax_is_estimated_with_the_disparity_plane() {
        let models = hazcams();
        let bias = [0.1, 0.05, -0.08, 0.06, 0.02, -0.03];
        let sm = StepModels { prev: [&models.0, &models.1], next: [&models.0, &models.1] };
        let steps = biased_drive(&models, &bias, 11);
        assert!(steps.len() >= 76, "{} steps", steps.len());
        let pixel_steps: Vec<PixelStep<'_>> =
            steps.iter().map(|(p, m)| PixelStep { pairs: p, motion: m, models: sm }).collect();
        let calib = crate::CalibrationConfig { fit_vertical_parallax: true, ..Default::default() };
        let d = disparity_offset_in_pixels(&pixel_steps, &cfg(), &calib).unwrap();
        let e = [d.offset_px, d.slope_px[0], d.slope_px[1], d.vertical_px[0], d.vertical_px[1], d.vertical_px[2]];
        let sigma = [
            d.covariance[(0, 0)].sqrt(),
            d.covariance[(1, 1)].sqrt(),
            d.covariance[(2, 2)].sqrt(),
            d.vertical_sigma_px[0],
            d.vertical_sigma_px[1],
            d.vertical_sigma_px[2],
        ];
        eprintln!("estimated {e:?} (σ {sigma:?}), true {bias:?}");
        for k in 0..TERMS {
            assert!(sigma[k] < 0.05, "term {k}: σ {}", sigma[k]);
            assert!((e[k] - bias[k]).abs() < 3.0 * sigma[k], "term {k}: {} against {}", e[k], bias[k]);
        }
    }

    /// Without pixels there is nothing to refine: too few inliers, by name.
    #[test]
    fn pairs_without_pixels_fail_by_name() {
        let models = hazcams();
        let truth = Isometry3::translation(0.75, 0.0, 0.0);
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let mut pairs = step(&models, &truth, 0.1, &mut rng, 30);
        let start = estimate_motion(&pairs, &cfg()).unwrap();
        pairs.iter_mut().for_each(|p| p.pixels = None);
        let sm = StepModels { prev: [&models.0, &models.1], next: [&models.0, &models.1] };
        assert!(matches!(
            refine_in_pixels(&pairs, &sm, &start, &cfg()),
            Err(VoError::TooFewInliers { found: 0, needed: 8 })
        ));
    }
}
