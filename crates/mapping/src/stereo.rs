//! Ground points from a stereo pair: rectification (the `camera` crate's), dense matching, and
//! triangulation through the rectified models.
//!
//! The pair's camera models are given in one common frame (a site frame or the S frame: X north,
//! Y east, Z down) — the telemetry or the bundle-adjusted orientations — so the points come out in
//! that frame. Each point is the midpoint of the closest approach of the left and right rays
//! (rectified CAHV models share `A`, `H`, `V`, so this is the `Z = f b / d` of a rectified pair,
//! written for any model). Derivation: `docs/notes/mapping.md` §3.

use camera::{CameraModel, GrayImage, ImageSize, Interpolation, RectifyConfig, StereoRig};
use nalgebra::{Matrix2, Point2, Vector3};
use rayon::prelude::*;
use tiepoints::Template;

use crate::disparity::{DenseConfig, dense_disparity};
use crate::error::{MappingError, Result};
use crate::sgm::DisparityMap;

/// Largest line offset of a point between the two images of a pair that counts as rectified,
/// pixels.
pub const RECTIFIED_TOLERANCE_PX: f64 = 0.05;

/// One stereo pair, its images and its camera models in the common frame.
#[derive(Debug, Clone)]
pub struct StereoPair {
    /// A name for messages (e.g. the left image's file name).
    pub name: String,
    /// The left image (`None`: missing, an error).
    pub left: Option<GrayImage>,
    /// The right image.
    pub right: Option<GrayImage>,
    /// The left camera in the common frame.
    pub left_model: CameraModel,
    /// The right camera in the common frame.
    pub right_model: CameraModel,
    /// Whether the images are already epipolar-rectified (then the models must be, and are
    /// checked); otherwise they are rectified here.
    pub rectified: bool,
}

/// Options of [`triangulate_pair`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulateConfig {
    /// The dense matcher (its `num_disparities` is raised to cover `min_range_m`); by default
    /// SGM with least-squares refinement.
    pub dense: DenseConfig,
    /// Nearest range to match, metres (sets the disparity search).
    pub min_range_m: f64,
    /// Farthest point kept, metres.
    pub max_range_m: f64,
    /// Largest number of disparities searched.
    pub max_disparities: usize,
    /// Least normalised cross-correlation of a match's 7 × 7 windows (left at the pixel, right
    /// at the pixel less its disparity), `None` for no check; the correlation must also exceed
    /// the one [`NCC_PEAK_OFFSET_PX`] either side along the row by [`NCC_PEAK_MARGIN`]. SGM's
    /// smoothness carries a disparity from an edge into surroundings with nothing to match
    /// along the row: noise (flat shadow), where the windows do not correlate, and the sky's
    /// vertical gradient, where they correlate at every disparity alike.
    pub min_ncc: Option<f64>,
    /// What to do with the vertical parallax the recorded calibration leaves between the
    /// rectified images ([`estimate_vertical_parallax`]).
    pub vertical_parallax: ParallaxMode,
}

/// [`TriangulateConfig::vertical_parallax`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParallaxMode {
    /// Not estimated.
    Off,
    /// Estimated and reported: a check of the stereo calibration.
    Estimate,
    /// Estimated (in [`triangulate_pairs`] once per rig, over all its pairs), and where it
    /// reaches [`VERTICAL_PARALLAX_MIN_PX`] taken out: the right image resampled by it and matched
    /// again, the rays intersected in the left ray's epipolar plane. The default
    /// (`docs/notes/mapping.md` §14–15).
    Correct,
}

/// Smallest vertical parallax (at any corner of the image) that is corrected, pixels.
pub const VERTICAL_PARALLAX_MIN_PX: f64 = 0.15;
/// Grid step of the samples of [`estimate_vertical_parallax`], pixels.
const PARALLAX_STEP_PX: usize = 12;
/// Least correlation of a sample's 2-D peak.
const PARALLAX_MIN_NCC: f64 = 0.8;
/// Fewest samples a parallax is estimated from.
const PARALLAX_MIN_SAMPLES: usize = 40;

/// The vertical parallax left between two rectified images: the right image's row of a point
/// less the left one's, `dy(x, y) = offset + slope_x·u + slope_y·v`, `u, v` in half-widths and
/// half-heights from the image centre (a rotation about the baseline or a principal-point
/// difference is the offset, a roll difference the slope along x, a focal-length difference the
/// slope along y).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VerticalParallax {
    /// At the centre, pixels.
    pub offset_px: f64,
    /// Change per half-width, pixels.
    pub slope_x_px: f64,
    /// Change per half-height, pixels.
    pub slope_y_px: f64,
    /// Samples the fit kept.
    pub samples: usize,
    /// RMS of their residuals, pixels.
    pub residual_rms_px: f64,
    /// Image size it was fitted on, pixels.
    pub size: (usize, usize),
}

impl VerticalParallax {
    /// `dy` at left pixel `(x, y)`, pixels.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let (hw, hh) = (0.5 * self.size.0 as f64, 0.5 * self.size.1 as f64);
        self.offset_px + self.slope_x_px * (x - hw) / hw + self.slope_y_px * (y - hh) / hh
    }

    /// The largest `|dy|` over the image's corners, pixels.
    pub fn max_abs_px(&self) -> f64 {
        let (w, h) = (self.size.0 as f64, self.size.1 as f64);
        [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)].iter().map(|&(x, y)| self.at(x, y).abs()).fold(0.0, f64::max)
    }
}

/// The vertical parallax between the rectified `left` and `right` images, from the matches of
/// `disparity` (row-constrained, so possibly biased where the parallax is not zero): on a grid
/// of left pixels, the 7 × 7 correlation is searched in two dimensions about each match (±2 px
/// along the row, ±3 px across), and a sample is kept where its peak is interior, correlates by
/// at least 0.8 and is well defined in both directions (a quadratic fit over the 3 × 3 about it
/// with a negative-definite curvature whose axes differ by less than 4×: an edge, which slides
/// along itself, says nothing across it). A plane is fitted to the samples' `dy` by least
/// squares, those beyond 3 robust σ (at least 0.1 px) are dropped and it is fitted again. `None`
/// with fewer than [`PARALLAX_MIN_SAMPLES`].
pub fn estimate_vertical_parallax(
    left: &GrayImage,
    right: &GrayImage,
    disparity: &DisparityMap,
) -> Option<VerticalParallax> {
    fit_vertical_parallax(&parallax_samples(left, right, disparity), (left.width(), left.height()))
}

/// The samples of [`estimate_vertical_parallax`]: left pixel `(x, y)` and the right row less the
/// left one, pixels.
fn parallax_samples(left: &GrayImage, right: &GrayImage, disparity: &DisparityMap) -> Vec<(f64, f64, f64)> {
    let (w, h) = (left.width(), left.height());
    let margin = 12;
    if w <= 2 * margin || h <= 2 * margin {
        return Vec::new();
    }
    let rows: Vec<usize> = (margin..h - margin).step_by(PARALLAX_STEP_PX).collect();
    rows.par_iter()
        .flat_map_iter(|&j| {
            (margin..w - margin).step_by(PARALLAX_STEP_PX).filter_map(move |i| {
                let d = f64::from(disparity.get(i, j)?);
                let x0 = (i as f64 - d).round() as isize;
                let centre = Point2::new(i as f64, j as f64);
                let template = Template::sample(
                    left,
                    &centre,
                    NCC_HALF_PX as usize,
                    &Matrix2::identity(),
                    Interpolation::Nearest,
                )?;
                // The 2-D correlation about the match, integer offsets.
                let (nx, ny) = (2isize, 3isize);
                let cols = (2 * nx + 1) as usize;
                let mut c = vec![f64::NEG_INFINITY; cols * (2 * ny + 1) as usize];
                let (mut best, mut bk) = (f64::NEG_INFINITY, (0isize, 0isize));
                for dy in -ny..=ny {
                    for dx in -nx..=nx {
                        let (x, y) = (usize::try_from(x0 + dx).ok()?, usize::try_from(j as isize + dy).ok()?);
                        let v = template.ncc_at_integer(right, x, y)?;
                        c[((dy + ny) as usize) * cols + (dx + nx) as usize] = v;
                        if v > best {
                            (best, bk) = (v, (dx, dy));
                        }
                    }
                }
                if best < PARALLAX_MIN_NCC || bk.0.abs() == nx || bk.1.abs() == ny {
                    return None;
                }
                let at = |dx: isize, dy: isize| c[((bk.1 + dy + ny) as usize) * cols + (bk.0 + dx + nx) as usize];
                let gx = 0.5 * (at(1, 0) - at(-1, 0));
                let gy = 0.5 * (at(0, 1) - at(0, -1));
                let hxx = at(1, 0) - 2.0 * at(0, 0) + at(-1, 0);
                let hyy = at(0, 1) - 2.0 * at(0, 0) + at(0, -1);
                let hxy = 0.25 * (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1));
                let hess = Matrix2::new(hxx, hxy, hxy, hyy);
                let e = hess.symmetric_eigen().eigenvalues;
                let (lo, hi) = (e.x.max(e.y), e.x.min(e.y));
                // Both curvatures negative, and the weaker at least a quarter of the stronger.
                if !(lo < 0.0 && hi < 0.0 && lo / hi > 0.25) {
                    return None;
                }
                let step = -hess.try_inverse()? * nalgebra::Vector2::new(gx, gy);
                if step.x.abs() > 1.0 || step.y.abs() > 1.0 {
                    return None;
                }
                Some((i as f64, j as f64, bk.1 as f64 + step.y))
            })
        })
        .collect()
}

/// The plane of [`estimate_vertical_parallax`] fitted to `samples` (from images of `size`),
/// robustly; `None` with fewer than [`PARALLAX_MIN_SAMPLES`].
fn fit_vertical_parallax(samples: &[(f64, f64, f64)], size: (usize, usize)) -> Option<VerticalParallax> {
    let (w, h) = size;
    let fit = |pts: &[(f64, f64, f64)]| -> Option<Vector3<f64>> {
        let (hw, hh) = (0.5 * w as f64, 0.5 * h as f64);
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = Vector3::<f64>::zeros();
        for &(x, y, dy) in pts {
            let a = Vector3::new(1.0, (x - hw) / hw, (y - hh) / hh);
            ata += a * a.transpose();
            atb += a * dy;
        }
        ata.try_inverse().map(|m| m * atb)
    };
    if samples.len() < PARALLAX_MIN_SAMPLES {
        return None;
    }
    let mut p = fit(samples)?;
    let model = |p: &Vector3<f64>| VerticalParallax {
        offset_px: p.x,
        slope_x_px: p.y,
        slope_y_px: p.z,
        samples: 0,
        residual_rms_px: 0.0,
        size: (w, h),
    };
    let mut kept = Vec::new();
    for _ in 0..2 {
        let m = model(&p);
        let mut res: Vec<f64> = samples.iter().map(|&(x, y, dy)| (dy - m.at(x, y)).abs()).collect();
        res.sort_by(f64::total_cmp);
        let limit = (3.0 * 1.4826 * res[res.len() / 2]).max(0.1);
        kept = samples.iter().copied().filter(|&(x, y, dy)| (dy - m.at(x, y)).abs() <= limit).collect();
        if kept.len() < PARALLAX_MIN_SAMPLES {
            return None;
        }
        p = fit(&kept)?;
    }
    let m = model(&p);
    let rms = (kept.iter().map(|&(x, y, dy)| (dy - m.at(x, y)).powi(2)).sum::<f64>() / kept.len() as f64).sqrt();
    (p.iter().all(|v| v.is_finite())).then_some(VerticalParallax { samples: kept.len(), residual_rms_px: rms, ..m })
}

/// `right` resampled so that its row `y` holds what was at row `y + dy(x, y)` (bicubic): the
/// rectified right image with the vertical parallax taken out, and which of its pixels came
/// from inside the image. A pixel whose source row falls outside takes the nearest row's value
/// (no false edge for the census) and is marked invalid, so that no match lands on it.
fn shift_rows(right: &GrayImage, parallax: &VerticalParallax) -> (GrayImage, Vec<bool>) {
    let (w, h) = (right.width(), right.height());
    let last = (h - 1) as f64;
    let mut valid = vec![true; w * h];
    let image = GrayImage::from_fn(w, h, |x, y| {
        let (xf, yf) = (x as f64, y as f64);
        let src = yf + parallax.at(xf, yf);
        if !(0.0..=last).contains(&src) {
            valid[y * w + x] = false;
        }
        right.sample_bicubic(xf, src.clamp(0.0, last)).unwrap_or(0.0) as f32
    });
    (image, valid)
}

/// Half side of the windows of [`TriangulateConfig::min_ncc`], pixels.
const NCC_HALF_PX: isize = 3;
/// How far along the row the correlation of [`TriangulateConfig::min_ncc`] is compared, pixels.
pub const NCC_PEAK_OFFSET_PX: f64 = 2.0;
/// How much a match's correlation must exceed the correlation [`NCC_PEAK_OFFSET_PX`] away.
pub const NCC_PEAK_MARGIN: f64 = 0.05;

/// Whether the match of `(i, j)` at disparity `d` passes [`TriangulateConfig::min_ncc`]'s test.
fn correlates(left: &GrayImage, right: &GrayImage, i: usize, j: usize, d: f64, min: f64) -> bool {
    let Some(c) = window_ncc(left, right, i, j, d) else { return false };
    if c < min {
        return false;
    }
    let side = |o: f64| window_ncc(left, right, i, j, d + o).unwrap_or(-1.0);
    c - side(-NCC_PEAK_OFFSET_PX).max(side(NCC_PEAK_OFFSET_PX)) >= NCC_PEAK_MARGIN
}

/// The normalised cross-correlation of the `(2h + 1)²` windows of `left` at `(i, j)` and of
/// `right` at `(i − d, j)` (linear along the row), each window less its least-squares plane;
/// `None` where a window leaves an image or is flat.
///
/// The planes go because a linear ramp tells nothing of a disparity under a correlation that
/// ignores gain and offset, and it would otherwise correlate at every disparity: the sky's
/// gradient under noise correlates at 0.3–0.6 wherever it is compared, and such a value clears
/// any floor here and there by chance. Less its plane, a window of the sky is noise (about
/// ±0.15 at 49 samples), while ground texture keeps almost all of its variance.
pub fn window_ncc(left: &GrayImage, right: &GrayImage, i: usize, j: usize, d: f64) -> Option<f64> {
    let (w, h) = (left.width() as isize, left.height() as isize);
    let (ii, jj) = (i as isize, j as isize);
    let x = i as f64 - d;
    let x0 = x.floor();
    let f = x - x0;
    let x0 = x0 as isize;
    if ii - NCC_HALF_PX < 0
        || ii + NCC_HALF_PX >= w
        || jj - NCC_HALF_PX < 0
        || jj + NCC_HALF_PX >= h
        || x0 - NCC_HALF_PX < 0
        || x0 + NCC_HALF_PX + 1 >= w
    {
        return None;
    }
    let (ld, rd) = (left.data(), right.data());
    let wu = w as usize;
    let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    // Moments along the window's axes, for the planes (the offsets are symmetric about 0, so
    // the plane's mean and its two slopes are fitted independently).
    let (mut sua, mut sva, mut sub, mut svb, mut suu) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for v in -NCC_HALF_PX..=NCC_HALF_PX {
        let row = (jj + v) as usize * wu;
        let vf = v as f64;
        for u in -NCC_HALF_PX..=NCC_HALF_PX {
            let uf = u as f64;
            let a = f64::from(ld[row + (ii + u) as usize]);
            let k = row + (x0 + u) as usize;
            let b = f64::from(rd[k]) * (1.0 - f) + f64::from(rd[k + 1]) * f;
            sa += a;
            sb += b;
            saa += a * a;
            sbb += b * b;
            sab += a * b;
            sua += uf * a;
            sva += vf * a;
            sub += uf * b;
            svb += vf * b;
            suu += uf * uf;
            n += 1.0;
        }
    }
    // Σu² = Σv² over the square window.
    let va = saa - sa * sa / n - (sua * sua + sva * sva) / suu;
    let vb = sbb - sb * sb / n - (sub * sub + svb * svb) / suu;
    let c = (sab - sa * sb / n - (sua * sub + sva * svb) / suu) / (va * vb).sqrt();
    (va > 0.0 && vb > 0.0 && c.is_finite()).then_some(c)
}

impl Default for TriangulateConfig {
    fn default() -> Self {
        // Least-squares refinement on: it removes the parabola's pixel locking, which shows as
        // range ripples in the DTM (on quick, 0–5 m RMSE 2.32 → 2.17 cm, 5–15 m 11.4 → 10.0 cm).
        let dense = DenseConfig { lsm: Some(crate::lsm::LsmConfig::default()), ..DenseConfig::default() };
        Self {
            dense,
            min_range_m: 1.2,
            max_range_m: 120.0,
            max_disparities: 256,
            min_ncc: Some(0.5),
            vertical_parallax: ParallaxMode::Correct,
        }
    }
}

/// A triangulated ground point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundPoint {
    /// Position in the common frame, metres.
    pub p: Vector3<f64>,
    /// Distance from the left camera, metres.
    pub range_m: f64,
}

/// What [`triangulate_pair`] produced.
#[derive(Debug, Clone)]
pub struct TriangulatedPair {
    /// The points.
    pub points: Vec<GroundPoint>,
    /// The rectified left image.
    pub left_rectified: GrayImage,
    /// The left view's disparity.
    pub disparity: DisparityMap,
    /// Disparities searched.
    pub num_disparities: usize,
    /// The vertical parallax found between the rectified images (taken out before the final
    /// match where asked and where it reached [`VERTICAL_PARALLAX_MIN_PX`]); `None` where not
    /// estimated or too few samples had a well-defined peak.
    pub vertical_parallax: Option<VerticalParallax>,
    /// The parallax taken out of the right image before the final match (this pair's own
    /// estimate in [`triangulate_pair`], its rig's in [`triangulate_pairs`]); `None` where none
    /// was.
    pub applied_parallax: Option<VerticalParallax>,
}

/// Checks that two models form a rectified pair for images of `size`: points seen by the left
/// camera at several pixels and ranges fall on the same line of the right one.
pub fn check_rectified(name: &str, left: &CameraModel, right: &CameraModel, size: ImageSize) -> Result<()> {
    let mut worst = 0.0f64;
    let mut worst_range = 0.0;
    for a in 0..5 {
        for b in 0..5 {
            let px = Point2::new((size.width - 1) as f64 * a as f64 / 4.0, (size.height - 1) as f64 * b as f64 / 4.0);
            let ray = left.unproject(&px)?;
            for range_m in [2.0, 10.0, 50.0] {
                if let Ok(q) = right.project(&ray.at(range_m)) {
                    let off = (q.y - px.y).abs();
                    if off > worst {
                        (worst, worst_range) = (off, range_m);
                    }
                }
            }
        }
    }
    if worst > RECTIFIED_TOLERANCE_PX {
        return Err(MappingError::NotRectified { pair: name.to_string(), range_m: worst_range, line_offset_px: worst });
    }
    Ok(())
}

/// The ground point of a left and a right ray whose image rows may disagree (where a vertical
/// parallax was taken out): the range comes from the rays' convergence within the left ray's
/// epipolar plane (the right ray's direction projected on the plane through the baseline and the
/// left ray), and the point is the midpoint of the two rays at that intersection, so the rows'
/// disagreement is split between the eyes. Returns it with the distance along the left ray.
///
/// The plain closest approach of two skew rays is ill-conditioned when they are nearly parallel:
/// a far point with a disparity of a tenth of a pixel and rows a pixel apart comes out tens of
/// times too near, at the cameras' height (`docs/notes/mapping.md` §15). For coplanar rays
/// (rows that agree) the two are the same point.
fn epipolar_midpoint(
    o1: &Vector3<f64>,
    d1: &Vector3<f64>,
    o2: &Vector3<f64>,
    d2: &Vector3<f64>,
) -> Option<(Vector3<f64>, f64)> {
    let normal = (o2 - o1).cross(d1).try_normalize(1e-12)?;
    let in_plane = d2 - normal * d2.dot(&normal);
    let (s, t) = closest_approach(o1, d1, o2, &in_plane)?;
    let (d1n, d2n) = (d1.norm(), d2.norm());
    // The same distance along the right ray's own direction as along its projection.
    let t_own = t * in_plane.norm() / d2n;
    let p = 0.5 * ((o1 + s * d1) + (o2 + t_own * d2));
    Some((p, s * d1n))
}

/// Closest approach of two lines `o + s·d`: the parameters `s`, `t`, both positive (in front of
/// both rays).
fn closest_approach(o1: &Vector3<f64>, d1: &Vector3<f64>, o2: &Vector3<f64>, d2: &Vector3<f64>) -> Option<(f64, f64)> {
    let w = o1 - o2;
    let (a, b, c) = (d1.dot(d1), d1.dot(d2), d2.dot(d2));
    let (d, e) = (d1.dot(&w), d2.dot(&w));
    let den = a * c - b * b;
    if den <= 1e-14 * a * c {
        return None;
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    Some((s, t))
}

/// A pair rectified and matched once, with its parallax samples: the first half of
/// [`triangulate_pair`].
struct Matched {
    name: String,
    lm: CameraModel,
    rm: CameraModel,
    li: GrayImage,
    ri: GrayImage,
    lmask: Vec<bool>,
    rmask: Vec<bool>,
    dense: DenseConfig,
    disparity: DisparityMap,
    num_disparities: usize,
    /// The parallax samples (empty where not estimated).
    samples: Vec<(f64, f64, f64)>,
}

impl Matched {
    /// This pair's own estimate of the parallax.
    fn estimate(&self) -> Option<VerticalParallax> {
        fit_vertical_parallax(&self.samples, (self.li.width(), self.li.height()))
    }
}

/// Rectifies (or checks) and densely matches one pair, and samples its vertical parallax where
/// the configuration asks for it.
fn match_pair(pair: &StereoPair, config: &TriangulateConfig) -> Result<Matched> {
    let left = pair.left.as_ref().ok_or_else(|| MappingError::ImageMissing { pair: pair.name.clone(), eye: "left" })?;
    let right =
        pair.right.as_ref().ok_or_else(|| MappingError::ImageMissing { pair: pair.name.clone(), eye: "right" })?;
    if left.width() != right.width() || left.height() != right.height() {
        return Err(MappingError::SizeMismatch {
            what: "right image",
            width: right.width(),
            height: right.height(),
            expected_width: left.width(),
            expected_height: left.height(),
        });
    }
    let size = ImageSize::new(left.width(), left.height());
    let (lm, rm, li, ri, lmask, rmask) = if pair.rectified {
        check_rectified(&pair.name, &pair.left_model, &pair.right_model, size)?;
        let all = vec![true; size.width * size.height];
        (pair.left_model, pair.right_model, left.clone(), right.clone(), all.clone(), all)
    } else {
        let rig = StereoRig::new(pair.left_model, pair.right_model, size.width, size.height)?;
        let rect = rig.rectify(&RectifyConfig::default())?;
        let mask = |m: &camera::PixelMap| {
            (0..size.height)
                .flat_map(|j| (0..size.width).map(move |i| (i, j)))
                .map(|(i, j)| m.source(i, j).is_some())
                .collect::<Vec<_>>()
        };
        (
            CameraModel::from(rect.left),
            CameraModel::from(rect.right),
            rect.left_map.resample(left, Interpolation::Bicubic, 0.0),
            rect.right_map.resample(right, Interpolation::Bicubic, 0.0),
            mask(&rect.left_map),
            mask(&rect.right_map),
        )
    };
    let w = size.width;
    // Disparity search from the nearest range: d = f b / Z on the rectified pair.
    let (cl, cr) = (lm.centre(), rm.centre());
    let baseline = (cr - cl).norm();
    let focal = lm.linear_part().map(|c| c.a.cross(&c.h).norm()).unwrap_or(w as f64);
    let needed = (focal * baseline / config.min_range_m.max(1e-3)).ceil() as usize + 2;
    let nd = needed.clamp(16, config.max_disparities.min(w));
    // Overlap: some row must have a valid left pixel and a valid right pixel within the search.
    let overlap = (0..size.height)
        .any(|j| (0..w).any(|i| lmask[j * w + i] && (i.saturating_sub(nd)..=i).any(|k| rmask[j * w + k])));
    if !overlap {
        return Err(MappingError::NoOverlap { pair: pair.name.clone(), reason: "the rectified fields do not meet" });
    }
    let mut dense = config.dense;
    dense.sgm.num_disparities = nd;
    let (disparity, _) = dense_disparity(&li, &ri, &dense)?;
    let samples = match config.vertical_parallax {
        ParallaxMode::Off => Vec::new(),
        ParallaxMode::Estimate | ParallaxMode::Correct => parallax_samples(&li, &ri, &disparity),
    };
    Ok(Matched {
        name: pair.name.clone(),
        lm,
        rm,
        li,
        ri,
        lmask,
        rmask,
        dense,
        disparity,
        num_disparities: nd,
        samples,
    })
}

/// The second half of [`triangulate_pair`]: `applied` (where given) taken out of the right image,
/// which is then matched again, and every match triangulated.
fn finish_pair(
    m: Matched,
    estimate: Option<VerticalParallax>,
    applied: Option<VerticalParallax>,
    config: &TriangulateConfig,
) -> Result<TriangulatedPair> {
    let Matched { name, lm, rm, li, ri, lmask, mut rmask, dense, mut disparity, num_disparities, .. } = m;
    let w = li.width();
    let mut ri = ri;
    if let Some(p) = &applied {
        let (shifted, valid) = shift_rows(&ri, p);
        ri = shifted;
        for (m, v) in rmask.iter_mut().zip(valid) {
            *m = *m && v;
        }
        disparity = dense_disparity(&li, &ri, &dense)?.0;
    }
    let points: Vec<GroundPoint> = (0..li.height())
        .into_par_iter()
        .flat_map_iter(|j| {
            let (disparity, lmask, rmask, li, ri) = (&disparity, &lmask, &rmask, &li, &ri);
            (0..w).filter_map(move |i| {
                let d = f64::from(disparity.get(i, j)?);
                let xr = i as f64 - d;
                let k = xr.round();
                if !lmask[j * w + i] || d <= 0.0 || k < 0.0 || !rmask[j * w + k as usize] {
                    return None;
                }
                if let Some(min) = config.min_ncc
                    && !correlates(li, ri, i, j, d, min)
                {
                    return None;
                }
                let a = lm.unproject(&Point2::new(i as f64, j as f64)).ok()?;
                let yr = applied.map_or(j as f64, |p| j as f64 + p.at(xr, j as f64));
                let b = rm.unproject(&Point2::new(xr, yr)).ok()?;
                let (p, range_m) = epipolar_midpoint(&a.origin, &a.direction, &b.origin, &b.direction)?;
                (range_m >= 0.5 * config.min_range_m && range_m <= config.max_range_m)
                    .then_some(GroundPoint { p, range_m })
            })
        })
        .collect();
    if points.is_empty() {
        return Err(MappingError::NoOverlap { pair: name, reason: "no reliable match" });
    }
    Ok(TriangulatedPair {
        points,
        left_rectified: li,
        disparity,
        num_disparities,
        vertical_parallax: estimate,
        applied_parallax: applied,
    })
}

/// The parallax to take out, where the mode asks for it and it reaches
/// [`VERTICAL_PARALLAX_MIN_PX`].
fn to_apply(estimate: Option<VerticalParallax>, config: &TriangulateConfig) -> Option<VerticalParallax> {
    estimate.filter(|p| config.vertical_parallax == ParallaxMode::Correct && p.max_abs_px() >= VERTICAL_PARALLAX_MIN_PX)
}

/// Rectifies (or checks), densely matches and triangulates one pair. Errors: a missing image,
/// sizes that differ, a pair declared rectified that is not, no overlap, or no match at all.
/// With [`ParallaxMode::Correct`] the parallax taken out is this pair's own estimate;
/// [`triangulate_pairs`] estimates it from every pair of the same rig.
pub fn triangulate_pair(pair: &StereoPair, config: &TriangulateConfig) -> Result<TriangulatedPair> {
    let m = match_pair(pair, config)?;
    let estimate = m.estimate();
    finish_pair(m, estimate, to_apply(estimate, config), config)
}

/// The relative geometry of a pair's two models, invariant to where the pair points: the Gram
/// matrix of the left and right linear parts' `A, H, V` and their centres' difference. Pairs of
/// one rig (one calibration, both eyes turned together by the mast) share it. `None` where a
/// model has no linear part.
fn rig_signature(pair: &StereoPair) -> Option<Vec<f64>> {
    let (l, r) = (pair.left_model.linear_part().ok()?, pair.right_model.linear_part().ok()?);
    let v = [r.c - l.c, l.a, l.h, l.v, r.a, r.h, r.v];
    let mut g = Vec::with_capacity(28);
    for i in 0..v.len() {
        for j in i..v.len() {
            g.push(v[i].dot(&v[j]));
        }
    }
    g.iter().all(|x| x.is_finite()).then_some(g)
}

/// Whether two rig signatures agree (relative tolerance 1e-6).
fn same_rig(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-6 * (1.0 + x.abs().max(y.abs())))
}

/// [`triangulate_pair`] for several pairs. The vertical parallax is a property of the stereo
/// calibration, the same for every pair of one rig (pairs whose models have the same relative
/// geometry, [`rig_signature`]), whichever way the mast points: it is fitted once per rig to the
/// samples of all its pairs of the same image size, and that fit is what
/// [`ParallaxMode::Correct`] takes out of each. A pair's own estimate is still reported in
/// [`TriangulatedPair::vertical_parallax`]. Pairs aimed at the sky or at featureless sand give
/// few or poor samples of their own; the rig's lowest, best-textured views decide for them.
pub fn triangulate_pairs(pairs: &[StereoPair], config: &TriangulateConfig) -> Result<Vec<TriangulatedPair>> {
    // Only a correction needs the rig's fit, and so every pair's match held at once.
    if config.vertical_parallax != ParallaxMode::Correct {
        return pairs.iter().map(|p| triangulate_pair(p, config)).collect();
    }
    let mut matched = Vec::with_capacity(pairs.len());
    for p in pairs {
        matched.push(match_pair(p, config)?);
    }
    // Group by rig and image size.
    struct Rig {
        signature: Option<Vec<f64>>,
        size: (usize, usize),
        members: Vec<usize>,
    }
    let mut rigs: Vec<Rig> = Vec::new();
    for (k, (p, m)) in pairs.iter().zip(&matched).enumerate() {
        let signature = rig_signature(p);
        let size = (m.li.width(), m.li.height());
        let found = rigs.iter_mut().find(|r| {
            r.size == size
                && match (&r.signature, &signature) {
                    (Some(a), Some(b)) => same_rig(a, b),
                    _ => false,
                }
        });
        match found {
            Some(r) => r.members.push(k),
            None => rigs.push(Rig { signature, size, members: vec![k] }),
        }
    }
    let mut pooled: Vec<Option<VerticalParallax>> = vec![None; pairs.len()];
    for rig in &rigs {
        let samples: Vec<(f64, f64, f64)> =
            rig.members.iter().flat_map(|&k| matched[k].samples.iter().copied()).collect();
        let fit = fit_vertical_parallax(&samples, rig.size);
        for &k in &rig.members {
            pooled[k] = fit;
        }
    }
    matched
        .into_iter()
        .zip(pooled)
        .map(|(m, rig)| {
            let own = m.estimate();
            finish_pair(m, own, to_apply(rig, config), config)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A deterministic pseudo-random value in [0, 1) per pixel and seed.
    fn hash(i: usize, j: usize, seed: u64) -> f32 {
        let mut x =
            (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ seed;
        x ^= x >> 33;
        x = x.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        x ^= x >> 33;
        (x >> 40) as f32 / (1u64 << 24) as f32
    }

    /// A blob texture (smoothed noise, 2-D structure) seen by the right eye 6.5 px to the left
    /// and `0.6 + 0.3 u − 0.2 v` px lower (a principal-point, roll and focal-length difference of
    /// the eyes): the parallax comes back to 0.05 px in each term from row-constrained matches
    /// that know only the disparity; with no parallax it is zero to 0.05 px.
    #[test]
    fn the_vertical_parallax_between_rectified_images_is_recovered() {
        let (w, h, d) = (200, 160, 6.5);
        // Smoothed noise: a sum of bumps at pseudo-random places.
        let bumps: Vec<(f64, f64, f64)> = (0..900)
            .map(|k| {
                let (a, b, c) = (hash(k, 1, 11), hash(k, 2, 12), hash(k, 3, 13));
                (f64::from(a) * 240.0 - 20.0, f64::from(b) * 200.0 - 20.0, f64::from(c) * 2.0 - 1.0)
            })
            .collect();
        let tex = |x: f64, y: f64| -> f32 {
            let v: f64 =
                bumps.iter().map(|&(bx, by, s)| s * (-((x - bx).powi(2) + (y - by).powi(2)) / 8.0).exp()).sum();
            (1000.0 + 300.0 * v) as f32
        };
        let truth = |x: f64, y: f64| 0.6 + 0.3 * (x - 100.0) / 100.0 - 0.2 * (y - 80.0) / 80.0;
        let left = GrayImage::from_fn(w, h, |i, j| tex(i as f64, j as f64));
        let disparity = DisparityMap { width: w, height: h, data: vec![d as f32; w * h] };
        for (dy, name) in [(&truth as &dyn Fn(f64, f64) -> f64, "parallax"), (&|_, _| 0.0, "none")] {
            // Right row y holds what the left saw at row y − dy (a point at left row y appears at
            // right row y + dy).
            let right = GrayImage::from_fn(w, h, |x, y| {
                let (xf, yf) = (x as f64, y as f64);
                tex(xf + d, yf - dy(xf + d, yf))
            });
            let p = estimate_vertical_parallax(&left, &right, &disparity).unwrap();
            let expect = [dy(100.0, 80.0), dy(200.0, 80.0) - dy(100.0, 80.0), dy(100.0, 160.0) - dy(100.0, 80.0)];
            let got = [p.offset_px, p.slope_x_px, p.slope_y_px];
            for (g, e) in got.iter().zip(expect) {
                assert!((g - e).abs() < 0.05, "{name}: {got:?} against {expect:?} ({} samples)", p.samples);
            }
            assert!(p.samples >= PARALLAX_MIN_SAMPLES);
        }
        // A flat image has nothing to measure.
        let flat = GrayImage::from_fn(w, h, |_, _| 1000.0);
        assert!(estimate_vertical_parallax(&flat, &flat, &disparity).is_none());
    }

    /// A point 400 m out seen by a 0.2 m baseline (a disparity of 0.5 px at f = 1000 px), the
    /// right ray turned 1 px (1 mrad) about the baseline, as rows that disagree by a pixel leave
    /// it: the plain closest approach of the two nearly parallel, skew rays falls at 80 m; the
    /// epipolar midpoint keeps the range to 0.1 % and splits the 0.4 m between the rays. With
    /// rays that meet, both give the point.
    #[test]
    fn skew_nearly_parallel_rays_keep_their_range() {
        let (o1, o2) = (Vector3::zeros(), Vector3::new(0.2, 0.0, 0.0));
        let p = Vector3::new(0.0, 0.0, 400.0);
        let d1 = p.normalize();
        let d2 = (p - o2).normalize();
        let turn = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 1e-3);
        let d2_skew = turn * d2;
        let (q, range) = epipolar_midpoint(&o1, &d1, &o2, &d2_skew).unwrap();
        assert!((range - 400.0).abs() < 0.4, "range {range} m");
        assert!((q - p).norm() < 0.25, "{q:?}: the 0.4 m between the rays, halved");
        let (s, t) = closest_approach(&o1, &d1, &o2, &d2_skew).unwrap();
        let plain = 0.5 * ((o1 + s * d1) + (o2 + t * d2_skew));
        assert!(s < 100.0 && plain.z < 100.0, "the plain closest approach at {s} m");
        let (q, range) = epipolar_midpoint(&o1, &d1, &o2, &d2).unwrap();
        assert!((q - p).norm() < 1e-6 && (range - 400.0).abs() < 1e-6);
        // Rays that diverge meet behind the cameras: none.
        assert!(epipolar_midpoint(&o1, &(-d1), &o2, &d2).is_none());
    }

    #[test]
    fn a_match_needs_a_correlation_peak_along_the_row() {
        // A band-limited texture (wavelengths 6–20 px) seen by both eyes 4.25 px apart, with
        // 1 DN of independent noise; and a flat field (the sky) with the same noise only.
        let (w, h, d) = (64, 32, 4.25);
        let tex = |x: f64, j: usize| -> f32 {
            let y = j as f64;
            (1000.0
                + 200.0 * (0.7 * x + 0.3 * y).sin()
                + 150.0 * (0.31 * x - 0.5 * y + 1.0).sin()
                + 100.0 * (1.05 * x + 0.9 * y + 2.0).sin()) as f32
        };
        let left = GrayImage::from_fn(w, h, |i, j| tex(i as f64 + 8.0, j) + hash(i, j, 2) - 0.5);
        let right = GrayImage::from_fn(w, h, |i, j| tex(i as f64 + 8.0 + d, j) + hash(i, j, 3) - 0.5);
        let c = window_ncc(&left, &right, 30, 16, d).unwrap();
        assert!(c > 0.95, "textured windows at the true disparity: ncc {c}");
        let sky_l = GrayImage::from_fn(w, h, |i, j| 2000.0 + 3.0 * hash(i, j, 4));
        let sky_r = GrayImage::from_fn(w, h, |i, j| 2000.0 + 3.0 * hash(i, j, 5));
        let worst = (8..56).map(|i| window_ncc(&sky_l, &sky_r, i, 16, d).unwrap()).fold(f64::MIN, f64::max);
        assert!(worst < 0.5, "noise windows: largest ncc {worst}");
        assert!(correlates(&left, &right, 30, 16, d, 0.5), "a textured match is a peak along the row");
        // A gradient (the sky) under noise: raw, its windows would correlate about alike at every
        // disparity; less their planes they are noise, and at most 1 in 1000 of its pixels and
        // disparities passes.
        for (slope, seeds) in [(20.0, (6, 7)), (0.4, (8, 9)), (0.15, (10, 11))] {
            let grad = |i: usize, j: usize, seed: u64| {
                2000.0 + slope * j as f32 + 0.3 * slope * i as f32 + 3.0 * (hash(i, j, seed) - 0.5)
            };
            let grad_l = GrayImage::from_fn(w, h, |i, j| grad(i, j, seeds.0));
            let grad_r = GrayImage::from_fn(w, h, |i, j| grad(i, j, seeds.1));
            let c = window_ncc(&grad_l, &grad_r, 30, 16, d).unwrap();
            assert!(c.abs() < 0.5, "slope {slope}: a gradient's windows less their planes correlate by {c}");
            let mut passed = 0;
            for i in 8..56 {
                for j in 4..28 {
                    for k in 1..8 {
                        passed += usize::from(correlates(&grad_l, &grad_r, i, j, k as f64 + 0.25, 0.5));
                    }
                }
            }
            // Raw windows let 754 of these through at slope 0.4 (the sky of quick seed 7).
            assert!(passed * 1000 <= 48 * 24 * 7, "slope {slope}: {passed} of {} noise matches passed", 48 * 24 * 7);
        }
        assert!(!correlates(&sky_l, &sky_r, 30, 16, d, 0.5));
        // Windows that leave an image or are flat give nothing.
        assert!(window_ncc(&left, &right, 2, 16, d).is_none());
        let flat = GrayImage::from_fn(w, h, |_, _| 5.0);
        assert!(window_ncc(&flat, &flat, 30, 16, 1.0).is_none());
    }
}
