//! Cross-site matching when the predicted relative pose is metres off: view synthesis, a coarse
//! search, and one relative pose for all ties of a pair of places.
//!
//! Two rover places P and Q (each a set of images taken from one rover position) see common ground
//! from different positions and directions. Every seed of an image A of P is a pixel with its 3-D
//! point `x` (S frame, triangulated from A's stereo pair through P's predicted pose, with the depth
//! σ of that triangulation). Its patch is warped into each image B of Q by the local map of the
//! horizontal plane through `x` (view synthesis: scale, rotation and foreshortening removed) and
//! searched over a window sized from the relative pose's σ — at a coarse pyramid level when the
//! window is wide — keeping the few best correlation peaks, not one.
//!
//! The peaks are then explained by one correction of Q's pose relative to P, `x ↦ R_z(ψ)(x − o) +
//! o + δ` (`o` Q's predicted rover position; 4 degrees of freedom: the tilt is known from the
//! accelerometers): every peak proposes the horizontal `δ` that puts its seed's point on the ray
//! of the peak, each proposal is scored by the number of seeds with a peak inside their error
//! ellipse (pixel tolerance plus the seed's depth σ carried into B, so the long axis lies along
//! B's epipolar line), and the best is refined by damped Gauss–Newton with the onboard σ as a prior.
//! With the corrected pose every seed is matched again at full resolution in a small window, by
//! correlation and least-squares matching (affine start from the corrected plane map) with the
//! left–right check, and the pose is fitted once more to the survivors: a tie whose residual leaves
//! its ellipse is dropped, and a pair of places without `min_consistent` survivors gives no tie
//! at all (a wrong tie across sites is worse than none). Derivation: `docs/notes/tiepoints.md`.

use camera::{CameraModel, GrayImage, ImageSize, Interpolation};
use nalgebra::{Isometry3, Matrix2, Matrix4, Point2, Translation3, UnitQuaternion, Vector2, Vector3, Vector4};
use serde::{Deserialize, Serialize};

use crate::epipolar::{OrientationUncertainty, focal_px};
use crate::matching::{MatchConfig, PairMatches, PointMatch, Rejection, SearchRegion, match_point_checked};
use crate::ncc::Template;
use crate::pyramid::Pyramid;

/// A correction of one place's pose relative to another: points move by
/// `x ↦ R_z(yaw)(x − about) + about + delta`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseCorrection {
    /// Translation, S frame, metres.
    pub delta_m: [f64; 3],
    /// Rotation about the S-frame vertical through `about`, radians.
    pub yaw_rad: f64,
    /// The centre of the rotation (the corrected place's predicted rover position), metres.
    pub about_m: [f64; 3],
}

impl PoseCorrection {
    /// No correction about `about`.
    pub fn identity(about: Vector3<f64>) -> Self {
        Self { delta_m: [0.0; 3], yaw_rad: 0.0, about_m: about.into() }
    }

    fn from_params(v: &Vector4<f64>, about: Vector3<f64>) -> Self {
        Self { delta_m: [v[0], v[1], v[2]], yaw_rad: v[3], about_m: about.into() }
    }

    fn params(&self) -> Vector4<f64> {
        Vector4::new(self.delta_m[0], self.delta_m[1], self.delta_m[2], self.yaw_rad)
    }

    /// The correction as a rigid motion of points.
    pub fn isometry(&self) -> Isometry3<f64> {
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_rad);
        let o = Vector3::from(self.about_m);
        Isometry3::from_parts(Translation3::from(o - r * o + Vector3::from(self.delta_m)), r)
    }

    /// A camera model of the corrected place: it projects `x` where the uncorrected one projects
    /// the moved point.
    pub fn corrected(&self, model: &CameraModel) -> CameraModel {
        model.transformed(&self.isometry().inverse())
    }
}

/// A seed of a cross-site pair: a pixel of A and its 3-D point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seed {
    /// Pixel in A.
    pub pixel: Point2<f64>,
    /// Its point in the common frame, metres.
    pub point_m: Vector3<f64>,
    /// 1-σ of the point's distance along A's ray, metres (0 when exact).
    pub depth_sigma_m: f64,
}

/// Settings of the coarse search and the pose consistency.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseConsistencyConfig {
    /// Correlation peaks kept per seed and image pair.
    pub peaks_per_seed: usize,
    /// Smallest correlation of a kept peak (view-synthesised patches across sites reach only
    /// 0.5–0.7 at the true position).
    pub min_peak_ncc: f64,
    /// The coarse search window is at most this, coarse pixels (the level is chosen so).
    pub max_coarse_half_px: f64,
    /// Deepest pyramid level (each halves the resolution).
    pub max_level: usize,
    /// Inlier tolerance of the coarse consensus, in pixels of the level searched (plus 1 px).
    pub coarse_tolerance_px: f64,
    /// Inlier tolerance of the final pose check, full-resolution pixels (1-σ scale: a tie is kept
    /// when its whitened residual is below 3).
    pub final_sigma_px: f64,
    /// The fine search window, full-resolution pixels.
    pub fine_half_px: f64,
}

impl Default for PoseConsistencyConfig {
    fn default() -> Self {
        Self {
            peaks_per_seed: 3,
            min_peak_ncc: 0.45,
            max_coarse_half_px: 24.0,
            max_level: 2,
            coarse_tolerance_px: 1.5,
            final_sigma_px: 0.5,
            fine_half_px: 4.0,
        }
    }
}

/// Full-resolution pixel → pixel of `level` (2 × 2 means: the centre of coarse pixel 0 is at
/// full-resolution 0.5).
fn to_level(p: &Point2<f64>, level: usize) -> Point2<f64> {
    let s = f64::from(1u32 << level);
    Point2::new((p.x - (s - 1.0) / 2.0) / s, (p.y - (s - 1.0) / 2.0) / s)
}

fn from_level(p: &Point2<f64>, level: usize) -> Point2<f64> {
    let s = f64::from(1u32 << level);
    Point2::new(p.x * s + (s - 1.0) / 2.0, p.y * s + (s - 1.0) / 2.0)
}

/// The `k` best local correlation maxima (at least `exclusion_px` apart, Chebyshev) of `template`
/// over the integer pixels `candidates`, best first, those of at least `min_ncc`.
pub fn best_peaks(
    template: &Template,
    image: &GrayImage,
    candidates: &[(usize, usize)],
    exclusion_px: usize,
    k: usize,
    min_ncc: f64,
) -> Vec<(Point2<f64>, f64)> {
    let mut scores: Vec<((usize, usize), f64)> = candidates
        .iter()
        .filter_map(|&(i, j)| template.ncc_at_integer(image, i, j).filter(|c| *c >= min_ncc).map(|c| ((i, j), c)))
        .collect();
    scores.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    let mut out: Vec<((usize, usize), f64)> = Vec::new();
    for s in scores {
        if out.len() >= k {
            break;
        }
        let near = out.iter().any(|(q, _)| q.0.abs_diff(s.0.0).max(q.1.abs_diff(s.0.1)) <= exclusion_px);
        if !near {
            out.push(s);
        }
    }
    out.into_iter().map(|((i, j), c)| (Point2::new(i as f64, j as f64), c)).collect()
}

/// The local affine map A → B at `p` induced by the horizontal (S-frame) plane through `x`:
/// the Jacobian of `p ↦ π_B(ray_A(p) ∩ plane)` by central differences of ±1 px.
pub fn plane_affine(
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

/// Whether both singular values of a local map lie in `[1/s, s]`.
pub fn comparable(m: &Matrix2<f64>, max_scale_ratio: f64) -> bool {
    let sv = m.svd(false, false).singular_values;
    sv.min() >= 1.0 / max_scale_ratio && sv.max() <= max_scale_ratio
}

/// One observation for the pose fit: the seed's point, where it was found in B, B's (uncorrected)
/// model, the unit direction of A's ray (for the depth σ) and that σ.
#[derive(Debug, Clone, Copy)]
struct PoseObs<'m> {
    x: Vector3<f64>,
    q: Point2<f64>,
    model: &'m CameraModel,
    ray_dir: Vector3<f64>,
    depth_sigma_m: f64,
}

/// The whitened residual of `o` under correction `c` with pixel σ `sigma_px` (its covariance:
/// `σ² I` plus the depth σ carried into B along the image of A's ray).
fn whitened(o: &PoseObs<'_>, c: &PoseCorrection, sigma_px: f64) -> Option<Vector2<f64>> {
    let iso = c.isometry();
    let x = iso * nalgebra::Point3::from(o.x);
    let q = o.model.project(&x.coords).ok()?;
    let r = q - o.q;
    let cov = if o.depth_sigma_m > 0.0 {
        let h = 0.01 * o.depth_sigma_m.max(1e-3);
        let x2 = iso * nalgebra::Point3::from(o.x + o.ray_dir * h);
        let q2 = o.model.project(&x2.coords).ok()?;
        let e = (q2 - q) / h * o.depth_sigma_m;
        Matrix2::identity() * sigma_px * sigma_px + e * e.transpose()
    } else {
        Matrix2::identity() * sigma_px * sigma_px
    };
    let l = cov.cholesky()?.l();
    let w = l.solve_lower_triangular(&r)?;
    w.iter().all(|v| v.is_finite()).then_some(w)
}

/// Damped Gauss–Newton of the 4-DOF correction on `obs` with the prior `sigma` (0-mean), from
/// `start`. `None` when the normal equations are singular.
fn fit_correction(
    obs: &[PoseObs<'_>],
    start: &PoseCorrection,
    sigma: &OrientationUncertainty,
    sigma_px: f64,
) -> Option<PoseCorrection> {
    let about = Vector3::from(start.about_m);
    let mut v = start.params();
    let prior = Vector4::new(
        1.0 / sigma.position_sigma_m.max(1e-3),
        1.0 / sigma.position_sigma_m.max(1e-3),
        1.0 / sigma.position_sigma_m.max(1e-3),
        1.0 / sigma.attitude_sigma_rad.max(1e-5),
    );
    for _ in 0..8 {
        let mut n = Matrix4::from_diagonal(&prior.component_mul(&prior));
        let mut g = -prior.component_mul(&prior).component_mul(&v);
        let cur = PoseCorrection::from_params(&v, about);
        for o in obs {
            let Some(r0) = whitened(o, &cur, sigma_px) else { continue };
            let mut j = nalgebra::Matrix2x4::<f64>::zeros();
            let mut ok = true;
            for k in 0..4 {
                let step = if k < 3 { 1e-4 } else { 1e-6 };
                let mut vp = v;
                vp[k] += step;
                let Some(r1) = whitened(o, &PoseCorrection::from_params(&vp, about), sigma_px) else {
                    ok = false;
                    break;
                };
                j.set_column(k, &((r1 - r0) / step));
            }
            if !ok {
                continue;
            }
            n += j.transpose() * j;
            g -= j.transpose() * r0;
        }
        let dv = n.try_inverse()? * g;
        v += dv;
        if dv.iter().any(|x| !x.is_finite()) {
            return None;
        }
        if dv.fixed_rows::<3>(0).norm() < 1e-5 && dv[3].abs() < 1e-7 {
            break;
        }
    }
    Some(PoseCorrection::from_params(&v, about))
}

/// Smallest side of a pyramid level of the cross-site search, pixels.
pub const XSITE_MIN_LEVEL_PX: usize = 16;

/// One image pair between the two places.
#[derive(Debug, Clone, Copy)]
pub struct PlacePairImage<'a> {
    /// A's pixels.
    pub image_a: &'a GrayImage,
    /// A's pyramid.
    pub pyramid_a: &'a Pyramid,
    /// A's model (common frame, predicted pose).
    pub model_a: &'a CameraModel,
    /// B's pixels.
    pub image_b: &'a GrayImage,
    /// B's pyramid.
    pub pyramid_b: &'a Pyramid,
    /// B's model (common frame, predicted pose).
    pub model_b: &'a CameraModel,
}

/// Everything a place pair needs.
#[derive(Debug, Clone, Copy)]
pub struct PlacePairConfig<'c> {
    /// Matching (template radius, LSM, left–right).
    pub matching: &'c MatchConfig,
    /// The coarse search and pose consistency.
    pub consistency: &'c PoseConsistencyConfig,
    /// Half-size of the wide window in σ of the predicted displacement.
    pub window_sigmas: f64,
    /// The wide window is at least this, pixels.
    pub min_window_px: f64,
    /// ... and at most this, pixels.
    pub max_window_px: f64,
    /// Seeds are used only where the plane map's singular values lie in `[1/s, s]`.
    pub max_scale_ratio: f64,
    /// Fewest consistent ties for the place pair to be tied.
    pub min_consistent: usize,
}

/// What one place pair gave: the matches of every image pair (in the order given) and the
/// correction found (if any).
#[derive(Debug, Clone, PartialEq)]
pub struct PlacePairMatches {
    /// Per image pair.
    pub pairs: Vec<PairMatches>,
    /// The correction of the second place relative to the first, when the pair was tied.
    pub correction: Option<PoseCorrection>,
}

/// Matches the seeds of every image pair between two places, with one relative pose for all
/// (see the module docs). `about` is the second place's predicted rover position; `relative` the
/// σ of the relative pose.
pub fn match_place_pair(
    pairs: &[(PlacePairImage<'_>, Vec<Seed>)],
    about: Vector3<f64>,
    relative: &OrientationUncertainty,
    config: &PlacePairConfig<'_>,
) -> PlacePairMatches {
    let cc = config.consistency;
    let m = config.matching;
    let r = m.ncc_radius_px;
    // Stage 1: per seed and image pair, the predicted position, the plane map and a few peaks.
    struct Prepared {
        pair: usize,
        seed: usize,
        affine: Matrix2<f64>,
        peaks: Vec<(Point2<f64>, f64)>,
        tol_px: f64,
    }
    let mut prepared: Vec<Prepared> = Vec::new();
    let mut outs: Vec<PairMatches> =
        pairs.iter().map(|(_, s)| PairMatches { candidates: s.len(), ..PairMatches::default() }).collect();
    for (k, (img, seeds)) in pairs.iter().enumerate() {
        let size_b = ImageSize::new(img.image_b.width(), img.image_b.height());
        let f = focal_px(img.model_b).unwrap_or(0.0);
        for (s, seed) in seeds.iter().enumerate() {
            let predicted = img.model_b.project(&seed.point_m).ok().filter(|q| size_b.contains(q));
            let affine = plane_affine(img.model_a, img.model_b, &seed.pixel, &seed.point_m)
                .filter(|a| comparable(a, config.max_scale_ratio));
            let (Some(predicted), Some(affine), true) = (predicted, affine, f > 0.0) else {
                outs[k].rejected.add(Rejection::NoSearchRegion);
                continue;
            };
            let range = (seed.point_m - img.model_b.centre()).norm();
            let half =
                (config.window_sigmas * relative.sigma_px(f, range)).clamp(config.min_window_px, config.max_window_px);
            let mut level = 0;
            while level < cc.max_level && half / f64::from(1u32 << level) > cc.max_coarse_half_px {
                level += 1;
            }
            let level = level.min(img.pyramid_a.len() - 1).min(img.pyramid_b.len() - 1);
            let (pa, pb) = (img.pyramid_a.level(level), img.pyramid_b.level(level));
            let scale = f64::from(1u32 << level);
            let template = affine
                .try_inverse()
                .and_then(|inv| Template::sample(pa, &to_level(&seed.pixel, level), r, &inv, Interpolation::Bilinear));
            let Some(template) = template else {
                outs[k].rejected.add(Rejection::NoSearchRegion);
                continue;
            };
            let region = SearchRegion::Window { centre: to_level(&predicted, level), half_size_px: half / scale };
            let pixels = region.pixels(ImageSize::new(pb.width(), pb.height()), r);
            let peaks: Vec<(Point2<f64>, f64)> =
                best_peaks(&template, pb, &pixels, m.exclusion_px, cc.peaks_per_seed, cc.min_peak_ncc)
                    .into_iter()
                    .map(|(q, c)| (from_level(&q, level), c))
                    .collect();
            prepared.push(Prepared { pair: k, seed: s, affine, peaks, tol_px: scale * cc.coarse_tolerance_px + 1.0 });
        }
    }
    let obs_of = |pair: usize, seed: usize, q: Point2<f64>| {
        let (img, seeds) = &pairs[pair];
        let seed = &seeds[seed];
        let dir = img.model_a.unproject(&seed.pixel).map(|ray| ray.direction).unwrap_or_else(|_| Vector3::zeros());
        PoseObs { x: seed.point_m, q, model: img.model_b, ray_dir: dir, depth_sigma_m: seed.depth_sigma_m }
    };
    // Stage 2: the correction most seeds agree with, from one-peak proposals.
    let inliers = |c: &PoseCorrection| -> Vec<(usize, Point2<f64>)> {
        prepared
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                p.peaks
                    .iter()
                    .filter_map(|(q, _)| whitened(&obs_of(p.pair, p.seed, *q), c, p.tol_px).map(|w| (w.norm(), *q)))
                    .filter(|(d, _)| *d <= 1.0)
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, q)| (i, q))
            })
            .collect()
    };
    let max_shift = 4.0 * relative.position_sigma_m + 0.5;
    let mut best: Option<(PoseCorrection, usize)> = None;
    for p in &prepared {
        let (img, seeds) = &pairs[p.pair];
        let x = seeds[p.seed].point_m;
        for (q, _) in p.peaks.iter().take(2) {
            let Ok(ray) = img.model_b.unproject(q) else { continue };
            if ray.direction.z.abs() < 1e-6 {
                continue;
            }
            let t = (x.z - ray.origin.z) / ray.direction.z;
            if t <= 0.0 {
                continue;
            }
            let d = ray.at(t) - x;
            if d.norm().is_nan() || d.norm() > max_shift {
                continue;
            }
            let c = PoseCorrection { delta_m: [d.x, d.y, 0.0], yaw_rad: 0.0, about_m: about.into() };
            let n = inliers(&c).len();
            if best.is_none_or(|b| n > b.1) {
                best = Some((c, n));
            }
        }
    }
    let mut correction = best.filter(|b| b.1 >= config.min_consistent).map(|b| b.0);
    for _ in 0..3 {
        let Some(c) = correction else { break };
        let inl = inliers(&c);
        if inl.len() < config.min_consistent {
            correction = None;
            break;
        }
        let obs: Vec<PoseObs<'_>> = inl.iter().map(|(i, q)| obs_of(prepared[*i].pair, prepared[*i].seed, *q)).collect();
        // The coarse positions are good to about a coarse pixel.
        let sigma_px = prepared.iter().map(|p| p.tol_px).fold(1.0, f64::max) / 3.0;
        correction = fit_correction(&obs, &c, relative, sigma_px);
    }
    let Some(coarse) = correction else {
        for (k, o) in outs.iter_mut().enumerate() {
            let n = prepared.iter().filter(|p| p.pair == k).count();
            o.rejected.low_correlation += n;
        }
        return PlacePairMatches { pairs: outs, correction: None };
    };
    // Stage 3: every seed again at full resolution round its corrected prediction.
    let mut found: Vec<(usize, PointMatch)> = Vec::new();
    for p in &prepared {
        let (img, seeds) = &pairs[p.pair];
        let seed = &seeds[p.seed];
        let model_b = coarse.corrected(img.model_b);
        let Ok(centre) = model_b.project(&seed.point_m) else {
            outs[p.pair].rejected.add(Rejection::NoSearchRegion);
            continue;
        };
        let affine = plane_affine(img.model_a, &model_b, &seed.pixel, &seed.point_m).unwrap_or(p.affine);
        // The window covers the depth σ carried into B along the epipolar line.
        let dir = img.model_a.unproject(&seed.pixel).map(|ray| ray.direction).unwrap_or_else(|_| Vector3::zeros());
        let spread =
            model_b.project(&(seed.point_m + dir * seed.depth_sigma_m)).map_or(0.0, |q2| 2.0 * (q2 - centre).norm());
        let region = SearchRegion::Window { centre, half_size_px: cc.fine_half_px + spread.min(cc.fine_half_px * 3.0) };
        let back = |_: &Point2<f64>| {
            Ok(SearchRegion::Window { centre: seed.pixel, half_size_px: m.left_right_tolerance_px + 2.0 })
        };
        match match_point_checked(img.image_a, &seed.pixel, img.image_b, &region, &affine, back, m) {
            Ok((peak, lsm)) => found.push((p.pair, PointMatch::new(p.seed, seed.pixel, &peak, &lsm))),
            Err(e) => outs[p.pair].rejected.add(e),
        }
    }
    // Stage 4: the pose fitted to the full-resolution matches; ties outside their ellipse go.
    let mut fine = coarse;
    let mut keep: Vec<bool> = vec![true; found.len()];
    for _ in 0..3 {
        let obs: Vec<PoseObs<'_>> = found
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|((pair, pm), _)| obs_of(*pair, pm.index_a, pm.pixel_b))
            .collect();
        if obs.len() < config.min_consistent {
            break;
        }
        let Some(c) = fit_correction(&obs, &fine, relative, cc.final_sigma_px) else { break };
        fine = c;
        let mut changed = false;
        for ((pair, pm), k) in found.iter().zip(keep.iter_mut()) {
            let ok = whitened(&obs_of(*pair, pm.index_a, pm.pixel_b), &fine, cc.final_sigma_px)
                .is_some_and(|w| w.norm() <= 3.0);
            if ok != *k {
                *k = ok;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let kept = keep.iter().filter(|k| **k).count();
    let tied = kept >= config.min_consistent;
    for ((pair, pm), k) in found.into_iter().zip(keep) {
        if k && tied {
            outs[pair].matches.push(pm);
        } else {
            outs[pair].rejected.add(Rejection::Inconsistent);
        }
    }
    PlacePairMatches { pairs: outs, correction: tied.then_some(fine) }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn level_coordinates_round_trip_and_centre_the_block() {
        // Coarse pixel 0 of level 1 is the mean of full pixels 0 and 1: centre 0.5.
        let p = from_level(&Point2::new(0.0, 0.0), 1);
        assert!((p.x - 0.5).abs() < 1e-12 && (p.y - 0.5).abs() < 1e-12);
        let q = Point2::new(37.25, 12.5);
        for l in 0..3 {
            assert!((from_level(&to_level(&q, l), l) - q).norm() < 1e-12);
        }
    }

    #[test]
    fn a_correction_moves_points_and_models_consistently() {
        let c = PoseCorrection { delta_m: [0.3, -0.2, 0.05], yaw_rad: 0.02, about_m: [10.0, 5.0, 0.0] };
        let x = Vector3::new(14.0, 3.0, 0.5);
        let moved = c.isometry() * nalgebra::Point3::from(x);
        // By hand: R_z(0.02)(x − o) + o + δ.
        let (s, co) = 0.02f64.sin_cos();
        let d = x - Vector3::new(10.0, 5.0, 0.0);
        let expect = Vector3::new(co * d.x - s * d.y + 10.3, s * d.x + co * d.y + 4.8, 0.55);
        assert!((moved.coords - expect).norm() < 1e-12);
    }
}
