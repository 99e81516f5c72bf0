//! The tie-point network: intra-stereo (left/right of a pair), inter-stereo (overlapping images
//! of one panorama, taken from one place) and cross-site ties (images from different positions,
//! possibly looking in opposite directions), merged into tracks — one ground point seen in
//! several images — in the plain form the bundle adjustment reads.
//!
//! Intra- and inter-stereo pairs are matched along epipolar bands ([`match_epipolar`]). Cross-site
//! pairs use view synthesis: each intra-stereo point of A (triangulated from A's pair through the
//! predicted poses) is predicted in B, A's patch is warped by the Jacobian of the homography of the
//! horizontal plane through the point, searched in a window sized from the poses' uncertainty, and
//! the offsets are checked together by a robust affine fit before least-squares matching and the
//! left–right check (see `docs/notes/tiepoints.md`).

use camera::{CameraModel, GrayImage, ImageSize, Interpolation};
use nalgebra::{Isometry3, Matrix2, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::epipolar::{OrientationUncertainty, focal_px};
use crate::error::{Result, TiepointError};
use crate::grid::{GridConfig, select_grid};
use crate::interest::{ForstnerConfig, forstner};
use crate::matching::{MatchConfig, PairMatches, PointMatch, Rejection, RejectionCounts, SearchRegion, View};
use crate::matching::{match_epipolar, match_point};
use crate::ncc::{Template, search};

/// What kind of tie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TieKind {
    /// Left and right image of one stereo pair.
    IntraStereo,
    /// Overlapping images of one panorama, taken from one place.
    InterStereo,
    /// Images from different rover positions.
    CrossSite,
}

impl TieKind {
    /// The name used in reports (`intra_stereo`, `inter_stereo`, `cross_site`).
    pub fn name(self) -> &'static str {
        match self {
            Self::IntraStereo => "intra_stereo",
            Self::InterStereo => "inter_stereo",
            Self::CrossSite => "cross_site",
        }
    }
}

/// One image as the network sees it: pixels, its camera model in the rover frame, and the
/// predicted rover pose with its uncertainty (from the onboard estimate; never truth).
#[derive(Debug, Clone)]
pub struct NetworkImage<'a> {
    /// Image id (as in the dataset).
    pub id: String,
    /// The image.
    pub image: &'a GrayImage,
    /// Camera model in the rover frame.
    pub model_rover: CameraModel,
    /// Predicted pose of the rover in the S frame (or any one frame common to all images).
    pub t_s_rover: Isometry3<f64>,
    /// 1-σ uncertainty of that pose (per axis).
    pub pose_sigma: OrientationUncertainty,
    /// Index of the other image of its stereo pair, if any.
    pub stereo_partner: Option<usize>,
}

impl NetworkImage<'_> {
    /// Its camera model in the S frame.
    pub fn model_s(&self) -> CameraModel {
        self.model_rover.transformed(&self.t_s_rover)
    }

    fn size(&self) -> ImageSize {
        ImageSize::new(self.image.width(), self.image.height())
    }
}

/// A pair of images to tie.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImagePair {
    /// Index of the first image.
    pub a: usize,
    /// Index of the second image.
    pub b: usize,
    /// Kind of tie.
    pub kind: TieKind,
}

/// Settings of pair planning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanConfig {
    /// Images whose predicted rover positions are closer than this were taken from one place, m.
    pub same_place_m: f64,
    /// Smallest fraction of A's ground (sampled on an 8 × 8 grid of pixels) seen by B.
    pub min_overlap: f64,
    /// Ground farther than this from either camera does not count as overlap, metres.
    pub max_range_m: f64,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self { same_place_m: 0.05, min_overlap: 0.08, max_range_m: 25.0 }
    }
}

/// The pairs to tie: every stereo pair (intra), and between the first images of two stereo pairs
/// (or two single images) the overlapping ones — inter-stereo from one place, cross-site between
/// places. Overlap is judged on the rover-frame ground plane `z = 0` through the predicted poses.
pub fn plan_pairs(images: &[NetworkImage<'_>], config: &PlanConfig) -> Vec<ImagePair> {
    let mut out = Vec::new();
    let firsts: Vec<usize> =
        (0..images.len()).filter(|&i| images[i].stereo_partner.is_none_or(|p| p > i || p >= images.len())).collect();
    for &i in &firsts {
        if let Some(p) = images[i].stereo_partner.filter(|&p| p < images.len()) {
            out.push(ImagePair { a: i, b: p, kind: TieKind::IntraStereo });
        }
    }
    let models: Vec<CameraModel> = images.iter().map(NetworkImage::model_s).collect();
    for (x, &i) in firsts.iter().enumerate() {
        for &j in &firsts[x + 1..] {
            let apart = (images[i].t_s_rover.translation.vector - images[j].t_s_rover.translation.vector).norm();
            let kind = if apart < config.same_place_m { TieKind::InterStereo } else { TieKind::CrossSite };
            let overlap = ground_overlap(&images[i], &models[i], &images[j], &models[j], config)
                .max(ground_overlap(&images[j], &models[j], &images[i], &models[i], config));
            if overlap >= config.min_overlap {
                out.push(ImagePair { a: i, b: j, kind });
            }
        }
    }
    out
}

/// Fraction of an 8 × 8 grid of A's pixels whose ground point (rover-frame plane z = 0 under A)
/// lies within range of both cameras and projects inside B.
fn ground_overlap(
    a: &NetworkImage<'_>,
    model_a: &CameraModel,
    b: &NetworkImage<'_>,
    model_b: &CameraModel,
    config: &PlanConfig,
) -> f64 {
    let (w, h) = (a.image.width() as f64, a.image.height() as f64);
    let mut seen = 0;
    for gy in 0..8 {
        for gx in 0..8 {
            let px = Point2::new((f64::from(gx) + 0.5) / 8.0 * w, (f64::from(gy) + 0.5) / 8.0 * h);
            let Some(x) = ground_point(model_a, &a.t_s_rover, &px) else { continue };
            if (x - model_a.centre()).norm() > config.max_range_m || (x - model_b.centre()).norm() > config.max_range_m
            {
                continue;
            }
            if model_b.project(&x).is_ok_and(|q| b.size().contains(&q)) {
                seen += 1;
            }
        }
    }
    f64::from(seen) / 64.0
}

/// Where the ray of `px` (S-frame model) meets the rover-frame ground plane `z = 0` of the pose.
fn ground_point(model_s: &CameraModel, t_s_rover: &Isometry3<f64>, px: &Point2<f64>) -> Option<Vector3<f64>> {
    let ray = model_s.unproject(px).ok()?;
    let n = t_s_rover.rotation * Vector3::z();
    let o = t_s_rover.translation.vector;
    let denom = n.dot(&ray.direction);
    if denom.abs() < 1e-9 {
        return None;
    }
    let t = n.dot(&(o - ray.origin)) / denom;
    (t > 0.0).then(|| ray.at(t))
}

/// Settings of cross-site matching.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrossSiteConfig {
    /// Half-size of the first, wide search window, in σ of the predicted displacement.
    pub window_sigmas: f64,
    /// The wide window is at least this, pixels.
    pub min_window_px: f64,
    /// ... and at most this, pixels.
    pub max_window_px: f64,
    /// Smallest correlation of the wide search.
    pub min_ncc: f64,
    /// Inlier tolerance of the robust affine fit of predicted → found positions, pixels.
    pub consistency_px: f64,
    /// Fewest consistent points for a pair to be tied.
    pub min_consistent: usize,
    /// RANSAC trials of the affine fit.
    pub ransac_trials: usize,
    /// Seeds are used only where both singular values of the predicted local map A → B lie in
    /// `[1/s, s]` (comparable resolution).
    pub max_scale_ratio: f64,
}

impl Default for CrossSiteConfig {
    fn default() -> Self {
        Self {
            window_sigmas: 3.0,
            min_window_px: 6.0,
            max_window_px: 80.0,
            min_ncc: 0.7,
            consistency_px: 3.0,
            min_consistent: 5,
            ransac_trials: 300,
            max_scale_ratio: 1.8,
        }
    }
}

/// Everything the network builder needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct NetworkConfig {
    /// Interest operator.
    pub forstner: ForstnerConfig,
    /// Grid selection.
    pub grid: GridConfig,
    /// Matching within a stereo pair (its uncertainty is the stereo calibration's).
    pub intra: MatchConfig,
    /// Matching between images of one panorama (uncertainty: mast pointing).
    pub inter: MatchConfig,
    /// Cross-site matching (LSM and left–right settings from `intra`).
    pub cross_site: CrossSiteConfig,
}

/// One observation of a network point, for the bundle adjustment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Image id.
    pub image: String,
    /// Point (track) id.
    pub point: usize,
    /// Sample, pixels (JPL convention).
    pub sample: f64,
    /// Line, pixels.
    pub line: f64,
    /// 1-σ precision, pixels (isotropic).
    pub sigma_px: f64,
}

/// One accepted tie between two images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tie {
    /// Kind.
    pub kind: TieKind,
    /// First image id.
    pub image_a: String,
    /// Second image id.
    pub image_b: String,
    /// Pixel in the first image.
    pub pixel_a: [f64; 2],
    /// Pixel in the second image.
    pub pixel_b: [f64; 2],
    /// LSM precision of `pixel_b` relative to `pixel_a`, pixels.
    pub sigma_px: f64,
    /// Track id, when the tie is part of a consistent track.
    pub point: Option<usize>,
}

/// What matching gave for one pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairReport {
    /// First image id.
    pub image_a: String,
    /// Second image id.
    pub image_b: String,
    /// Kind.
    pub kind: TieKind,
    /// Points of A tried.
    pub candidates: usize,
    /// Accepted matches.
    pub matches: usize,
    /// Rejections by reason.
    pub rejected: RejectionCounts,
    /// Median estimated precision of the matches, pixels.
    pub sigma_px_median: Option<f64>,
}

/// The tie-point network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Network {
    /// Observations of the tracks (each track has ≥ 2, in distinct images).
    pub observations: Vec<Observation>,
    /// Number of tracks (point ids run `0..points`).
    pub points: usize,
    /// Every accepted tie, with its track.
    pub ties: Vec<Tie>,
    /// Per pair.
    pub pairs: Vec<PairReport>,
}

/// Builds the network of `images` over `pairs` (see the module docs).
pub fn build_network(images: &[NetworkImage<'_>], pairs: &[ImagePair], config: &NetworkConfig) -> Result<Network> {
    for p in pairs {
        for i in [p.a, p.b] {
            if i >= images.len() {
                return Err(TiepointError::UnknownImage { index: i, count: images.len() });
            }
        }
    }
    for im in images {
        let finite = im.t_s_rover.translation.vector.iter().all(|v| v.is_finite())
            && im.t_s_rover.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(TiepointError::NonFinite { image: im.id.clone(), what: "t_s_rover" });
        }
    }
    let models: Vec<CameraModel> = images.iter().map(NetworkImage::model_s).collect();
    // Interest points of every image that is the first of some pair.
    let mut features: Vec<Option<Vec<Point2<f64>>>> = vec![None; images.len()];
    for p in pairs {
        if features[p.a].is_none() {
            let pts = forstner(images[p.a].image, &config.forstner)?;
            let picked = select_grid(images[p.a].image, &pts, &config.grid)?;
            features[p.a] = Some(picked.into_iter().map(|q| q.position).collect());
        }
    }
    let mut ties: Vec<(usize, usize, PointMatch, TieKind)> = Vec::new();
    let mut reports = Vec::new();
    // Intra-stereo and inter-stereo first: cross-site prediction uses the intra-stereo points.
    let mut stereo_points: Vec<Vec<(Point2<f64>, Vector3<f64>)>> = vec![Vec::new(); images.len()];
    let mut order: Vec<&ImagePair> = pairs.iter().collect();
    order.sort_by_key(|p| p.kind);
    for pair in order {
        let (a, b) = (&images[pair.a], &images[pair.b]);
        let va = View { image: a.image, model: &models[pair.a] };
        let vb = View { image: b.image, model: &models[pair.b] };
        let pts = features[pair.a].as_deref().unwrap_or(&[]);
        let result = match pair.kind {
            TieKind::IntraStereo => {
                let r = match_epipolar(&va, &vb, pts, &config.intra);
                for m in &r.matches {
                    if let Some(x) = triangulate(&models[pair.a], &m.pixel_a, &models[pair.b], &m.pixel_b) {
                        stereo_points[pair.a].push((m.pixel_a, x));
                    }
                }
                r
            }
            TieKind::InterStereo => match_epipolar(&va, &vb, pts, &config.inter),
            TieKind::CrossSite => {
                let seeds: Vec<(Point2<f64>, Vector3<f64>)> = if stereo_points[pair.a].is_empty() {
                    pts.iter().filter_map(|p| Some((*p, ground_point(&models[pair.a], &a.t_s_rover, p)?))).collect()
                } else {
                    stereo_points[pair.a].clone()
                };
                let rel = OrientationUncertainty {
                    position_sigma_m: a.pose_sigma.position_sigma_m.hypot(b.pose_sigma.position_sigma_m),
                    attitude_sigma_rad: a.pose_sigma.attitude_sigma_rad.hypot(b.pose_sigma.attitude_sigma_rad),
                };
                match_cross_site(&va, &vb, &seeds, &rel, &config.intra, &config.cross_site)
            }
        };
        reports.push(PairReport {
            image_a: a.id.clone(),
            image_b: b.id.clone(),
            kind: pair.kind,
            candidates: result.candidates,
            matches: result.matches.len(),
            rejected: result.rejected,
            sigma_px_median: result.median_sigma_px(),
        });
        ties.extend(result.matches.into_iter().map(|m| (pair.a, pair.b, m, pair.kind)));
    }
    Ok(assemble(images, ties, reports))
}

/// Midpoint triangulation of two rays; `None` for rays behind a camera or near-parallel.
pub fn triangulate(
    model_a: &CameraModel,
    pa: &Point2<f64>,
    model_b: &CameraModel,
    pb: &Point2<f64>,
) -> Option<Vector3<f64>> {
    let (ra, rb) = (model_a.unproject(pa).ok()?, model_b.unproject(pb).ok()?);
    let (d1, d2) = (ra.direction, rb.direction);
    let w = ra.origin - rb.origin;
    let (a, b, c) = (d1.dot(&d1), d1.dot(&d2), d2.dot(&d2));
    let (d, e) = (d1.dot(&w), d2.dot(&w));
    let den = a * c - b * b;
    if den < 1e-12 {
        return None;
    }
    let t1 = (b * e - c * d) / den;
    let t2 = (a * e - b * d) / den;
    (t1 > 0.0 && t2 > 0.0).then(|| 0.5 * (ra.at(t1) + rb.at(t2)))
}

/// The local affine map A → B at `p` induced by the horizontal (S-frame) plane through `x`:
/// the Jacobian of `p ↦ π_B(ray_A(p) ∩ plane)` by central differences of ±1 px.
fn plane_affine(
    model_a: &CameraModel,
    model_b: &CameraModel,
    p: &Point2<f64>,
    x: &Vector3<f64>,
) -> Option<Matrix2<f64>> {
    let through = |q: Point2<f64>| -> Option<Point2<f64>> {
        let ray = model_a.unproject(&q).ok()?;
        if ray.direction.z.abs() < 1e-9 {
            return None;
        }
        let t = (x.z - ray.origin.z) / ray.direction.z;
        if t <= 0.0 {
            return None;
        }
        model_b.project(&ray.at(t)).ok()
    };
    let dx = through(Point2::new(p.x + 1.0, p.y))? - through(Point2::new(p.x - 1.0, p.y))?;
    let dy = through(Point2::new(p.x, p.y + 1.0))? - through(Point2::new(p.x, p.y - 1.0))?;
    let m = Matrix2::from_columns(&[dx / 2.0, dy / 2.0]);
    let s = m.determinant().abs().sqrt();
    (s.is_finite() && s > 0.2 && s < 5.0).then_some(m)
}

/// Least-squares affine fit `found ≈ M · predicted + t` of point pairs (≥ 3).
fn fit_affine(pairs: &[(Point2<f64>, Point2<f64>)]) -> Option<(Matrix2<f64>, nalgebra::Vector2<f64>)> {
    if pairs.len() < 3 {
        return None;
    }
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Matrix3x2::<f64>::zeros();
    for (p, q) in pairs {
        let row = Vector3::new(p.x, p.y, 1.0);
        ata += row * row.transpose();
        atb += row * nalgebra::RowVector2::new(q.x, q.y);
    }
    let sol = ata.try_inverse()? * atb;
    let m = Matrix2::new(sol[(0, 0)], sol[(1, 0)], sol[(0, 1)], sol[(1, 1)]);
    let t = nalgebra::Vector2::new(sol[(2, 0)], sol[(2, 1)]);
    Some((m, t))
}

/// Cross-site matching of `seeds` (pixel of A, its 3-D point in the common frame) in B.
pub fn match_cross_site(
    a: &View<'_>,
    b: &View<'_>,
    seeds: &[(Point2<f64>, Vector3<f64>)],
    relative: &OrientationUncertainty,
    matching: &MatchConfig,
    config: &CrossSiteConfig,
) -> PairMatches {
    let mut out = PairMatches { candidates: seeds.len(), ..PairMatches::default() };
    let size_b = ImageSize::new(b.image.width(), b.image.height());
    let Some(f) = focal_px(b.model) else {
        out.rejected.no_search_region = seeds.len();
        return out;
    };
    let r = matching.ncc_radius_px;
    // Stage 1: predict, warp, search a wide window.
    struct Seed {
        p: Point2<f64>,
        predicted: Point2<f64>,
        affine: Matrix2<f64>,
        found: Option<Point2<f64>>,
    }
    let mut prepared: Vec<Option<Seed>> = Vec::with_capacity(seeds.len());
    for (p, x) in seeds {
        let predicted = b.model.project(x).ok().filter(|q| size_b.contains(q));
        // Only where B sees the ground at a resolution comparable to A's (both singular values of
        // the local map within [1/s, s]): elsewhere a template cannot be compared.
        let affine = plane_affine(a.model, b.model, p, x).filter(|m| {
            let sv = m.svd(false, false).singular_values;
            let (lo, hi) = (sv.min(), sv.max());
            lo >= 1.0 / config.max_scale_ratio && hi <= config.max_scale_ratio
        });
        let (Some(predicted), Some(affine)) = (predicted, affine) else {
            prepared.push(None);
            continue;
        };
        let range = (x - b.model.centre()).norm();
        let half =
            (config.window_sigmas * relative.sigma_px(f, range)).clamp(config.min_window_px, config.max_window_px);
        let found = affine
            .try_inverse()
            .and_then(|m| Template::sample(a.image, p, r, &m, Interpolation::Bilinear))
            .and_then(|t| {
                let pixels = SearchRegion::Window { centre: predicted, half_size_px: half }.pixels(size_b, r);
                search(&t, b.image, &pixels, matching.exclusion_px)
            });
        let found = found
            .filter(|pk| pk.ncc >= config.min_ncc && pk.second_ncc <= pk.ncc - matching.min_ncc_margin)
            .map(|pk| pk.position);
        prepared.push(Some(Seed { p: *p, predicted, affine, found }));
    }
    // Stage 2: a robust affine correction of the predictions (deterministic RANSAC over triples).
    let hits: Vec<(Point2<f64>, Point2<f64>)> =
        prepared.iter().flatten().filter_map(|s| s.found.map(|q| (s.predicted, q))).collect();
    let inliers_of = |m: &Matrix2<f64>, t: &nalgebra::Vector2<f64>| -> Vec<(Point2<f64>, Point2<f64>)> {
        hits.iter().filter(|(p, q)| (m * p.coords + t - q.coords).norm() <= config.consistency_px).copied().collect()
    };
    let mut best: Option<(Matrix2<f64>, nalgebra::Vector2<f64>, usize)> = None;
    let n = hits.len();
    if n >= config.min_consistent.max(3) {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |k: usize| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % k as u64) as usize
        };
        for _ in 0..config.ransac_trials {
            let (i, j, k) = (next(n), next(n), next(n));
            if i == j || j == k || i == k {
                continue;
            }
            let Some((m, t)) = fit_affine(&[hits[i], hits[j], hits[k]]) else { continue };
            let count = inliers_of(&m, &t).len();
            if best.is_none_or(|b| count > b.2) {
                best = Some((m, t, count));
            }
        }
        // A pure translation, from each hit, for degenerate layouts (points nearly collinear).
        for &(p, q) in &hits {
            let (m, t) = (Matrix2::identity(), q.coords - p.coords);
            let count = inliers_of(&m, &t).len();
            if best.is_none_or(|b| count > b.2) {
                best = Some((m, t, count));
            }
        }
    }
    let correction = best.filter(|b| b.2 >= config.min_consistent).and_then(|(m, t, _)| {
        let inl = inliers_of(&m, &t);
        fit_affine(&inl).filter(|_| inl.len() >= 6).or(Some((m, t)))
    });
    let Some((m_corr, t_corr)) = correction else {
        // No consistent set: nothing is accepted (a wrong tie across sites is worse than none).
        for s in &prepared {
            out.rejected.add(if s.is_some() { Rejection::LowCorrelation } else { Rejection::NoSearchRegion });
        }
        return out;
    };
    // Stage 3: every seed again, in a small window round the corrected prediction; LSM; left–right.
    let small = config.consistency_px + 2.0;
    for (index_a, s) in prepared.iter().enumerate() {
        let Some(s) = s else {
            out.rejected.add(Rejection::NoSearchRegion);
            continue;
        };
        let centre = Point2::from(m_corr * s.predicted.coords + t_corr);
        let region = SearchRegion::Window { centre, half_size_px: small };
        let result = match_point(a.image, &s.p, b.image, &region, &s.affine, matching).and_then(|(peak, lsm)| {
            let inv = lsm.affine.try_inverse().ok_or(Rejection::LeftRight)?;
            let back_region =
                SearchRegion::Window { centre: s.p, half_size_px: matching.left_right_tolerance_px + 2.0 };
            let (_, back) = match_point(b.image, &lsm.position, a.image, &back_region, &inv, matching)
                .map_err(|_| Rejection::LeftRight)?;
            if (back.position - s.p).norm() > matching.left_right_tolerance_px {
                return Err(Rejection::LeftRight);
            }
            Ok((peak, lsm))
        });
        match result {
            Ok((peak, lsm)) => out.matches.push(PointMatch {
                index_a,
                pixel_a: s.p,
                pixel_b: lsm.position,
                sigma_px: lsm.sigma_px,
                ncc: peak.ncc,
                lsm_ncc: lsm.ncc,
                affine: lsm.affine,
            }),
            Err(r) => out.rejected.add(r),
        }
    }
    out
}

/// Merges the ties into tracks: observations of one image within `MERGE_PX` are one node; a
/// track holding two distinct nodes of one image is inconsistent and dropped.
fn assemble(
    images: &[NetworkImage<'_>],
    ties: Vec<(usize, usize, PointMatch, TieKind)>,
    pairs: Vec<PairReport>,
) -> Network {
    const MERGE_PX: f64 = 0.75;
    // Nodes: (image, pixel, best sigma).
    let mut nodes: Vec<(usize, Point2<f64>, f64)> = Vec::new();
    let node_of = |image: usize, p: Point2<f64>, sigma: f64, nodes: &mut Vec<(usize, Point2<f64>, f64)>| {
        if let Some(k) = nodes.iter().position(|(i, q, _)| *i == image && (q - p).norm() <= MERGE_PX) {
            nodes[k].2 = nodes[k].2.min(sigma);
            k
        } else {
            nodes.push((image, p, sigma));
            nodes.len() - 1
        }
    };
    let mut edges = Vec::with_capacity(ties.len());
    for (a, b, m, _) in &ties {
        // The LSM σ is of B relative to A; each end carries half its variance.
        let s = m.sigma_px / std::f64::consts::SQRT_2;
        let na = node_of(*a, m.pixel_a, s, &mut nodes);
        let nb = node_of(*b, m.pixel_b, s, &mut nodes);
        edges.push((na, nb));
    }
    let mut parent: Vec<usize> = (0..nodes.len()).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for &(x, y) in &edges {
        let (rx, ry) = (find(&mut parent, x), find(&mut parent, y));
        if rx != ry {
            parent[rx] = ry;
        }
    }
    let roots: Vec<usize> = (0..nodes.len()).map(|k| find(&mut parent, k)).collect();
    let mut members: std::collections::BTreeMap<usize, Vec<usize>> = std::collections::BTreeMap::new();
    for (k, r) in roots.iter().enumerate() {
        members.entry(*r).or_default().push(k);
    }
    let mut point_of_root = std::collections::BTreeMap::new();
    let mut observations = Vec::new();
    for (root, ks) in &members {
        let mut imgs: Vec<usize> = ks.iter().map(|&k| nodes[k].0).collect();
        imgs.sort_unstable();
        let distinct = imgs.windows(2).all(|w| w[0] != w[1]);
        if ks.len() < 2 || !distinct {
            continue;
        }
        let id = point_of_root.len();
        point_of_root.insert(*root, id);
        for &k in ks {
            let (i, p, s) = nodes[k];
            observations.push(Observation {
                image: images[i].id.clone(),
                point: id,
                sample: p.x,
                line: p.y,
                sigma_px: s,
            });
        }
    }
    let ties = ties
        .into_iter()
        .zip(&edges)
        .map(|((a, b, m, kind), (na, _))| Tie {
            kind,
            image_a: images[a].id.clone(),
            image_b: images[b].id.clone(),
            pixel_a: [m.pixel_a.x, m.pixel_a.y],
            pixel_b: [m.pixel_b.x, m.pixel_b.y],
            sigma_px: m.sigma_px,
            point: point_of_root.get(&roots[*na]).copied(),
        })
        .collect();
    Network { observations, points: point_of_root.len(), ties, pairs }
}
