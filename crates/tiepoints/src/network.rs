//! The tie-point network: intra-stereo (left/right of a pair), inter-stereo (overlapping images
//! of one panorama, taken from one place) and cross-site ties (images from different positions,
//! possibly looking in opposite directions), merged into tracks — one ground point seen in
//! several images — in the plain form the bundle adjustment reads.
//!
//! Intra- and inter-stereo pairs are matched along epipolar bands ([`match_epipolar`]). Cross-site
//! pairs are grouped by the two places they join and matched by view synthesis with one relative
//! pose per pair of places ([`crate::xsite`]): each intra-stereo point of A (triangulated from A's
//! pair through the predicted poses) is predicted in B, A's patch is warped by the local map of the
//! horizontal plane through the point, searched (at a coarse level when the poses' σ is large)
//! for a few peaks, and the peaks are explained by one 4-DOF correction of B's place before
//! full-resolution least-squares matching, the left–right check and a final pose check (see
//! `docs/notes/tiepoints.md`).

use camera::{CameraModel, GrayImage, ImageSize};
use nalgebra::{Isometry3, Point2, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::epipolar::OrientationUncertainty;
use crate::error::{Result, TiepointError};
use crate::grid::{GridConfig, select_grid};
use crate::interest::{ForstnerConfig, forstner};
use crate::matching::{MatchConfig, PairMatches, PointMatch, RejectionCounts, View, match_epipolar};
use crate::pyramid::Pyramid;
use crate::xsite::{
    PlacePairConfig, PlacePairImage, PoseConsistencyConfig, Seed, XSITE_MIN_LEVEL_PX, comparable, match_place_pair,
    plane_affine,
};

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
    plan_pairs_with_roles(images, &[], config)
}

/// How an image takes part in pair planning ([`plan_pairs_with_roles`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ImageRole {
    /// A panorama or site-link image: paired with every overlapping image.
    Station,
    /// An image along a drive (a visual-odometry Hazcam pair): paired with the next traverse
    /// place in the list's (time) order and with the overlapping station images, so that the
    /// chain of traverse places bridges the sites without pairing every image of a drive.
    Traverse,
}

/// [`plan_pairs`] with a role per image (`roles[i]` of `images[i]`; missing roles are
/// [`ImageRole::Station`]). Images are expected in time order.
pub fn plan_pairs_with_roles(images: &[NetworkImage<'_>], roles: &[ImageRole], config: &PlanConfig) -> Vec<ImagePair> {
    let role = |i: usize| roles.get(i).copied().unwrap_or(ImageRole::Station);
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
        // The next traverse image after i that is not at i's place.
        let next_traverse = firsts[x + 1..].iter().copied().find(|&j| {
            role(j) == ImageRole::Traverse
                && (images[i].t_s_rover.translation.vector - images[j].t_s_rover.translation.vector).norm()
                    >= config.same_place_m
        });
        for &j in &firsts[x + 1..] {
            let both_traverse = role(i) == ImageRole::Traverse && role(j) == ImageRole::Traverse;
            if both_traverse && Some(j) != next_traverse {
                continue;
            }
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

/// Settings of cross-site matching (see [`crate::xsite`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CrossSiteConfig {
    /// Half-size of the wide search window, in σ of the predicted displacement.
    pub window_sigmas: f64,
    /// The wide window is at least this, pixels.
    pub min_window_px: f64,
    /// ... and at most this, pixels.
    pub max_window_px: f64,
    /// Fewest consistent ties for a pair of places to be tied.
    pub min_consistent: usize,
    /// Seeds are used only where both singular values of the predicted local map A → B lie in
    /// `[1/s, s]` (comparable resolution).
    pub max_scale_ratio: f64,
    /// Half-size of the correlation template across sites, pixels.
    pub ncc_radius_px: usize,
    /// Grid cells per axis of the seed selection.
    pub seed_cells: usize,
    /// Seeds per cell.
    pub seeds_per_cell: usize,
    /// Images whose predicted rover positions are closer than this are one place, metres.
    pub same_place_m: f64,
    /// The relative position σ of two places is at most this share of the distance between
    /// them (plus `drift_floor_m`): onboard drift grows with the drive, and two places close in
    /// the drive are not off by the sum of their absolute σ.
    pub drift_fraction: f64,
    /// See `drift_fraction`, metres.
    pub drift_floor_m: f64,
    /// The coarse search and the pose consistency.
    #[serde(default)]
    pub consistency: PoseConsistencyConfig,
}

impl Default for CrossSiteConfig {
    fn default() -> Self {
        Self {
            window_sigmas: 3.0,
            min_window_px: 6.0,
            max_window_px: 100.0,
            min_consistent: 6,
            max_scale_ratio: 3.0,
            ncc_radius_px: 7,
            seed_cells: 8,
            seeds_per_cell: 2,
            same_place_m: 0.05,
            drift_fraction: 0.1,
            drift_floor_m: 0.05,
            consistency: PoseConsistencyConfig::default(),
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

/// A match found on a pair of images: (image a, image b, the match, its kind).
type PairTie = (usize, usize, PointMatch, TieKind);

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
    // Interest points of every image that is the first of some pair, the images in parallel.
    let mut firsts: Vec<usize> = pairs.iter().map(|p| p.a).collect();
    firsts.sort_unstable();
    firsts.dedup();
    let picked: Vec<(usize, Vec<Point2<f64>>)> = firsts
        .par_iter()
        .map(|&a| -> Result<(usize, Vec<Point2<f64>>)> {
            let pts = forstner(images[a].image, &config.forstner)?;
            let picked = select_grid(images[a].image, &pts, &config.grid)?;
            Ok((a, picked.into_iter().map(|q| q.position).collect()))
        })
        .collect::<Result<_>>()?;
    let mut features: Vec<Option<Vec<Point2<f64>>>> = vec![None; images.len()];
    for (a, pts) in picked {
        features[a] = Some(pts);
    }
    let mut order: Vec<&ImagePair> = pairs.iter().filter(|p| p.kind != TieKind::CrossSite).collect();
    order.sort_by_key(|p| p.kind);
    // The stereo pairs matched in parallel, gathered in `order`.
    let matched: Vec<(PairReport, Vec<PairTie>)> = order
        .par_iter()
        .map(|pair| {
            let (a, b) = (&images[pair.a], &images[pair.b]);
            let va = View { image: a.image, model: &models[pair.a] };
            let vb = View { image: b.image, model: &models[pair.b] };
            let pts = features[pair.a].as_deref().unwrap_or(&[]);
            let cfg = if pair.kind == TieKind::IntraStereo { &config.intra } else { &config.inter };
            let result = match_epipolar(&va, &vb, pts, cfg);
            let report = PairReport {
                image_a: a.id.clone(),
                image_b: b.id.clone(),
                kind: pair.kind,
                candidates: result.candidates,
                matches: result.matches.len(),
                rejected: result.rejected,
                sigma_px_median: result.median_sigma_px(),
            };
            (report, result.matches.into_iter().map(|m| (pair.a, pair.b, m, pair.kind)).collect())
        })
        .collect();
    let mut ties: Vec<PairTie> = Vec::new();
    let mut reports = Vec::new();
    for (report, pair_ties) in matched {
        reports.push(report);
        ties.extend(pair_ties);
    }
    // Cross-site pairs, grouped by the pair of places they join: one relative pose for each group.
    let place = places(images, config.cross_site.same_place_m);
    let mut groups: std::collections::BTreeMap<(usize, usize), Vec<&ImagePair>> = std::collections::BTreeMap::new();
    for p in pairs.iter().filter(|p| p.kind == TieKind::CrossSite) {
        groups.entry((place[p.a], place[p.b])).or_default().push(p);
    }
    let mut pyramids: Vec<Option<Pyramid>> = vec![None; images.len()];
    for p in groups.values().flatten() {
        for i in [p.a, p.b] {
            if pyramids[i].is_none() {
                pyramids[i] = Some(Pyramid::new(
                    images[i].image,
                    config.cross_site.consistency.max_level + 1,
                    XSITE_MIN_LEVEL_PX,
                ));
            }
        }
    }
    let cs = &config.cross_site;
    let matching = MatchConfig { ncc_radius_px: cs.ncc_radius_px, ..config.intra };
    let place_config = PlacePairConfig {
        matching: &matching,
        consistency: &cs.consistency,
        window_sigmas: cs.window_sigmas,
        min_window_px: cs.min_window_px,
        max_window_px: cs.max_window_px,
        max_scale_ratio: cs.max_scale_ratio,
        min_consistent: cs.min_consistent,
    };
    for group in groups.values() {
        let mut inputs = Vec::with_capacity(group.len());
        for p in group {
            let seeds = cross_site_seeds(images, &models, p.a, p.b, config)?;
            let (Some(pa), Some(pb)) = (pyramids[p.a].as_ref(), pyramids[p.b].as_ref()) else { continue };
            let view = PlacePairImage {
                image_a: images[p.a].image,
                pyramid_a: pa,
                model_a: &models[p.a],
                image_b: images[p.b].image,
                pyramid_b: pb,
                model_b: &models[p.b],
            };
            inputs.push((view, seeds));
        }
        let (first_a, first_b) = (&images[group[0].a], &images[group[0].b]);
        let apart = (first_a.t_s_rover.translation.vector - first_b.t_s_rover.translation.vector).norm();
        let rel = OrientationUncertainty {
            position_sigma_m: first_a
                .pose_sigma
                .position_sigma_m
                .hypot(first_b.pose_sigma.position_sigma_m)
                .min(cs.drift_floor_m + cs.drift_fraction * apart),
            attitude_sigma_rad: first_a.pose_sigma.attitude_sigma_rad.hypot(first_b.pose_sigma.attitude_sigma_rad),
        };
        let result = match_place_pair(&inputs, first_b.t_s_rover.translation.vector, &rel, &place_config);
        for (p, r) in group.iter().zip(result.pairs) {
            reports.push(PairReport {
                image_a: images[p.a].id.clone(),
                image_b: images[p.b].id.clone(),
                kind: p.kind,
                candidates: r.candidates,
                matches: r.matches.len(),
                rejected: r.rejected,
                sigma_px_median: r.median_sigma_px(),
            });
            ties.extend(r.matches.into_iter().map(|m| (p.a, p.b, m, p.kind)));
        }
    }
    Ok(assemble(images, ties, reports))
}

/// Place index of every image: images whose predicted rover positions lie within `same_place_m`
/// of a place's first image belong to it.
fn places(images: &[NetworkImage<'_>], same_place_m: f64) -> Vec<usize> {
    let mut firsts: Vec<Vector3<f64>> = Vec::new();
    images
        .iter()
        .map(|im| {
            let p = im.t_s_rover.translation.vector;
            if let Some(k) = firsts.iter().position(|q| (q - p).norm() < same_place_m) {
                k
            } else {
                firsts.push(p);
                firsts.len() - 1
            }
        })
        .collect()
}

/// The seeds of a cross-site pair: A's Förstner points where the predicted local map A → B has
/// comparable resolution (judged on A's rover-frame ground plane), grid-selected, each with its
/// 3-D point triangulated from A's stereo pair and the depth σ of that triangulation (or, for a
/// single image, on the ground plane, with a depth σ of a tenth of the distance).
fn cross_site_seeds(
    images: &[NetworkImage<'_>],
    models: &[CameraModel],
    a: usize,
    b: usize,
    config: &NetworkConfig,
) -> Result<Vec<Seed>> {
    let img = &images[a];
    let cs = &config.cross_site;
    let size_b = images[b].size();
    let zone_ok = |p: &Point2<f64>| {
        ground_point(&models[a], &img.t_s_rover, p).is_some_and(|x| {
            models[b].project(&x).is_ok_and(|q| size_b.contains(&q))
                && plane_affine(&models[a], &models[b], p, &x).is_some_and(|m| comparable(&m, cs.max_scale_ratio))
        })
    };
    let all = forstner(img.image, &config.forstner)?;
    let zone: Vec<_> = all.into_iter().filter(|p| zone_ok(&p.position)).collect();
    let picked = select_grid(
        img.image,
        &zone,
        &GridConfig { cells: cs.seed_cells, per_cell: cs.seeds_per_cell, ..config.grid },
    )?;
    let pts: Vec<Point2<f64>> = picked.iter().map(|p| p.position).collect();
    let origin = models[a].centre();
    if let Some(partner) = img.stereo_partner.filter(|&p| p < images.len()) {
        let va = View { image: img.image, model: &models[a] };
        let vp = View { image: images[partner].image, model: &models[partner] };
        let stereo = match_epipolar(&va, &vp, &pts, &config.intra);
        Ok(stereo
            .matches
            .iter()
            .filter_map(|m| {
                let x = triangulate(&models[a], &m.pixel_a, &models[partner], &m.pixel_b)?;
                // Depth σ: the triangulation again with the match moved by its σ (at least
                // 0.2 px) along the baseline's image direction (sample).
                let s = m.sigma_px.max(0.2);
                let moved = [Point2::new(m.pixel_b.x + s, m.pixel_b.y), Point2::new(m.pixel_b.x - s, m.pixel_b.y)];
                let d0 = (x - origin).norm();
                let sd = moved
                    .iter()
                    .filter_map(|q| triangulate(&models[a], &m.pixel_a, &models[partner], q))
                    .map(|y| ((y - origin).norm() - d0).abs())
                    .fold(0.0, f64::max);
                Some(Seed { pixel: m.pixel_a, point_m: x, depth_sigma_m: if sd > 0.0 { sd } else { 0.1 * d0 } })
            })
            .collect())
    } else {
        Ok(pts
            .iter()
            .filter_map(|p| {
                let x = ground_point(&models[a], &img.t_s_rover, p)?;
                Some(Seed { pixel: *p, point_m: x, depth_sigma_m: 0.1 * (x - origin).norm() })
            })
            .collect())
    }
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

/// Cross-site matching of `seeds` (pixel of A, its 3-D point in the common frame) in B alone:
/// [`match_place_pair`] with this one image pair, the correction about B's camera centre.
pub fn match_cross_site(
    a: &View<'_>,
    b: &View<'_>,
    seeds: &[(Point2<f64>, Vector3<f64>)],
    relative: &OrientationUncertainty,
    matching: &MatchConfig,
    config: &CrossSiteConfig,
) -> PairMatches {
    let (pa, pb) = (
        Pyramid::new(a.image, config.consistency.max_level + 1, XSITE_MIN_LEVEL_PX),
        Pyramid::new(b.image, config.consistency.max_level + 1, XSITE_MIN_LEVEL_PX),
    );
    let view = PlacePairImage {
        image_a: a.image,
        pyramid_a: &pa,
        model_a: a.model,
        image_b: b.image,
        pyramid_b: &pb,
        model_b: b.model,
    };
    let seeds: Vec<Seed> = seeds.iter().map(|(p, x)| Seed { pixel: *p, point_m: *x, depth_sigma_m: 0.0 }).collect();
    let place_config = PlacePairConfig {
        matching,
        consistency: &config.consistency,
        window_sigmas: config.window_sigmas,
        min_window_px: config.min_window_px,
        max_window_px: config.max_window_px,
        max_scale_ratio: config.max_scale_ratio,
        min_consistent: config.min_consistent,
    };
    let mut r = match_place_pair(&[(view, seeds)], b.model.centre(), relative, &place_config);
    r.pairs.pop().unwrap_or_default()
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
