//! One VO step: features of the earlier pair, their stereo points, their prediction into the later
//! pair from the odometry motion, correlation search and affine tracking, stereo in the later
//! pair, and the robust motion.

use camera::{CameraModel, GrayImage, Interpolation};
use nalgebra::{Isometry3, Matrix2, Matrix3x6, Matrix6, Point2, Point3};
use tiepoints::ncc::search as ncc_search;
use tiepoints::{Template, least_squares_match};

use crate::features::{FeatureConfig, detect};
use crate::motion::{MotionEstimate, PointPair, estimate_motion};
use crate::pyramid::{Pyramid, from_level, to_level};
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

/// The local surface a template is synthesized on: the plane through the stereo point, level in
/// the earlier rover frame (the ground) or facing the earlier left camera (a rock's face).
struct Surface<'a> {
    point: &'a StereoPoint,
    level_plane: bool,
}

/// The earlier left pixel seen at the later left image's level-0 pixel `x` through `surface`
/// under the motion `t_prev_next`: the later ray, moved into the earlier rover frame, cut by the
/// plane, projected into the earlier left model.
fn view_map(
    prev_left: &CameraModel,
    next_left: &CameraModel,
    t_prev_next: &Isometry3<f64>,
    surface: &Surface<'_>,
    normal: &nalgebra::Vector3<f64>,
    x: &Point2<f64>,
) -> Option<Point2<f64>> {
    let r = next_left.unproject(x).ok()?;
    let origin = t_prev_next * Point3::from(r.origin);
    let dir = t_prev_next.rotation * r.direction;
    let den = normal.dot(&dir);
    if den.abs() < 1e-6 {
        return None;
    }
    let s = normal.dot(&(surface.point.position - origin.coords)) / den;
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    prev_left.project(&(origin.coords + s * dir)).ok()
}

/// Least-squares matching of a view synthesized from the earlier left image (Li et al.'s affine
/// tracking, with the template resampled through the local surface instead of an affine
/// pre-warp): at the later pyramid level where the earlier image's pixels appear at about their
/// own size (the geometric mean of the predicted affine's scales), a `(2r + 1)²` patch of the
/// later geometry round the prediction `pred` is filled from the earlier left image through
/// [`view_map`], and matched into that level of the later image from the correlation peak
/// `start` under an affine correction. The perspective change across the template — which an
/// affine map drops, and which on near ground the step magnifies 4–8× along the rows — is then in
/// the template, and the later image is prefiltered to the earlier one's resolution. Returns the
/// match at level 0 (position and covariance scaled from the level).
#[allow(clippy::too_many_arguments)]
fn synthesized_match(
    prev: &StereoPair<'_>,
    next: &StereoPair<'_>,
    prior: &MotionPrior,
    surface: &Surface<'_>,
    pred: &Point2<f64>,
    start: &Point2<f64>,
    a: &Matrix2<f64>,
    pyr_next: &Pyramid,
    lsm_cfg: &tiepoints::LsmConfig,
) -> Option<tiepoints::LsmMatch> {
    let scale = a.determinant().abs().sqrt();
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let level = (scale.log2().round().max(0.0) as usize).min(pyr_next.len().saturating_sub(1));
    let normal = if surface.level_plane {
        nalgebra::Vector3::z()
    } else {
        let ray = prev.left_model.unproject(&surface.point.left_px).ok()?;
        ray.direction
    };
    let r = lsm_cfg.template_radius_px as isize;
    let margin = 2;
    let side = (2 * (r + margin) + 1) as usize;
    let c_l = to_level(pred, level);
    let mut data = Vec::with_capacity(side * side);
    for j in -(r + margin)..=(r + margin) {
        for i in -(r + margin)..=(r + margin) {
            let x0 = from_level(&Point2::new(c_l.x + i as f64, c_l.y + j as f64), level);
            let e = view_map(prev.left_model, next.left_model, &prior.t_prev_next, surface, &normal, &x0)?;
            data.push(prev.left.sample(e.x, e.y, Interpolation::Bicubic)? as f32);
        }
    }
    let template = GrayImage::from_vec(side, side, data).ok()?;
    let centre = Point2::new((r + margin) as f64, (r + margin) as f64);
    // The synthesized patch's centre is `pred` in the later image; the search found `start`.
    let start_l = to_level(start, level);
    let m =
        least_squares_match(&template, &centre, pyr_next.level(level), &start_l, &Matrix2::identity(), lsm_cfg).ok()?;
    let k = f64::from(1u32 << level);
    Some(tiepoints::LsmMatch {
        position: from_level(&m.position, level),
        covariance_px2: m.covariance_px2 * (k * k),
        sigma_px: m.sigma_px * k,
        ..m
    })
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
    // The later image's pyramid for matching synthesized views, down to templates' size.
    let pyr_synth = cfg.view_synthesis.then(|| Pyramid::new(next.left, 6, 4 * half + 8));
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
            .enumerate()
            .filter_map(|(k, a)| a.map(|a| (k, a)))
            .filter_map(|(k, a)| {
                coarse_to_fine(&pyr_prev, &pyr_next, &p.left_px, &pred, &cov2, &a, half, cfg)
                    .map(|(start, score)| (start, score, a, k == 1))
            })
            .max_by(|x, y| x.1.total_cmp(&y.1));
        let Some((start, score, a, level_plane)) = best else {
            st.off_image += 1;
            continue;
        };
        if score < cfg.stereo.min_ncc {
            st.weak_correlation += 1;
            continue;
        }
        let m = if let Some(pyr_synth) = &pyr_synth {
            let surface = Surface { point: p, level_plane };
            synthesized_match(prev, next, prior, &surface, &pred, &start, &a, pyr_synth, &lsm_cfg)
        } else {
            least_squares_match(prev.left, &p.left_px, next.left, &start, &a, &lsm_cfg).ok()
        };
        let Some(m) = m else {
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

/// The motion of a step from its tracked point pairs: Eq. 3's robust maximum-likelihood
/// estimate, refined in pixels where `cfg.refine_in_pixels` asks, and checked against the
/// odometry `prior`.
///
/// # Errors
/// [`VoError::TooFewInliers`] / [`VoError::PoorGeometry`] from the motion estimate;
/// [`VoError::InconsistentWithOdometry`] when the motion lies beyond the prior's
/// `max_prior_chi2`.
pub fn motion_from_pairs(
    pairs: &[PointPair],
    models: &StepModels<'_>,
    prior: &MotionPrior,
    cfg: &VoConfig,
) -> Result<MotionEstimate, VoError> {
    let motion = estimate_motion(pairs, &cfg.motion)?;
    let motion = if cfg.refine_in_pixels { refine_in_pixels(pairs, models, &motion, &cfg.motion)? } else { motion };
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
    Ok(motion)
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
    let models = StepModels { prev: [prev.left_model, prev.right_model], next: [next.left_model, next.right_model] };
    let motion = match motion_from_pairs(&pairs, &models, prior, cfg) {
        Ok(m) => m,
        Err(e) => return (Err(e), trace),
    };
    (Ok(VoStep { motion, features, stereo_points: points.len(), tracked: pairs.len(), pairs }), trace)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::test_rig::hazcams;
    use nalgebra::{Matrix3, Vector3};

    /// Grey value of a band-limited texture on the ground (rover-frame x, y in metres):
    /// 40 sinusoids of 12–40 cm wavelength in several directions (the earlier view's pixel is 4 cm
    /// long on the ground there).
    fn texture(x: f64, y: f64) -> f64 {
        let mut v = 0.5;
        for k in 0..40 {
            let k = f64::from(k);
            let wavelength = 0.12 + 0.007 * k;
            let a = k * 2.399;
            let f = std::f64::consts::TAU / wavelength;
            v += 0.02 * (f * (a.cos() * x + a.sin() * y) + 1.7 * k * k).sin();
        }
        v
    }

    /// The ground `z = 0.5` m (rover frame of the earlier pose, z down) seen by `model` on the
    /// rover at `t_prev_rover`; each pixel the mean of 4 × 4 rays over its area.
    fn render(model: &CameraModel, t_prev_rover: &Isometry3<f64>) -> GrayImage {
        GrayImage::from_fn(256, 256, |i, j| {
            let mut sum = 0.0;
            for a in 0..4 {
                for b in 0..4 {
                    let px =
                        Point2::new(i as f64 - 0.375 + 0.25 * f64::from(a), j as f64 - 0.375 + 0.25 * f64::from(b));
                    let r = model.unproject(&px).unwrap();
                    let o = t_prev_rover * Point3::from(r.origin);
                    let d = t_prev_rover.rotation * r.direction;
                    let s = (0.5 - o.z) / d.z;
                    let g = o.coords + s * d;
                    sum += if s > 0.0 { texture(g.x, g.y) } else { 0.0 };
                }
            }
            (sum / 16.0) as f32
        })
    }

    /// On near ground that a 0.75 m step forward magnifies 1.8–2.6× (geometric mean of the
    /// scales; more along the rows), least-squares matching of the view synthesized through the
    /// level plane finds the true later pixel of an earlier pixel within 0.1 px (later level-0
    /// pixels) from a start 0.6 px off, and on average within half the error of the earlier
    /// patch under the affine pre-warp (measured: 0.03–0.09 px against 0.14–0.43 px). What is
    /// left is the pyramid's box filter against the synthesis's bicubic resampling of the earlier
    /// pixels; the scene is an exact plane.
    #[test]
    fn a_synthesized_view_matches_magnified_near_ground_to_its_true_pixel() {
        let (l, r) = hazcams();
        let motion = Isometry3::translation(0.75, 0.0, 0.0);
        let id = Isometry3::identity();
        let (prev_l, prev_r) = (render(&l, &id), render(&r, &id));
        let (next_l, next_r) = (render(&l, &motion), render(&r, &motion));
        let prev = StereoPair { left: &prev_l, right: &prev_r, left_model: &l, right_model: &r };
        let next = StereoPair { left: &next_l, right: &next_r, left_model: &l, right_model: &r };
        let prior = MotionPrior { t_prev_next: motion, covariance: Matrix6::identity() * 1e-4 };
        let pyramid = Pyramid::new(next.left, 6, 24);
        let lsm = VoConfig::for_image_size(256).stereo.lsm();
        let (mut worst, mut sum, mut sum_affine, mut n): (f64, f64, f64, f64) = (0.0, 0.0, 0.0, 0.0);
        for (u, v) in
            [(100.0, 60.0), (140.0, 66.0), (128.0, 72.0), (90.0, 70.0), (160.0, 64.0), (120.0, 80.0), (150.0, 84.0)]
        {
            let left_px = Point2::new(u, v);
            let ray = l.unproject(&left_px).unwrap();
            let position = ray.origin + (0.5 - ray.origin.z) / ray.direction.z * ray.direction;
            let right_px = r.project(&position).unwrap();
            let point = StereoPoint {
                left_px,
                right_px,
                position,
                covariance: Matrix3::identity() * 1e-6,
                d_position_d_disparity: Vector3::zeros(),
                pixel_covariance: [Matrix2::identity() * 0.02; 2],
            };
            let (pred, _, affines) = predict(&point, &l, &l, &prior).unwrap();
            let a = affines[1].unwrap();
            let truth = l.project(&(motion.inverse() * Point3::from(position)).coords).unwrap();
            let start = truth + nalgebra::Vector2::new(0.4, -0.45);
            let surface = Surface { point: &point, level_plane: true };
            let m = synthesized_match(&prev, &next, &prior, &surface, &pred, &start, &a, &pyramid, &lsm).unwrap();
            let err = (m.position - truth).norm();
            let affine = least_squares_match(prev.left, &left_px, next.left, &start, &a, &lsm).unwrap();
            let err_affine = (affine.position - truth).norm();
            let scale = a.determinant().abs().sqrt();
            eprintln!(
                "({u}, {v}): magnification {scale:.2}, error {err:.4} px (σ {:.4}), affine pre-warp {err_affine:.4} px",
                m.sigma_px
            );
            assert!(scale > 1.5, "({u}, {v}) is not magnified: {scale}");
            worst = worst.max(err);
            sum += err;
            sum_affine += err_affine;
            n += 1.0;
        }
        assert!(worst < 0.1, "worst error {worst} px");
        assert!(
            sum < 0.5 * sum_affine,
            "mean error {} px against the affine pre-warp's {} px",
            sum / n,
            sum_affine / n
        );
    }
}
