//! Matching one image's points in another: a correlation search over the pixels where each
//! point can appear (the epipolar band, or a window round a predicted position), least-squares
//! matching to subpixel from the correlation peak, and the left–right check (the match, searched
//! back in the first image the same way, must land on the point it came from).

use camera::{CameraModel, GrayImage, ImageSize, Interpolation};
use nalgebra::{Matrix2, Point2};
use serde::{Deserialize, Serialize};

use crate::epipolar::{DepthRange, OrientationUncertainty, epipolar_segment, focal_px};
use crate::lsm::{LsmConfig, LsmFailure, LsmMatch, least_squares_match};
use crate::ncc::{NccPeak, Template, pixels_near_polyline, search};

/// Settings of area-based matching.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MatchConfig {
    /// Half-size of the correlation template, pixels.
    pub ncc_radius_px: usize,
    /// Smallest correlation accepted at the search peak.
    pub min_ncc: f64,
    /// The runner-up (farther than `exclusion_px` from the peak) must score at least this much
    /// below the peak, else the match is ambiguous.
    pub min_ncc_margin: f64,
    /// Runner-up exclusion radius about the peak, pixels.
    pub exclusion_px: usize,
    /// Least-squares matching.
    pub lsm: LsmConfig,
    /// Distances along the first image's ray searched, metres.
    pub depth: DepthRange,
    /// Uncertainty of the relative orientation of the two images.
    pub uncertainty: OrientationUncertainty,
    /// Half-width of the search band, in σ of the predicted displacement.
    pub band_sigmas: f64,
    /// The band is at least this wide on each side, pixels.
    pub min_band_px: f64,
    /// A band wider than this on each side is not searched (the prediction is too uncertain; use
    /// view synthesis), pixels.
    pub max_band_px: f64,
    /// Points of the epipolar polyline.
    pub epipolar_steps: usize,
    /// The back-matched point must land within this of the original, pixels.
    pub left_right_tolerance_px: f64,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            ncc_radius_px: 5,
            min_ncc: 0.75,
            min_ncc_margin: 0.03,
            exclusion_px: 3,
            lsm: LsmConfig::default(),
            depth: DepthRange::default(),
            uncertainty: OrientationUncertainty { position_sigma_m: 0.005, attitude_sigma_rad: 0.001 },
            band_sigmas: 3.0,
            min_band_px: 1.5,
            max_band_px: 40.0,
            epipolar_steps: 96,
            left_right_tolerance_px: 1.0,
        }
    }
}

/// Why a point found no match.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Rejection {
    /// Its search region lies outside the other image (or the template leaves its own).
    NoSearchRegion,
    /// The search band is wider than `max_band_px`.
    TooUncertain,
    /// The correlation peak is below `min_ncc`.
    LowCorrelation,
    /// A second peak scores nearly as high.
    Ambiguous,
    /// Least-squares matching failed.
    Lsm(LsmFailure),
    /// The left–right check failed.
    LeftRight,
    /// The match disagrees with the relative pose of the other matches of its pair (cross-site),
    /// or its pair has too few consistent matches.
    Inconsistent,
}

/// A matched point pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointMatch {
    /// Index of the point in the list given for image A.
    pub index_a: usize,
    /// The point in A, `(sample, line)`.
    pub pixel_a: Point2<f64>,
    /// Its match in B, `(sample, line)`, from least-squares matching.
    pub pixel_b: Point2<f64>,
    /// Precision of `pixel_b` (LSM error ellipse semi-major axis), pixels.
    pub sigma_px: f64,
    /// Correlation at the search peak.
    pub ncc: f64,
    /// Correlation of the least-squares fit.
    pub lsm_ncc: f64,
    /// The fitted affine map (offsets in A → offsets in B).
    pub affine: Matrix2<f64>,
}

/// Counts of rejections by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RejectionCounts {
    /// See [`Rejection::NoSearchRegion`].
    pub no_search_region: usize,
    /// See [`Rejection::TooUncertain`].
    pub too_uncertain: usize,
    /// See [`Rejection::LowCorrelation`].
    pub low_correlation: usize,
    /// See [`Rejection::Ambiguous`].
    pub ambiguous: usize,
    /// See [`Rejection::Lsm`].
    pub lsm: usize,
    /// See [`Rejection::LeftRight`].
    pub left_right: usize,
    /// See [`Rejection::Inconsistent`].
    #[serde(default)]
    pub inconsistent: usize,
}

impl RejectionCounts {
    /// Adds one rejection.
    pub fn add(&mut self, r: Rejection) {
        match r {
            Rejection::NoSearchRegion => self.no_search_region += 1,
            Rejection::TooUncertain => self.too_uncertain += 1,
            Rejection::LowCorrelation => self.low_correlation += 1,
            Rejection::Ambiguous => self.ambiguous += 1,
            Rejection::Lsm(_) => self.lsm += 1,
            Rejection::LeftRight => self.left_right += 1,
            Rejection::Inconsistent => self.inconsistent += 1,
        }
    }

    /// All rejections.
    pub fn total(&self) -> usize {
        self.no_search_region
            + self.too_uncertain
            + self.low_correlation
            + self.ambiguous
            + self.lsm
            + self.left_right
            + self.inconsistent
    }
}

/// The matches of one image pair and what was rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct PairMatches {
    /// Points of A tried.
    pub candidates: usize,
    /// Accepted matches.
    pub matches: Vec<PointMatch>,
    /// Rejections by reason.
    pub rejected: RejectionCounts,
}

impl PairMatches {
    /// Median LSM precision of the accepted matches, pixels (`None` without matches).
    pub fn median_sigma_px(&self) -> Option<f64> {
        let mut s: Vec<f64> = self.matches.iter().map(|m| m.sigma_px).collect();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied()
    }
}

/// Where to search for one point in the other image.
#[derive(Debug, Clone, PartialEq)]
pub enum SearchRegion {
    /// Pixels within `half_width_px` of a polyline (an epipolar segment).
    Band {
        /// The polyline.
        points: Vec<Point2<f64>>,
        /// Half-width, pixels.
        half_width_px: f64,
    },
    /// A square window of `±half_size_px` round a predicted position.
    Window {
        /// The predicted position.
        centre: Point2<f64>,
        /// Half-size, pixels.
        half_size_px: f64,
    },
}

impl SearchRegion {
    /// The integer pixels of the region at which a template of radius `r` fits inside `size`.
    pub fn pixels(&self, size: ImageSize, r: usize) -> Vec<(usize, usize)> {
        match self {
            Self::Band { points, half_width_px } => {
                pixels_near_polyline(points, *half_width_px, size.width, size.height, r)
            }
            Self::Window { centre, half_size_px } => {
                let (lo_x, hi_x) = (r as f64, size.width as f64 - 1.0 - r as f64);
                let (lo_y, hi_y) = (r as f64, size.height as f64 - 1.0 - r as f64);
                if !(centre.x.is_finite() && centre.y.is_finite() && half_size_px.is_finite())
                    || hi_x < lo_x
                    || hi_y < lo_y
                {
                    return Vec::new();
                }
                let x0 = (centre.x - half_size_px).max(lo_x).ceil();
                let x1 = (centre.x + half_size_px).min(hi_x).floor();
                let y0 = (centre.y - half_size_px).max(lo_y).ceil();
                let y1 = (centre.y + half_size_px).min(hi_y).floor();
                if x0 > x1 || y0 > y1 {
                    return Vec::new();
                }
                let mut out = Vec::new();
                for y in (y0 as usize)..=(y1 as usize) {
                    for x in (x0 as usize)..=(x1 as usize) {
                        out.push((x, y));
                    }
                }
                out
            }
        }
    }
}

/// The correlation search of one point `p` of `image_a` over `region` of `image_b`, with `a0` the
/// predicted affine map of offsets (A → B; identity for a stereo pair): the template is A's patch
/// resampled onto B's grid, `A(p + a0⁻¹ u)`; the peak must reach `min_ncc` and beat the runner-up
/// by `min_ncc_margin`.
pub fn correlate(
    image_a: &GrayImage,
    p: &Point2<f64>,
    image_b: &GrayImage,
    region: &SearchRegion,
    a0: &Matrix2<f64>,
    config: &MatchConfig,
) -> Result<NccPeak, Rejection> {
    let r = config.ncc_radius_px;
    let m = a0.try_inverse().ok_or(Rejection::NoSearchRegion)?;
    let template = Template::sample(image_a, p, r, &m, Interpolation::Bilinear).ok_or(Rejection::NoSearchRegion)?;
    let pixels = region.pixels(ImageSize::new(image_b.width(), image_b.height()), r);
    let peak = search(&template, image_b, &pixels, config.exclusion_px).ok_or(Rejection::NoSearchRegion)?;
    if peak.ncc < config.min_ncc {
        return Err(Rejection::LowCorrelation);
    }
    if peak.second_ncc > peak.ncc - config.min_ncc_margin {
        return Err(Rejection::Ambiguous);
    }
    Ok(peak)
}

/// A correlation-plus-LSM match of one point `p` of `image_a` over `region` of `image_b`, with
/// `a0` the predicted affine map of offsets (A → B; identity for a stereo pair).
pub fn match_point(
    image_a: &GrayImage,
    p: &Point2<f64>,
    image_b: &GrayImage,
    region: &SearchRegion,
    a0: &Matrix2<f64>,
    config: &MatchConfig,
) -> Result<(NccPeak, LsmMatch), Rejection> {
    let peak = correlate(image_a, p, image_b, region, a0, config)?;
    let lsm = least_squares_match(image_a, p, image_b, &peak.position, a0, &config.lsm).map_err(Rejection::Lsm)?;
    Ok((peak, lsm))
}

/// [`match_point`] followed by the left–right check: the match is searched back in A over the
/// region `back` gives for it (with the inverse of the fitted affine map) and must land within
/// `left_right_tolerance_px` of `p`. The one search loop of epipolar and cross-site matching.
pub fn match_point_checked(
    image_a: &GrayImage,
    p: &Point2<f64>,
    image_b: &GrayImage,
    region: &SearchRegion,
    a0: &Matrix2<f64>,
    back: impl FnOnce(&Point2<f64>) -> Result<SearchRegion, Rejection>,
    config: &MatchConfig,
) -> Result<(NccPeak, LsmMatch), Rejection> {
    let (peak, lsm) = match_point(image_a, p, image_b, region, a0, config)?;
    let back_region = back(&lsm.position)?;
    let inv = lsm.affine.try_inverse().ok_or(Rejection::LeftRight)?;
    let (_, back_lsm) =
        match_point(image_b, &lsm.position, image_a, &back_region, &inv, config).map_err(|_| Rejection::LeftRight)?;
    if (back_lsm.position - p).norm() > config.left_right_tolerance_px {
        return Err(Rejection::LeftRight);
    }
    Ok((peak, lsm))
}

impl PointMatch {
    /// The match of point `index_a` at `pixel_a` from its correlation peak and LSM fit.
    pub fn new(index_a: usize, pixel_a: Point2<f64>, peak: &NccPeak, lsm: &LsmMatch) -> Self {
        Self {
            index_a,
            pixel_a,
            pixel_b: lsm.position,
            sigma_px: lsm.sigma_px,
            ncc: peak.ncc,
            lsm_ncc: lsm.ncc,
            affine: lsm.affine,
        }
    }
}

/// Inputs of one image for matching: its pixels and its camera model in the frame shared with
/// the other image.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The image.
    pub image: &'a GrayImage,
    /// Its camera model in the common frame.
    pub model: &'a CameraModel,
}

impl View<'_> {
    fn size(&self) -> ImageSize {
        ImageSize::new(self.image.width(), self.image.height())
    }
}

/// The epipolar search region in `to` of pixel `p` of `from`, or why there is none.
pub fn epipolar_region(
    from: &View<'_>,
    to: &View<'_>,
    p: &Point2<f64>,
    config: &MatchConfig,
) -> Result<SearchRegion, Rejection> {
    let seg =
        epipolar_segment(from.model, to.model, p, &config.depth, to.size(), config.epipolar_steps, config.max_band_px)
            .ok_or(Rejection::NoSearchRegion)?;
    let nearest = seg.ranges_b_m.iter().copied().fold(f64::INFINITY, f64::min);
    if seg.points.is_empty() || !nearest.is_finite() {
        return Err(Rejection::NoSearchRegion);
    }
    let f = focal_px(to.model).ok_or(Rejection::NoSearchRegion)?;
    let half = (config.band_sigmas * config.uncertainty.sigma_px(f, nearest)).max(config.min_band_px);
    if half > config.max_band_px {
        return Err(Rejection::TooUncertain);
    }
    Ok(SearchRegion::Band { points: seg.points, half_width_px: half })
}

/// Matches `points_a` of view A in view B along their epipolar segments, with the left–right
/// check (each match searched back along its own epipolar segment in A).
pub fn match_epipolar(a: &View<'_>, b: &View<'_>, points_a: &[Point2<f64>], config: &MatchConfig) -> PairMatches {
    let mut out = PairMatches { candidates: points_a.len(), ..PairMatches::default() };
    let id = Matrix2::identity();
    for (index_a, p) in points_a.iter().enumerate() {
        let result = epipolar_region(a, b, p, config).and_then(|region| {
            match_point_checked(a.image, p, b.image, &region, &id, |q| epipolar_region(b, a, q, config), config)
        });
        match result {
            Ok((peak, lsm)) => out.matches.push(PointMatch::new(index_a, *p, &peak, &lsm)),
            Err(r) => out.rejected.add(r),
        }
    }
    out
}
