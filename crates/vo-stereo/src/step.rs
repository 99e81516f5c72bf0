//! One VO step: features of the earlier pair, their stereo points, their prediction into the later
//! pair from the odometry motion, correlation search and affine tracking, stereo in the later
//! pair, and the robust motion.

use camera::{CameraModel, GrayImage, Interpolation};
use nalgebra::{Isometry3, Matrix2, Matrix3x6, Matrix6, Point2, Point3};
use tiepoints::ncc::search as ncc_search;
use tiepoints::{Template, least_squares_match};

use crate::features::{FeatureConfig, detect};
use crate::motion::{MotionEstimate, PointPair, estimate_motion};
use crate::pyramid::{Pyramid, to_level};
use crate::refine::{PairPixels, StepModels, refine_in_pixels};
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
#[derive(Debug, Clone, PartialEq)]
pub struct VoStep {
    /// The motion and its covariance.
    pub motion: MotionEstimate,
    /// Features selected in the earlier left image.
    pub features: usize,
    /// Of them, matched in stereo and triangulated.
    pub stereo_points: usize,
    /// Of them, tracked into the later pair and triangulated there.
    pub tracked: usize,
    /// The tracked points (all of them, inliers or not), for a later check of the stereo
    /// calibration ([`crate::calibration`]).
    pub pairs: Vec<PointPair>,
}

/// The stereo points of a pair: features of the left image matched into the right one.
///
/// # Errors
/// [`VoError::BadInput`] when the interest operator cannot run on the image.
pub fn stereo_points(pair: &StereoPair<'_>, cfg: &VoConfig) -> Result<(usize, Vec<StereoPoint>), VoError> {
    let features = detect(pair.left, &cfg.features)?;
    let points = features
        .iter()
        .filter_map(|f| {
            match_and_triangulate(pair.left, pair.right, pair.left_model, pair.right_model, &f.pixel, &cfg.stereo)
        })
        .collect();
    Ok((features.len(), points))
}

/// Whether `p` lies inside an image of `size` (width, height) with `margin_px` to spare.
fn inside(p: &Point2<f64>, size: (usize, usize), margin_px: f64) -> bool {
    let (w, h) = (size.0 as f64, size.1 as f64);
    p.x >= margin_px && p.y >= margin_px && p.x <= w - 1.0 - margin_px && p.y <= h - 1.0 - margin_px
}

/// The stereo points of the earlier pair worth tracking into the later one under `prior`:
/// features of the earlier left image at the dense `candidate_spacing_px`, taken strongest first,
/// matched in stereo, and kept when their prediction falls inside the later left image
/// (`later_size`) and no kept point lies within `min_spacing_px`, up to `max_features`. So the
/// features go where the two views overlap — after a long step forward the near ground in the
/// lower image leaves the view — at the spacing the image's size sets. Returns the candidates
/// examined and the points.
///
/// # Errors
/// [`VoError::BadInput`] when the interest operator cannot run on the image.
pub fn select_points(
    prev: &StereoPair<'_>,
    later_left_model: &CameraModel,
    later_size: (usize, usize),
    prior: &MotionPrior,
    cfg: &VoConfig,
) -> Result<(usize, Vec<StereoPoint>), VoError> {
    let dense =
        FeatureConfig { min_spacing_px: cfg.features.candidate_spacing_px, max_features: usize::MAX, ..cfg.features };
    let candidates = detect(prev.left, &dense)?;
    let margin = cfg.stereo.template_half_px as f64 + 1.0;
    let s2 = cfg.features.min_spacing_px.powi(2);
    let mut kept: Vec<StereoPoint> = Vec::new();
    let mut examined = 0;
    for f in &candidates {
        if kept.len() >= cfg.features.max_features {
            break;
        }
        if kept.iter().any(|k| (k.left_px - f.pixel).norm_squared() < s2) {
            continue;
        }
        examined += 1;
        let Some(p) =
            match_and_triangulate(prev.left, prev.right, prev.left_model, prev.right_model, &f.pixel, &cfg.stereo)
        else {
            continue;
        };
        let visible = predict(&p, prev.left_model, later_left_model, prior)
            .is_some_and(|(pred, _, _)| inside(&pred, later_size, margin));
        if visible {
            kept.push(p);
        }
    }
    Ok((examined, kept))
}

/// A predicted pixel, its 2×2 covariance (px²), and the template's affine maps under the two
/// surface hypotheses of [`predict`].
type Prediction = (Point2<f64>, Matrix2<f64>, [Option<Matrix2<f64>>; 2]);

/// Where the point `x_prev` (earlier rover frame) is expected in the later left image under
/// `prior`, with the 2×2 covariance of that prediction (motion and point), and the affine maps of
/// the template from the earlier left image to the later one under two surface hypotheses
/// (facing the camera; level in the rover frame, absent where its rays miss the plane).
fn predict(
    point: &StereoPoint,
    prev_left: &CameraModel,
    next_left: &CameraModel,
    prior: &MotionPrior,
) -> Option<Prediction> {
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
    // The template's affine map: neighbouring pixels of the earlier image on a local surface
    // through the point, moved by the prior and reprojected (central differences of ±2 px), for
    // two surfaces: facing the camera (a rock's face) and level in the rover frame (the ground,
    // seen foreshortened, whose foreshortening changes as the rover nears it).
    let ray = prev_left.unproject(&point.left_px).ok()?;
    let range = (point.position - ray.origin).norm();
    let n = nalgebra::Vector3::z();
    let affine = |on_plane: bool| -> Option<Matrix2<f64>> {
        let map = |du: f64, dv: f64| -> Option<Point2<f64>> {
            let r = prev_left.unproject(&(point.left_px + nalgebra::Vector2::new(du, dv))).ok()?;
            let s = if on_plane {
                let den = n.dot(&r.direction);
                let s = n.dot(&(point.position - r.origin)) / den;
                (den.abs() > 1e-6 && s > 0.0 && s < 4.0 * range).then_some(s)?
            } else {
                range
            };
            let x = inv * Point3::from(r.at(s));
            next_left.project(&x.coords).ok()
        };
        let s = 2.0;
        let (px, mx, py, my) = (map(s, 0.0)?, map(-s, 0.0)?, map(0.0, s)?, map(0.0, -s)?);
        let cx = (px - mx) / (2.0 * s);
        let cy = (py - my) / (2.0 * s);
        let a = Matrix2::new(cx.x, cy.x, cx.y, cy.y);
        let det = a.determinant();
        (det.is_finite() && det.abs() > 1e-3).then_some(a)
    };
    let fronto = affine(false)?;
    Some((proj.pixel, cov2, [Some(fronto), affine(true)]))
}

/// Coarse-to-fine correlation search for the earlier left image's point `p_prev` in the later
/// left image: the template is sampled from the earlier image through `A⁻¹` (so that it lies on
/// the later image's grid), searched at the pyramid level where the prediction's `k`-σ ellipse
/// (covariance `cov2`, level-0 px²) is at most `coarse_radius_px` across, over the integer pixels
/// inside that ellipse, then re-searched ±2 px at each finer level. Returns the level-0 peak
/// (parabola-refined) and its correlation; `None` where a template or window leaves the images.
#[allow(clippy::too_many_arguments)]
fn coarse_to_fine(
    prev: &Pyramid,
    next: &Pyramid,
    p_prev: &Point2<f64>,
    pred: &Point2<f64>,
    cov2: &Matrix2<f64>,
    a: &Matrix2<f64>,
    half: usize,
    cfg: &VoConfig,
) -> Option<(Point2<f64>, f64)> {
    let a_inv = a.try_inverse()?;
    let k = cfg.search_sigmas;
    let sigma0 = cov2.symmetric_eigenvalues().max().max(0.0).sqrt();
    let radius0 = (k * sigma0).min(cfg.max_search_px as f64);
    // The coarsest level needed: the window at most `coarse_radius_px` there.
    let mut level = 0;
    while level + 1 < next.len().min(prev.len()) && radius0 / f64::from(1u32 << level) > cfg.coarse_radius_px as f64 {
        level += 1;
    }
    let scale = f64::from(1u32 << level);
    let template_at =
        |l: usize| Template::sample(prev.level(l), &to_level(p_prev, l), half, &a_inv, Interpolation::Bilinear);
    // The ellipse at the level, widened by a pixel so that a tiny σ still searches ±1 px.
    let cov_l = cov2 / (scale * scale) + Matrix2::identity();
    let w_l = cov_l.try_inverse()?;
    let c = to_level(pred, level);
    let r = ((k * cov_l.symmetric_eigenvalues().max().sqrt()).ceil() as i64).min(cfg.max_search_px as i64);
    let img = next.level(level);
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (ci, cj) = (c.x.round() as i64, c.y.round() as i64);
    let mut cands = Vec::new();
    for j in (cj - r).max(0)..=(cj + r).min(h - 1) {
        for i in (ci - r).max(0)..=(ci + r).min(w - 1) {
            let d = nalgebra::Vector2::new(i as f64 - c.x, j as f64 - c.y);
            if (d.transpose() * w_l * d)[0] <= k * k + 2.0 {
                cands.push((i as usize, j as usize));
            }
        }
    }
    let template = template_at(level)?;
    let mut peak = ncc_search(&template, img, &cands, 2)?;
    for l in (0..level).rev() {
        let pl = Point2::new(2.0 * peak.position.x + 0.5, 2.0 * peak.position.y + 0.5);
        let img = next.level(l);
        let (w, h) = (img.width() as i64, img.height() as i64);
        let (ci, cj) = (pl.x.round() as i64, pl.y.round() as i64);
        let mut cands = Vec::new();
        for j in (cj - 2).max(0)..=(cj + 2).min(h - 1) {
            for i in (ci - 2).max(0)..=(ci + 2).min(w - 1) {
                cands.push((i as usize, j as usize));
            }
        }
        let template = template_at(l)?;
        peak = ncc_search(&template, img, &cands, 2)?;
    }
    Some((peak.position, peak.ncc))
}

/// Where the tracking of a step's stereo points lost them, by stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackStats {
    /// Points handed to the tracker.
    pub points: usize,
    /// Not predicted (behind the camera or off the model).
    pub not_predicted: usize,
    /// Predicted outside the later image (left the field of view).
    pub out_of_view: usize,
    /// Template or search window off an image, or the template flat.
    pub off_image: usize,
    /// Correlation peak below `min_ncc`.
    pub weak_correlation: usize,
    /// Least-squares matching failed or ended below `min_ncc`.
    pub lsm_failed: usize,
    /// Tracked, but not matched in the later pair's stereo.
    pub stereo_failed: usize,
    /// Tracked and triangulated in the later pair.
    pub tracked: usize,
}

/// Tracks `points` of the earlier pair into the later pair under `prior`: predicted position and
/// affine template map, correlation search over the predicted window, affine least-squares
/// matching, and stereo matching in the later pair.
pub fn track(
    points: &[StereoPoint],
    prev: &StereoPair<'_>,
    next: &StereoPair<'_>,
    prior: &MotionPrior,
    cfg: &VoConfig,
) -> (Vec<PointPair>, TrackStats) {
    let half = cfg.stereo.template_half_px;
    let mut st = TrackStats { points: points.len(), ..TrackStats::default() };
    let mut pairs = Vec::new();
    let min_side = cfg.pyramid_min_side_px.max(4 * half + 8);
    let pyr_prev = Pyramid::new(prev.left, cfg.pyramid_levels, min_side);
    let pyr_next = Pyramid::new(next.left, cfg.pyramid_levels, min_side);
    let lsm_cfg = cfg.stereo.lsm();
    for p in points {
        let Some((pred, cov2, affines)) = predict(p, prev.left_model, next.left_model, prior) else {
            st.not_predicted += 1;
            continue;
        };
        if !inside(&pred, (next.left.width(), next.left.height()), half as f64 + 1.0) {
            st.out_of_view += 1;
            continue;
        }
        let best = affines
            .iter()
            .flatten()
            .filter_map(|a| {
                coarse_to_fine(&pyr_prev, &pyr_next, &p.left_px, &pred, &cov2, a, half, cfg)
                    .map(|(start, score)| (start, score, *a))
            })
            .max_by(|x, y| x.1.total_cmp(&y.1));
        let Some((start, score, a)) = best else {
            st.off_image += 1;
            continue;
        };
        if score < cfg.stereo.min_ncc {
            st.weak_correlation += 1;
            continue;
        }
        let Ok(m) = least_squares_match(prev.left, &p.left_px, next.left, &start, &a, &lsm_cfg) else {
            st.lsm_failed += 1;
            continue;
        };
        let Some(q) =
            match_and_triangulate(next.left, next.right, next.left_model, next.right_model, &m.position, &cfg.stereo)
        else {
            st.stereo_failed += 1;
            continue;
        };
        st.tracked += 1;
        pairs.push(PointPair {
            prev: p.position,
            prev_cov: p.covariance,
            next: q.position,
            next_cov: q.covariance,
            prev_d_disparity: p.d_position_d_disparity,
            next_d_disparity: q.d_position_d_disparity,
            prev_right_uv: half_widths(&p.right_px, prev.right),
            next_right_uv: half_widths(&q.right_px, next.right),
            // The later left pixel is where the tracking put it: its own LSM error adds to the
            // floor.
            pixels: Some(PairPixels {
                prev: [p.left_px, p.right_px],
                prev_cov: p.pixel_covariance,
                next: [q.left_px, q.right_px],
                next_cov: [q.pixel_covariance[0] + m.covariance_px2, q.pixel_covariance[1]],
            }),
        });
    }
    (pairs, st)
}

/// `px` in half-widths from the centre of `image` (JPL pixels: the centre is at `(w − 1) / 2`),
/// as [`PointPair::prev_right_uv`] holds it.
pub fn half_widths(px: &Point2<f64>, image: &GrayImage) -> [f64; 2] {
    let half = 0.5 * image.width().max(1) as f64;
    let (cx, cy) = (0.5 * (image.width() as f64 - 1.0), 0.5 * (image.height() as f64 - 1.0));
    [(px.x - cx) / half, (px.y - cy) / half]
}

/// How far a step got, whether or not it gave a motion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepTrace {
    /// Features of the earlier left image examined (matched in stereo).
    pub features: usize,
    /// Of them, triangulated and predicted inside the later image.
    pub stereo_points: usize,
    /// The tracking's losses by stage (all zero when the step stopped before tracking).
    pub tracking: TrackStats,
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
    vo_step_traced(prev, next, prior, cfg).0
}

/// [`vo_step`] with its [`StepTrace`] (what survived each stage), for diagnostics and reports.
pub fn vo_step_traced(
    prev: &StereoPair<'_>,
    next: &StereoPair<'_>,
    prior: &MotionPrior,
    cfg: &VoConfig,
) -> (Result<VoStep, VoError>, StepTrace) {
    let size = (next.left.width(), next.left.height());
    let (features, points) = match select_points(prev, next.left_model, size, prior, cfg) {
        Ok(v) => v,
        Err(e) => return (Err(e), StepTrace::default()),
    };
    let mut trace = StepTrace { features, stereo_points: points.len(), tracking: TrackStats::default() };
    let needed = cfg.motion.min_inliers.max(3);
    if points.len() < needed {
        return (Err(VoError::TooFewFeatures { stage: "stereo", found: points.len(), needed }), trace);
    }
    let (pairs, stats) = track(&points, prev, next, prior, cfg);
    trace.tracking = stats;
    if pairs.len() < needed {
        return (Err(VoError::TooFewFeatures { stage: "tracking", found: pairs.len(), needed }), trace);
    }
    let motion = match estimate_motion(&pairs, &cfg.motion) {
        Ok(m) => m,
        Err(e) => return (Err(e), trace),
    };
    let motion = if cfg.refine_in_pixels {
        let models =
            StepModels { prev: [prev.left_model, prev.right_model], next: [next.left_model, next.right_model] };
        match refine_in_pixels(&pairs, &models, &motion, &cfg.motion) {
            Ok(m) => m,
            Err(e) => return (Err(e), trace),
        }
    } else {
        motion
    };
    // Agreement with the odometry: the difference in the prior's tangent space, Mahalanobis² with
    // the summed covariances.
    let d_rot = (motion.t_prev_next.rotation * prior.t_prev_next.rotation.inverse()).scaled_axis();
    let d_tr = motion.t_prev_next.translation.vector - prior.t_prev_next.translation.vector;
    let d = nalgebra::Vector6::new(d_rot.x, d_rot.y, d_rot.z, d_tr.x, d_tr.y, d_tr.z);
    let chi2 =
        (motion.covariance + prior.covariance).try_inverse().map_or(f64::INFINITY, |w| (d.transpose() * w * d)[0]);
    if chi2.is_nan() || chi2 > cfg.max_prior_chi2 {
        return (Err(VoError::InconsistentWithOdometry { chi2 }), trace);
    }
    (Ok(VoStep { motion, features, stereo_points: points.len(), tracked: pairs.len(), pairs }), trace)
}
