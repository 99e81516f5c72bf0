//! A cylindrical panoramic mosaic about the mast, and the discrepancy across its seams.
//!
//! Mosaic pixel `(col, row)` looks from the mast pivot `O` along azimuth
//! `az = az_min + (col + ½)·δ` (clockwise from north) and elevation `el = el_max − (row + ½)·δ`:
//! `u = (cos el cos az, cos el sin az, −sin el)` in the common frame (X north, Y east, Z down).
//! The ray meets the DTM at `P` (or, where the DTM has no height, the point at
//! [`MosaicConfig::far_range_m`]); every image whose model projects `P` inside its frame
//! contributes with a feathering weight (the distance to its nearest border), so seams are
//! blended. Because `P` is the ground point, the cameras' offsets from the pivot cause no parallax
//! where the DTM is right. The seam discrepancy between two overlapping images is the translation
//! (Lucas–Kanade, after a gain/offset match) that best aligns their two renderings over the
//! overlap, in mosaic pixels. Derivation: `docs/notes/mapping.md` §6.

use camera::GrayImage;
use nalgebra::Vector3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::dtm::Dtm;
use crate::error::{MappingError, Result};
use crate::ortho::View;

/// Options of [`cylindrical_mosaic`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MosaicConfig {
    /// Angular size of a mosaic pixel, radians.
    pub pixel_rad: f64,
    /// First azimuth, radians clockwise from north.
    pub az_min_rad: f64,
    /// Azimuth span, radians.
    pub az_span_rad: f64,
    /// Top elevation, radians (positive up).
    pub el_max_rad: f64,
    /// Bottom elevation, radians.
    pub el_min_rad: f64,
    /// Range used where the ray meets no DTM cell, metres.
    pub far_range_m: f64,
    /// Overlaps of fewer mosaic pixels are not measured.
    pub min_overlap_px: usize,
}

impl Default for MosaicConfig {
    fn default() -> Self {
        Self {
            pixel_rad: 0.003,
            az_min_rad: 0.0,
            az_span_rad: std::f64::consts::TAU,
            el_max_rad: 0.0,
            el_min_rad: -70f64.to_radians(),
            far_range_m: 1000.0,
            min_overlap_px: 200,
        }
    }
}

/// The mismatch across one seam.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Seam {
    /// The two views (indices into the input).
    pub views: (usize, usize),
    /// Mosaic pixels both see.
    pub overlap_px: usize,
    /// The aligning shift (columns, rows), mosaic pixels.
    pub shift_px: (f64, f64),
    /// The brightness step across the overlap before the views' gains: the ratio of the two
    /// views' mean values over it, less 1.
    #[serde(default)]
    pub brightness_step_raw: f64,
    /// The same after the gains ([`Mosaic::gains`]), as the blend sees it.
    #[serde(default)]
    pub brightness_step: f64,
}

/// A mosaic and its seams.
#[derive(Debug, Clone)]
pub struct Mosaic {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Blended values (NaN where no image sees).
    pub data: Vec<f32>,
    /// Every measured seam.
    pub seams: Vec<Seam>,
    /// The gain each view's values were multiplied by before blending ([`gain_compensation`]).
    pub gains: Vec<f64>,
}

impl Mosaic {
    /// RMS of the seam shifts' lengths, pixels (`None` without seams).
    pub fn seam_rms_px(&self) -> Option<f64> {
        (!self.seams.is_empty()).then(|| {
            (self.seams.iter().map(|s| s.shift_px.0.powi(2) + s.shift_px.1.powi(2)).sum::<f64>()
                / self.seams.len() as f64)
                .sqrt()
        })
    }

    /// RMS of the seams' brightness steps after (`compensated`) or before the gains (`None`
    /// without seams).
    pub fn brightness_step_rms(&self, compensated: bool) -> Option<f64> {
        (!self.seams.is_empty()).then(|| {
            let step = |s: &Seam| if compensated { s.brightness_step } else { s.brightness_step_raw };
            (self.seams.iter().map(|s| step(s).powi(2)).sum::<f64>() / self.seams.len() as f64).sqrt()
        })
    }
}

/// What bounds a ray's search of a DTM: its highest height and its outer range from its centre.
#[derive(Debug, Clone, Copy)]
struct DtmBounds {
    top_m: f64,
    centre_ne_m: (f64, f64),
    outer_range_m: f64,
}

impl DtmBounds {
    fn of(dtm: &Dtm) -> Self {
        let top_m = dtm
            .levels
            .iter()
            .flat_map(|l| l.raster.data.iter())
            .filter(|h| h.is_finite())
            .fold(f64::NEG_INFINITY, |m, &h| m.max(f64::from(h)));
        let outer_range_m = dtm.levels.iter().map(|l| l.outer_range_m).fold(0.0, f64::max);
        Self { top_m, centre_ne_m: dtm.centre_ne_m, outer_range_m }
    }

    /// The stretch `[t0, t1]` of the ray `o + t u` (from `t_min`, before `far`) that can meet the
    /// DTM: from where it comes down to the highest height, to where it leaves the outer range.
    fn stretch(&self, o: &Vector3<f64>, u: &Vector3<f64>, t_min: f64, far: f64) -> Option<(f64, f64)> {
        if !self.top_m.is_finite() {
            return None;
        }
        let up0 = -o.z;
        let t0 = if up0 > self.top_m {
            // Above every height: a ray that does not descend (z is down) never meets the DTM, one
            // that does meets it no sooner than where it comes down to the highest height.
            if u.z <= 0.0 {
                return None;
            }
            ((up0 - self.top_m) / u.z).max(t_min)
        } else {
            t_min
        };
        // Horizontal distance from the centre grows at most at |u_h| per unit t.
        let (dn, de) = (o.x - self.centre_ne_m.0, o.y - self.centre_ne_m.1);
        let uh = u.x.hypot(u.y);
        let t1 = if uh > 1e-12 { (self.outer_range_m + dn.hypot(de)) / uh } else { far };
        (t0 < t1.min(far)).then_some((t0, t1.min(far)))
    }
}

/// The cone from a view's centre that holds every ray of its frame: its axis (the ray of the
/// image centre) and the cosine of its half-angle (the widest border ray, plus 1°). A point
/// outside the cone cannot project inside the frame, so the view is not tried there.
#[derive(Debug, Clone, Copy)]
struct ViewCone {
    centre: Vector3<f64>,
    axis: Vector3<f64>,
    cos_half: f64,
}

impl ViewCone {
    fn of(v: &View<'_>) -> Option<Self> {
        let (w, h) = (v.image.width() as f64, v.image.height() as f64);
        let axis = v.model.unproject(&nalgebra::Point2::new(0.5 * (w - 1.0), 0.5 * (h - 1.0))).ok()?.direction;
        let mut widest = 0.0f64;
        let n = 16;
        for k in 0..=n {
            let f = f64::from(k) / f64::from(n);
            for (x, y) in
                [(f * (w - 1.0), 0.0), (f * (w - 1.0), h - 1.0), (0.0, f * (h - 1.0)), (w - 1.0, f * (h - 1.0))]
            {
                let d = v.model.unproject(&nalgebra::Point2::new(x, y)).ok()?.direction;
                widest = widest.max(d.angle(&axis));
            }
        }
        let half = widest + 1f64.to_radians();
        // A frame wider than a half-space gets no cone (every point is tried).
        (half < std::f64::consts::FRAC_PI_2).then(|| Self { centre: v.model.centre(), axis, cos_half: half.cos() })
    }

    fn holds(&self, p: &Vector3<f64>) -> bool {
        let d = p - self.centre;
        d.dot(&self.axis) >= self.cos_half * d.norm()
    }
}

/// Where the ray from `o` along `u` first goes below the DTM (marching from where it can first
/// meet it, then bisection).
fn hit_dtm(dtm: &Dtm, bounds: &DtmBounds, o: &Vector3<f64>, u: &Vector3<f64>, far: f64) -> Option<Vector3<f64>> {
    let below = |t: f64| -> Option<bool> {
        let q = o + t * u;
        dtm.height_at(q.x, q.y).map(|h| -q.z <= h)
    };
    let (start, far) = bounds.stretch(o, u, 0.3, far)?;
    let mut t = start;
    let mut prev = t;
    while t < far {
        if below(t) == Some(true) {
            let (mut a, mut b) = (prev, t);
            for _ in 0..20 {
                let m = 0.5 * (a + b);
                if below(m) == Some(true) { b = m } else { a = m }
            }
            return Some(o + b * u);
        }
        prev = t;
        t += (0.005 * t).max(0.01);
    }
    None
}

/// The cylindrical mosaic of `views` about the mast pivot `pivot` (common frame), projected on the
/// DTM where it has heights.
pub fn cylindrical_mosaic(
    pivot: &Vector3<f64>,
    views: &[View<'_>],
    dtm: Option<&Dtm>,
    config: &MosaicConfig,
) -> Result<Mosaic> {
    if views.is_empty() {
        return Err(MappingError::TooFew { what: "images for the mosaic", found: 0, needed: 1 });
    }
    if !(config.pixel_rad > 1e-5 && config.el_max_rad > config.el_min_rad && config.az_span_rad > 0.0) {
        return Err(MappingError::BadParameter {
            name: "mosaic pixel size",
            value: config.pixel_rad,
            range: "> 1e-5 rad, el_max > el_min",
        });
    }
    let width = (config.az_span_rad / config.pixel_rad).ceil() as usize;
    let height = ((config.el_max_rad - config.el_min_rad) / config.pixel_rad).ceil() as usize;
    if width * height > 50_000_000 {
        return Err(MappingError::BadParameter {
            name: "mosaic pixel size",
            value: config.pixel_rad,
            range: "at most 5e7 pixels",
        });
    }
    let bounds = dtm.map(DtmBounds::of);
    let cones: Vec<Option<ViewCone>> = views.iter().map(ViewCone::of).collect();
    // Per mosaic pixel: each view's (value, weight), sparse.
    let samples: Vec<Vec<(u16, f32, f32)>> = (0..width * height)
        .into_par_iter()
        .map(|k| {
            let (col, row) = (k % width, k / width);
            let az = config.az_min_rad + (col as f64 + 0.5) * config.pixel_rad;
            let el = config.el_max_rad - (row as f64 + 0.5) * config.pixel_rad;
            let u = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
            let p = dtm
                .zip(bounds.as_ref())
                .and_then(|(d, b)| hit_dtm(d, b, pivot, &u, config.far_range_m))
                .unwrap_or(pivot + config.far_range_m * u);
            let mut out = Vec::new();
            for (vi, (v, cone)) in views.iter().zip(&cones).enumerate() {
                // Inside the view's cone (under 90°) the point is in front of the camera.
                if cone.is_some_and(|c| !c.holds(&p)) {
                    continue;
                }
                let Ok(px) = v.model.project(&p) else { continue };
                let (w, h) = (v.image.width() as f64, v.image.height() as f64);
                let edge = px.x.min(px.y).min(w - 1.0 - px.x).min(h - 1.0 - px.y);
                if edge <= 0.0
                    || (cone.is_none()
                        && (p - v.model.centre()).dot(&(v.model.unproject(&px).map(|r| r.direction).unwrap_or(u)))
                            <= 0.0)
                {
                    continue;
                }
                if let Some(value) = v.image.sample_bilinear(px.x, px.y) {
                    out.push((vi as u16, value as f32, edge as f32));
                }
            }
            out
        })
        .collect();
    let gains = gain_compensation(&samples, views.len());
    let data: Vec<f32> = samples
        .iter()
        .map(|s| {
            let sw: f32 = s.iter().map(|x| x.2).sum();
            if sw > 0.0 {
                s.iter().map(|x| x.1 * gains[usize::from(x.0)] as f32 * x.2).sum::<f32>() / sw
            } else {
                f32::NAN
            }
        })
        .collect();
    // Seams: every pair of views that overlap, counted in one pass over the pixels.
    // Per pair: (pixels, [first col, last col + 1, first row, last row + 1]).
    let mut overlaps: std::collections::BTreeMap<(usize, usize), (usize, [usize; 4])> =
        std::collections::BTreeMap::new();
    for (k, s) in samples.iter().enumerate() {
        let (col, row) = (k % width, k / width);
        for (i, x) in s.iter().enumerate() {
            for y in &s[i + 1..] {
                let (a, b) = (usize::from(x.0.min(y.0)), usize::from(x.0.max(y.0)));
                let e = overlaps.entry((a, b)).or_insert((0, [col, col + 1, row, row + 1]));
                e.0 += 1;
                e.1 = [e.1[0].min(col), e.1[1].max(col + 1), e.1[2].min(row), e.1[3].max(row + 1)];
            }
        }
    }
    let pick = |vi: usize| -> Vec<f32> {
        samples.iter().map(|s| s.iter().find(|x| usize::from(x.0) == vi).map_or(f32::NAN, |x| x.1)).collect()
    };
    let mut seams = Vec::new();
    for (&(a, b), &(overlap, bbox)) in &overlaps {
        if overlap < config.min_overlap_px {
            continue;
        }
        let (ia, ib) = (pick(a), pick(b));
        let m = ALIGN_MARGIN_PX;
        let bbox = [bbox[0].saturating_sub(m), bbox[1] + m, bbox[2].saturating_sub(m), bbox[3] + m];
        if let Some(shift) = align_within(&ia, &ib, width, height, bbox) {
            let (sa, sb) = ia
                .iter()
                .zip(&ib)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .fold((0.0, 0.0), |(sa, sb), (x, y)| (sa + f64::from(*x), sb + f64::from(*y)));
            let (raw, step) = if sa > 0.0 && sb > 0.0 {
                (sa / sb - 1.0, (gains[a] * sa) / (gains[b] * sb) - 1.0)
            } else {
                (0.0, 0.0)
            };
            seams.push(Seam {
                views: (a, b),
                overlap_px: overlap,
                shift_px: shift,
                brightness_step_raw: raw,
                brightness_step: step,
            });
        }
    }
    Ok(Mosaic { width, height, data, seams, gains })
}

/// σ of a view's gain about 1 in [`gain_compensation`]. Brown and Lowe take 0.1, for a camera
/// whose exposure changes little across a panorama. A rover's auto-exposure sets each frame by its
/// own brightest pixels, and a frame with sky in it is exposed for the sky: across the quick
/// scenario's landing-site panorama the views' means over the same ground differ by up to 1.85×
/// (`mosaic_brightness_step_raw` 0.85). With 0.1 the prior held a 10 % step at those seams; with 1
/// it only anchors the panorama's overall level, which the overlaps cannot see.
const GAIN_SIGMA: f64 = 1.0;

/// σ of the mean intensity difference across an overlap, as a share of the mean intensity
/// (Brown and Lowe's 10 grey levels of 255).
const INTENSITY_SIGMA: f64 = 0.04;

/// Per-view gains that bring overlapping views to the same brightness (Brown and Lowe 2007,
/// "Automatic panoramic image stitching", §6): the gains `g` minimise
/// `Σ_pairs N_ab (g_a Ī_ab − g_b Ī_ba)² / σ_N² + Σ_v N_v (g_v − 1)² / σ_g²`, with `N_ab` the pixels
/// views `a` and `b` share, `Ī_ab` the mean of `a` over them and `N_v` the shared pixels of `v`
/// ([`GAIN_SIGMA`], [`INTENSITY_SIGMA`] of the mean intensity). Each image's own exposure (an
/// auto-exposure, a different part of the sky in the frame) otherwise shows as a step at its
/// edges that feathering only softens. Views that share nothing keep a gain of 1; a singular
/// system (never, with the prior) leaves every gain at 1.
pub fn gain_compensation(samples: &[Vec<(u16, f32, f32)>], views: usize) -> Vec<f64> {
    let mut pairs: std::collections::BTreeMap<(usize, usize), (f64, f64, f64)> = std::collections::BTreeMap::new();
    let (mut sum, mut n) = (0.0, 0.0);
    for s in samples {
        for (i, x) in s.iter().enumerate() {
            sum += f64::from(x.1);
            n += 1.0;
            for y in &s[i + 1..] {
                let (a, b) = if x.0 < y.0 { (x, y) } else { (y, x) };
                let e = pairs.entry((usize::from(a.0), usize::from(b.0))).or_insert((0.0, 0.0, 0.0));
                e.0 += 1.0;
                e.1 += f64::from(a.1);
                e.2 += f64::from(b.1);
            }
        }
    }
    let mean = if n > 0.0 { sum / n } else { 0.0 };
    if views == 0 || !(mean.is_finite() && mean > 0.0) {
        return vec![1.0; views];
    }
    let (sn2, sg2) = ((INTENSITY_SIGMA * mean).powi(2), GAIN_SIGMA.powi(2));
    let mut h = nalgebra::DMatrix::<f64>::zeros(views, views);
    let mut rhs = nalgebra::DVector::<f64>::zeros(views);
    for (&(a, b), &(count, sa, sb)) in &pairs {
        if a >= views || b >= views {
            continue;
        }
        let (ma, mb) = (sa / count, sb / count);
        // Residual g_a m_a − g_b m_b, weight count / σ_N².
        let w = count / sn2;
        h[(a, a)] += w * ma * ma;
        h[(b, b)] += w * mb * mb;
        h[(a, b)] -= w * ma * mb;
        h[(b, a)] -= w * ma * mb;
        // The prior on each gain, weighted by the pixels it shares.
        for v in [a, b] {
            h[(v, v)] += count / sg2;
            rhs[v] += count / sg2;
        }
    }
    for v in 0..views {
        if h[(v, v)] == 0.0 {
            h[(v, v)] = 1.0;
            rhs[v] = 1.0;
        }
    }
    match h.cholesky() {
        Some(c) => {
            let g = c.solve(&rhs);
            if g.iter().all(|x| x.is_finite() && *x > 0.0) { g.iter().copied().collect() } else { vec![1.0; views] }
        }
        None => vec![1.0; views],
    }
}

/// The translation that aligns `b` to `a` over their common support (Lucas–Kanade with a
/// gain/offset match, three iterations), pixels.
pub fn align(a: &[f32], b: &[f32], width: usize, height: usize) -> Option<(f64, f64)> {
    align_within(a, b, width, height, [0, width, 0, height])
}

/// Margin kept around an overlap's bounding box when aligning, pixels (a seam shifted further is
/// measured on the pixels this margin reaches).
const ALIGN_MARGIN_PX: usize = 16;

/// [`align`] over the columns `[c0, c1)` and rows `[r0, r1)` only (an overlap's bounding box and
/// a margin: no pixel outside has both images).
fn align_within(a: &[f32], b: &[f32], width: usize, height: usize, bbox: [usize; 4]) -> Option<(f64, f64)> {
    let [c0, c1, r0, r1] = bbox;
    let at = |img: &[f32], x: f64, y: f64| -> Option<f64> {
        let (x0, y0) = (x.floor(), y.floor());
        if x0 < 0.0 || y0 < 0.0 || x0 as usize + 1 >= width || y0 as usize + 1 >= height {
            return None;
        }
        let (i, j) = (x0 as usize, y0 as usize);
        let (fx, fy) = (x - x0, y - y0);
        let v = |i: usize, j: usize| f64::from(img[j * width + i]);
        let s = (1.0 - fx) * (1.0 - fy) * v(i, j)
            + fx * (1.0 - fy) * v(i + 1, j)
            + (1.0 - fx) * fy * v(i, j + 1)
            + fx * fy * v(i + 1, j + 1);
        s.is_finite().then_some(s)
    };
    let (mut dx, mut dy) = (0.0, 0.0);
    for _ in 0..5 {
        // Pixels where a, its gradient and the shifted b are all defined.
        let mut rows = Vec::new();
        for j in r0.max(1)..r1.min(height - 1) {
            for i in c0.max(1)..c1.min(width - 1) {
                let (x, y) = (i as f64, j as f64);
                let (Some(c), Some(l), Some(r), Some(u), Some(d)) =
                    (at(a, x, y), at(a, x - 1.0, y), at(a, x + 1.0, y), at(a, x, y - 1.0), at(a, x, y + 1.0))
                else {
                    continue;
                };
                let Some(bv) = at(b, x + dx, y + dy) else { continue };
                rows.push((c, 0.5 * (r - l), 0.5 * (d - u), bv));
            }
        }
        if rows.len() < 50 {
            return None;
        }
        let n = rows.len() as f64;
        let (ma, mb) = (rows.iter().map(|r| r.0).sum::<f64>() / n, rows.iter().map(|r| r.3).sum::<f64>() / n);
        let sa = (rows.iter().map(|r| (r.0 - ma).powi(2)).sum::<f64>() / n).sqrt();
        let sb = (rows.iter().map(|r| (r.3 - mb).powi(2)).sum::<f64>() / n).sqrt();
        if sa < 1e-9 || sb < 1e-9 {
            return None;
        }
        // b(x + δ) ≈ a(x) after the gain match: a(x) − b̃(x + d) ≈ ∇a · (d − δ)... solve for the step.
        let (mut gxx, mut gxy, mut gyy, mut ex, mut ey) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(c, gx, gy, bv) in &rows {
            let bt = ma + (bv - mb) * sa / sb;
            let e = bt - c;
            gxx += gx * gx;
            gxy += gx * gy;
            gyy += gy * gy;
            ex += gx * e;
            ey += gy * e;
        }
        let det = gxx * gyy - gxy * gxy;
        if det <= 1e-12 {
            return None;
        }
        // b(x + dx) = a(x + dx − s) for b shifted by s: e ≈ ∇a·(dx − s); the step drives e to 0.
        let sx = (gyy * ex - gxy * ey) / det;
        let sy = (gxx * ey - gxy * ex) / det;
        dx -= sx;
        dy -= sy;
        if sx.hypot(sy) < 1e-3 {
            break;
        }
    }
    Some((dx, dy))
}

/// Copies a mosaic into a [`GrayImage`] (NaN kept).
pub fn to_gray(m: &Mosaic) -> Result<GrayImage> {
    Ok(GrayImage::from_vec(m.width, m.height, m.data.clone())?)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn align_recovers_a_known_shift() {
        let (w, h) = (60, 40);
        let f = |x: f64, y: f64| (0.3 * x).sin() * (0.21 * y).cos() + 0.5 * (0.13 * x + 0.17 * y).sin();
        let a: Vec<f32> = (0..w * h).map(|k| f((k % w) as f64, (k / w) as f64) as f32).collect();
        // b(x) = 2·a(x − s) + 0.1 with s = (0.4, −0.25): b(x + s) = a(x) up to gain and offset.
        let b: Vec<f32> =
            (0..w * h).map(|k| (2.0 * f((k % w) as f64 - 0.4, (k / w) as f64 + 0.25) + 0.1) as f32).collect();
        let (dx, dy) = align(&a, &b, w, h).unwrap();
        assert!((dx - 0.4).abs() < 0.02 && (dy + 0.25).abs() < 0.02, "{dx} {dy}");
    }

    /// Three views in a row whose middle one was exposed brighter (by 25 %, and by 85 % as a frame
    /// exposed for the sky): the gains take the step across each overlap to under 1 % (the prior
    /// leaves `(σ_N / (σ_g m))²` of it), bring the panorama's level within 20 % of the views' own,
    /// and a view that shares nothing keeps 1.
    #[test]
    fn gains_bring_a_brighter_view_to_its_neighbours() {
        for bright in [1.25_f32, 1.85] {
            let mut samples = Vec::new();
            for k in 0..400 {
                let v = 0.2 + 0.001 * f64::from(k % 97);
                let v = v as f32;
                samples.push(vec![(0u16, v, 1.0), (1u16, bright * v, 1.0)]);
                samples.push(vec![(1u16, bright * v, 1.0), (2u16, v, 1.0)]);
                samples.push(vec![(3u16, 2.0 * v, 1.0)]);
            }
            let g = gain_compensation(&samples, 4);
            let step = |a: usize, b: usize| (g[b] * f64::from(bright) / g[a] - 1.0).abs();
            assert!(step(0, 1) < 0.01 && step(2, 1) < 0.01, "{bright}: {g:?}");
            let level = (g[0] + g[1] * f64::from(bright) + g[2]) / (2.0 + f64::from(bright));
            assert!((level - 1.0).abs() < 0.2, "{bright}: level {level}, {g:?}");
            assert!((g[3] - 1.0).abs() < 1e-12, "{g:?}");
        }
    }
}
