//! Motion from matched 3-D points: RANSAC on minimal 3-point sets, then the maximum-likelihood
//! estimate of the paper's Eq. 3 by Gauss–Newton, and its covariance.
//!
//! With `X_k` a point triangulated in the rover frame at the earlier pair and `X_{k+1}` the same
//! point at the later pair, the motion `T = t_prev_next = (R, t)` predicts `X_k = R X_{k+1} + t`.
//! Eq. 3 minimises `Σ eᵢᵀ Wᵢ eᵢ`, `eᵢ = X_k,i − R X_{k+1},i − t`, `Wᵢ = (Σ_k,i + R Σ_{k+1},i Rᵀ)⁻¹`.
//! The update is `R ← Exp(δθ) R`, `t ← t + δt`; the 6×6 covariance is in that tangent order
//! `[δθ; δt]` (see `docs/notes/vo.md`).

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, SVector, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::VoError;
use crate::refine::PairPixels;

/// A 3-D point seen in both pairs, each with its covariance (rover frames of the two pairs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPair {
    /// Position at the earlier pair, metres.
    pub prev: Vector3<f64>,
    /// Its covariance, m².
    pub prev_cov: Matrix3<f64>,
    /// Position at the later pair, metres.
    pub next: Vector3<f64>,
    /// Its covariance, m².
    pub next_cov: Matrix3<f64>,
    /// Movement of `prev` per pixel of the pair's disparity offset (see
    /// [`crate::StereoPoint::d_position_d_disparity`]), m/px; zero where unknown.
    pub prev_d_disparity: Vector3<f64>,
    /// The same for `next`.
    pub next_d_disparity: Vector3<f64>,
    /// Where `prev` was seen in its right image, in half-widths from the image's centre
    /// (`[u, v]`, each in −1…1): the disparity offset may vary across the image.
    pub prev_right_uv: [f64; 2],
    /// The same for `next`.
    pub next_right_uv: [f64; 2],
    /// The four pixels the pair was measured at, with their covariances, for the refinement in
    /// pixel space ([`crate::refine`]); `None` where only the 3-D points are known.
    pub pixels: Option<PairPixels>,
}

/// Settings of the motion estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionConfig {
    /// RANSAC iterations.
    pub ransac_iterations: usize,
    /// Mahalanobis² threshold of an inlier (χ²₃; 16.3 is the 99.9 % point).
    pub inlier_chi2: f64,
    /// Fewest inliers accepted.
    pub min_inliers: usize,
    /// Largest 1-σ of the estimated rotation accepted, radians.
    pub max_rotation_sigma_rad: f64,
    /// Largest 1-σ of the estimated translation accepted, metres.
    pub max_translation_sigma_m: f64,
    /// Seed of the RANSAC draws.
    pub seed: u64,
}

/// A motion with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionEstimate {
    /// `t_prev_next`: the later rover frame in the earlier one.
    pub t_prev_next: Isometry3<f64>,
    /// Covariance `[δθ; δt]` (rad², m²).
    pub covariance: Matrix6<f64>,
    /// Inliers used.
    pub inliers: usize,
    /// χ² per degree of freedom of the inliers (1 when the point covariances are right).
    pub chi2_per_dof: f64,
}

/// `R, t` with `a ≈ R b + t` in the least-squares sense (Kabsch/Horn by SVD), or `None` when the
/// points are degenerate.
pub fn rigid_fit(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<(Rotation3<f64>, Vector3<f64>)> {
    let n = a.len();
    if n < 3 || b.len() != n {
        return None;
    }
    let ca = a.iter().sum::<Vector3<f64>>() / n as f64;
    let cb = b.iter().sum::<Vector3<f64>>() / n as f64;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (q - cb) * (p - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let s = svd.singular_values;
    if s[1] < 1e-9 * s[0].max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let r = Rotation3::from_matrix_unchecked(r);
    Some((r, ca - r * cb))
}

fn residual(p: &PointPair, r: &Rotation3<f64>, t: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
    let e = p.prev - (r * p.next + t);
    let rm = r.matrix();
    let cov = p.prev_cov + rm * p.next_cov * rm.transpose();
    (e, cov)
}

pub(crate) fn mahalanobis2(p: &PointPair, r: &Rotation3<f64>, t: &Vector3<f64>) -> f64 {
    let (e, cov) = residual(p, r, t);
    cov.try_inverse().map_or(f64::INFINITY, |w| (e.transpose() * w * e)[0])
}

/// Gauss–Newton on Eq. 3 over `pairs` from `(r, t)`; returns the solution, its normal matrix and
/// the χ² at the solution.
#[allow(clippy::type_complexity)]
fn gauss_newton(
    pairs: &[&PointPair],
    mut r: Rotation3<f64>,
    mut t: Vector3<f64>,
) -> Option<(Rotation3<f64>, Vector3<f64>, Matrix6<f64>, f64)> {
    let mut h = Matrix6::zeros();
    let mut chi2 = 0.0;
    for it in 0..20 {
        h = Matrix6::zeros();
        let mut g = SVector::<f64, 6>::zeros();
        chi2 = 0.0;
        for p in pairs {
            let (e, cov) = residual(p, &r, &t);
            let w = cov.try_inverse()?;
            // e = X_k − Exp(δθ) R X' − (t + δt): ∂e/∂δθ = [R X']ₓ, ∂e/∂δt = −I.
            let rx = r * p.next;
            let mut j = nalgebra::Matrix3x6::zeros();
            j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rx.cross_matrix());
            j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-Matrix3::identity()));
            h += j.transpose() * w * j;
            g += j.transpose() * w * e;
            chi2 += (e.transpose() * w * e)[0];
        }
        let d = h.try_inverse()? * (-g);
        if !d.iter().all(|v| v.is_finite()) {
            return None;
        }
        let dth = Vector3::new(d[0], d[1], d[2]);
        r = Rotation3::new(dth) * r;
        t += Vector3::new(d[3], d[4], d[5]);
        if it > 0 && d.norm() < 1e-10 {
            break;
        }
    }
    Some((r, t, h, chi2))
}

/// [`VoError::PoorGeometry`] when the largest rotation or translation σ of `covariance` exceeds
/// the limits of `cfg` (or is not a number).
pub(crate) fn check_sigmas(covariance: &Matrix6<f64>, cfg: &MotionConfig) -> Result<(), VoError> {
    let rot_sigma = (0..3).map(|k| covariance[(k, k)]).fold(0.0, f64::max).sqrt();
    let tr_sigma = (3..6).map(|k| covariance[(k, k)]).fold(0.0, f64::max).sqrt();
    if rot_sigma.is_nan() || rot_sigma > cfg.max_rotation_sigma_rad {
        return Err(VoError::PoorGeometry { reason: format!("rotation σ {:.3}° too large", rot_sigma.to_degrees()) });
    }
    if tr_sigma.is_nan() || tr_sigma > cfg.max_translation_sigma_m {
        return Err(VoError::PoorGeometry { reason: format!("translation σ {:.1} cm too large", tr_sigma * 100.0) });
    }
    Ok(())
}

/// The robust maximum-likelihood motion from `pairs`.
///
/// # Errors
/// [`VoError::TooFewInliers`] when RANSAC's consensus or the final inlier set is smaller than
/// `min_inliers`; [`VoError::PoorGeometry`] when the estimate's uncertainty exceeds the limits.
pub fn estimate_motion(pairs: &[PointPair], cfg: &MotionConfig) -> Result<MotionEstimate, VoError> {
    let n = pairs.len();
    let needed = cfg.min_inliers.max(3);
    if n < needed {
        return Err(VoError::TooFewInliers { found: n, needed });
    }
    let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(cfg.seed);
    let mut best: Option<(usize, Rotation3<f64>, Vector3<f64>)> = None;
    for _ in 0..cfg.ransac_iterations {
        let i = rng.random_range(0..n);
        let j = rng.random_range(0..n);
        let k = rng.random_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let a = [pairs[i].prev, pairs[j].prev, pairs[k].prev];
        let b = [pairs[i].next, pairs[j].next, pairs[k].next];
        // A minimal set must span a triangle, not a line (10 cm sides at least).
        if (b[1] - b[0]).cross(&(b[2] - b[0])).norm() < 0.01 {
            continue;
        }
        let Some((r, t)) = rigid_fit(&a, &b) else { continue };
        let count = pairs.iter().filter(|p| mahalanobis2(p, &r, &t) < cfg.inlier_chi2).count();
        if best.as_ref().is_none_or(|(c, _, _)| count > *c) {
            best = Some((count, r, t));
        }
    }
    let Some((count, mut r, mut t)) = best else {
        return Err(VoError::TooFewInliers { found: 0, needed });
    };
    if count < needed {
        return Err(VoError::TooFewInliers { found: count, needed });
    }
    // Refine on the consensus, re-select the inliers at the refined motion, refine again.
    let mut result = None;
    for _ in 0..3 {
        let inl: Vec<&PointPair> = pairs.iter().filter(|p| mahalanobis2(p, &r, &t) < cfg.inlier_chi2).collect();
        if inl.len() < needed {
            return Err(VoError::TooFewInliers { found: inl.len(), needed });
        }
        let Some((r1, t1, h, chi2)) = gauss_newton(&inl, r, t) else {
            return Err(VoError::PoorGeometry { reason: "singular normal matrix".into() });
        };
        r = r1;
        t = t1;
        result = Some((inl.len(), h, chi2));
    }
    let Some((inliers, h, chi2)) = result else {
        return Err(VoError::TooFewInliers { found: 0, needed });
    };
    finish(&r, &t, &h, chi2, inliers, (3 * inliers).saturating_sub(6), cfg, "singular normal matrix")
}

/// The estimate at a solution `(r, t)`: its covariance the inverse of the normal matrix `h`,
/// inflated by the χ² per degree of freedom (`dof`) where the residuals say the measurement
/// covariances were optimistic, and checked against the σ limits of `cfg`; `singular` names the
/// failure when `h` has no inverse.
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish(
    r: &Rotation3<f64>,
    t: &Vector3<f64>,
    h: &Matrix6<f64>,
    chi2: f64,
    inliers: usize,
    dof: usize,
    cfg: &MotionConfig,
    singular: &str,
) -> Result<MotionEstimate, VoError> {
    let chi2_per_dof = chi2 / dof.max(1) as f64;
    let Some(cov) = h.try_inverse() else {
        return Err(VoError::PoorGeometry { reason: singular.into() });
    };
    let covariance = cov * chi2_per_dof.max(1.0);
    check_sigmas(&covariance, cfg)?;
    Ok(MotionEstimate {
        t_prev_next: Isometry3::from_parts(Translation3::from(*t), UnitQuaternion::from_rotation_matrix(r)),
        covariance,
        inliers,
        chi2_per_dof,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand_distr::{Distribution, StandardNormal};

    /// A point that did not move, with no disparity sensitivity.
    fn still(p: Vector3<f64>, c: Matrix3<f64>) -> PointPair {
        PointPair {
            prev: p,
            prev_cov: c,
            next: p,
            next_cov: c,
            prev_d_disparity: Vector3::zeros(),
            next_d_disparity: Vector3::zeros(),
            prev_right_uv: [0.0; 2],
            next_right_uv: [0.0; 2],
            pixels: None,
        }
    }

    fn cfg() -> MotionConfig {
        MotionConfig {
            ransac_iterations: 300,
            inlier_chi2: 16.27,
            min_inliers: 8,
            max_rotation_sigma_rad: 0.02,
            max_translation_sigma_m: 0.05,
            seed: 7,
        }
    }

    /// 80 points 1–4 m ahead, 1 cm noise, 30 % gross outliers: the motion is found within 4σ of
    /// its own covariance in every component, and the outliers are rejected.
    #[test]
    fn ransac_then_ml_recovers_a_motion_through_outliers_within_its_covariance() {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let truth = Isometry3::new(Vector3::new(0.7, 0.05, -0.02), Vector3::new(0.02, -0.03, 0.15));
        let sigma = 0.01;
        let cov = Matrix3::identity() * sigma * sigma;
        let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
        let mut pairs = Vec::new();
        for k in 0..80 {
            let next = Vector3::new(
                1.0 + 3.0 * (k as f64 * 0.37).fract(),
                -1.5 + 3.0 * (k as f64 * 0.61).fract(),
                0.8 + 0.3 * (k as f64 * 0.13).fract(),
            );
            let prev = truth * nalgebra::Point3::from(next);
            let mut pn = next + Vector3::new(g(), g(), g()) * sigma;
            let pp = prev.coords + Vector3::new(g(), g(), g()) * sigma;
            if k % 10 < 3 {
                pn += Vector3::new(0.3 * g(), 0.3 * g(), 0.3 * g());
            }
            pairs.push(PointPair { prev: pp, prev_cov: cov, next: pn, next_cov: cov, ..still(pp, cov) });
        }
        let m = estimate_motion(&pairs, &cfg()).unwrap();
        assert!(m.inliers >= 54 && m.inliers <= 60, "{}", m.inliers);
        let dt = m.t_prev_next.translation.vector - truth.translation.vector;
        let dr = (m.t_prev_next.rotation * truth.rotation.inverse()).scaled_axis();
        for k in 0..3 {
            assert!(dr[k].abs() < 4.0 * m.covariance[(k, k)].sqrt(), "rot {k}: {dr:?}");
            assert!(dt[k].abs() < 4.0 * m.covariance[(k + 3, k + 3)].sqrt(), "tr {k}: {dt:?}");
        }
    }

    #[test]
    fn collinear_points_or_too_few_fail_by_name() {
        let c = Matrix3::identity() * 1e-4;
        let line: Vec<PointPair> = (0..20)
            .map(|k| {
                let p = Vector3::new(1.0 + 0.1 * f64::from(k), 0.0, 1.0);
                still(p, c)
            })
            .collect();
        assert!(matches!(
            estimate_motion(&line, &cfg()),
            Err(VoError::TooFewInliers { .. } | VoError::PoorGeometry { .. })
        ));
        assert!(matches!(estimate_motion(&line[..5], &cfg()), Err(VoError::TooFewInliers { found: 5, needed: 8 })));
    }
}
