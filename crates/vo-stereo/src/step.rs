//! One VO step: features of the earlier pair, their stereo points, their prediction into the later
//! pair from the odometry motion, correlation search and affine tracking, stereo in the later
//! pair, and the robust motion.

use camera::{CameraModel, GrayImage};
use nalgebra::{Isometry3, Matrix2, Matrix3x6, Matrix6, Point2, Point3};

use crate::features::detect;
use crate::matching::{Template, lsm};
use crate::motion::{MotionEstimate, PointPair, estimate_motion};
use crate::stereo::{StereoPoint, match_and_triangulate};
use crate::{VoConfig, VoError};

/// A stereo pair with its camera models in the rover frame.
#[derive(Debug, Clone, Copy)]
pub struct StereoPair<'a> {
    /// Left image.
    pub left: &'a GrayImage,
    /// Right image.
    pub right: &'a GrayImage,
    /// Left model, rover frame.
    pub left_model: &'a CameraModel,
    /// Right model, rover frame.
    pub right_model: &'a CameraModel,
}

/// The predicted motion between two pairs (from the wheels and the IMU) with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionPrior {
    /// `t_prev_next`: the later rover frame in the earlier one.
    pub t_prev_next: Isometry3<f64>,
    /// Covariance `[δθ; δt]` (rad², m²), as [`MotionEstimate::covariance`].
    pub covariance: Matrix6<f64>,
}

/// What a step found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoStep {
    /// The motion and its covariance.
    pub motion: MotionEstimate,
    /// Features selected in the earlier left image.
    pub features: usize,
    /// Of them, matched in stereo and triangulated.
    pub stereo_points: usize,
    /// Of them, tracked into the later pair and triangulated there.
    pub tracked: usize,
}

/// The stereo points of a pair: features of the left image matched into the right one.
pub fn stereo_points(pair: &StereoPair<'_>, cfg: &VoConfig) -> (usize, Vec<StereoPoint>) {
    let features = detect(pair.left, &cfg.features);
    let points = features
        .iter()
        .filter_map(|f| {
            match_and_triangulate(pair.left, pair.right, pair.left_model, pair.right_model, &f.pixel, &cfg.stereo)
        })
        .collect();
    (features.len(), points)
}

/// Where the point `x_prev` (earlier rover frame) is expected in the later left image under
/// `prior`, with the 2×2 covariance of that prediction (motion and point), and the affine map of
/// the template from the earlier left image to the later one.
fn predict(
    point: &StereoPoint,
    prev_left: &CameraModel,
    next_left: &CameraModel,
    prior: &MotionPrior,
) -> Option<(Point2<f64>, Matrix2<f64>, Matrix2<f64>)> {
    let inv = prior.t_prev_next.inverse();
    let (r0, t0) = (prior.t_prev_next.rotation.to_rotation_matrix(), prior.t_prev_next.translation.vector);
    let x_next = (inv * Point3::from(point.position)).coords;
    let proj = next_left.project_with_jacobians(&x_next).ok()?;
    // X' = R₀ᵀ Exp(−δθ)(X − t₀ − δt): ∂X'/∂δθ = R₀ᵀ [X − t₀]ₓ, ∂X'/∂δt = −R₀ᵀ, ∂X'/∂X = R₀ᵀ.
    let rt = r0.matrix().transpose();
    let mut jm = Matrix3x6::zeros();
    jm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(rt * (point.position - t0).cross_matrix()));
    jm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt));
    let cov3 = jm * prior.covariance * jm.transpose() + rt * point.covariance * rt.transpose();
    let cov2 = proj.d_pixel_d_point * cov3 * proj.d_pixel_d_point.transpose();
    // The template's affine map: neighbouring pixels at the same range, moved and reprojected.
    let ray = prev_left.unproject(&point.left_px).ok()?;
    let range = (point.position - ray.origin).norm();
    let map = |du: f64, dv: f64| -> Option<Point2<f64>> {
        let r = prev_left.unproject(&(point.left_px + nalgebra::Vector2::new(du, dv))).ok()?;
        let x = inv * Point3::from(r.at(range));
        next_left.project(&x.coords).ok()
    };
    let s = 2.0;
    let (px, mx, py, my) = (map(s, 0.0)?, map(-s, 0.0)?, map(0.0, s)?, map(0.0, -s)?);
    let cx = (px - mx) / (2.0 * s);
    let cy = (py - my) / (2.0 * s);
    let a = Matrix2::new(cx.x, cy.x, cx.y, cy.y);
    Some((proj.pixel, cov2, a))
}

/// Correlation search for `template` (warped by `a`) in a square window of `radius` pixels around
/// `centre`; the best integer offset and its correlation.
fn window_search(
    template: &Template,
    image: &GrayImage,
    centre: &Point2<f64>,
    a: &Matrix2<f64>,
    radius: usize,
) -> Option<(Point2<f64>, f64)> {
    let r = radius as i64;
    let mut best: Option<(Point2<f64>, f64)> = None;
    // Resampling the warped template at every offset: the image is sampled on the warped grid
    // `p + A u`, so precompute the grid offsets.
    let half = template.half;
    let n = 2 * half + 1;
    let h = half as f64;
    let offsets: Vec<nalgebra::Vector2<f64>> =
        (0..n * n).map(|k| a * nalgebra::Vector2::new((k % n) as f64 - h, (k / n) as f64 - h)).collect();
    let (mt, st) = template.stats();
    if st <= 0.0 {
        return None;
    }
    let mut vals = vec![0.0; n * n];
    for dy in -r..=r {
        'x: for dx in -r..=r {
            let p = centre + nalgebra::Vector2::new(dx as f64, dy as f64);
            for (k, o) in offsets.iter().enumerate() {
                let Some(v) = image.sample_bilinear(p.x + o.x, p.y + o.y) else { continue 'x };
                vals[k] = v;
            }
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let (mut sxy, mut syy) = (0.0, 0.0);
            for (t, v) in template.values.iter().zip(&vals) {
                sxy += (t - mt) * (v - m);
                syy += (v - m) * (v - m);
            }
            if syy <= 0.0 {
                continue;
            }
            let score = sxy / ((n * n) as f64 * st * (syy / (n * n) as f64).sqrt());
            if best.is_none_or(|(_, s)| score > s) {
                best = Some((p, score));
            }
        }
    }
    best
}

/// One VO step from `prev` to `next` given the odometry `prior`.
///
/// # Errors
/// [`VoError::TooFewFeatures`] when too few stereo points exist in `prev` or too few are tracked;
/// [`VoError::TooFewInliers`] / [`VoError::PoorGeometry`] from the motion estimate;
/// [`VoError::InconsistentWithOdometry`] when the motion lies beyond the prior's
/// `max_prior_chi2`. Whatever the error, the caller falls back to the prior.
pub fn vo_step(
    prev: &StereoPair<'_>,
    next: &StereoPair<'_>,
    prior: &MotionPrior,
    cfg: &VoConfig,
) -> Result<VoStep, VoError> {
    let (features, points) = stereo_points(prev, cfg);
    let needed = cfg.motion.min_inliers.max(3);
    if points.len() < needed {
        return Err(VoError::TooFewFeatures { stage: "stereo", found: points.len(), needed });
    }
    let half = cfg.stereo.template_half_px;
    let pairs: Vec<PointPair> = points
        .iter()
        .filter_map(|p| {
            let (pred, cov2, a) = predict(p, prev.left_model, next.left_model, prior)?;
            let sigma = cov2.symmetric_eigenvalues().max().max(0.0).sqrt();
            let radius = ((cfg.search_sigmas * sigma).ceil() as usize + 1).min(cfg.max_search_px);
            let template = Template::sample(prev.left, &p.left_px, &Matrix2::identity(), half)?;
            let (start, score) = window_search(&template, next.left, &pred, &a, radius)?;
            if score < cfg.stereo.min_ncc {
                return None;
            }
            let m = lsm(&template, next.left, &start, &a, 3.0)?;
            if m.ncc < cfg.stereo.min_ncc {
                return None;
            }
            let q =
                match_and_triangulate(next.left, next.right, next.left_model, next.right_model, &m.pixel, &cfg.stereo)?;
            Some(PointPair { prev: p.position, prev_cov: p.covariance, next: q.position, next_cov: q.covariance })
        })
        .collect();
    if pairs.len() < needed {
        return Err(VoError::TooFewFeatures { stage: "tracking", found: pairs.len(), needed });
    }
    let motion = estimate_motion(&pairs, &cfg.motion)?;
    // Agreement with the odometry: the difference in the prior's tangent space, Mahalanobis² with
    // the summed covariances.
    let d_rot = (motion.t_prev_next.rotation * prior.t_prev_next.rotation.inverse()).scaled_axis();
    let d_tr = motion.t_prev_next.translation.vector - prior.t_prev_next.translation.vector;
    let d = nalgebra::Vector6::new(d_rot.x, d_rot.y, d_rot.z, d_tr.x, d_tr.y, d_tr.z);
    let chi2 =
        (motion.covariance + prior.covariance).try_inverse().map_or(f64::INFINITY, |w| (d.transpose() * w * d)[0]);
    if chi2.is_nan() || chi2 > cfg.max_prior_chi2 {
        return Err(VoError::InconsistentWithOdometry { chi2 });
    }
    Ok(VoStep { motion, features, stereo_points: points.len(), tracked: pairs.len() })
}
