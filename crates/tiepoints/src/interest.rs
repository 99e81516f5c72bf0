//! The Förstner interest operator and distinctness filtering.
//!
//! For every pixel the structure tensor (normal matrix of the gradients) over a square window,
//! `N = Σ [gx² gx·gy; gx·gy gy²]`, gives the **weight** `w = det N / tr N` (the inverse of the
//! error ellipse's mean size of a point located there, up to the noise variance) and the
//! **roundness** `q = 4 det N / (tr N)²` (1 for a circular error ellipse, 0 for an edge). A pixel is a
//! candidate where `q ≥ q_min` and `w ≥ weight_factor · mean(w)`, and where `w` is the largest in its
//! `(2r + 1)²` neighbourhood (non-maximum suppression). Its subpixel position is Förstner's
//! junction estimate — the point closest, in the least-squares sense, to all the edge lines through
//! the window's pixels, `N x̂ = Σ g gᵀ p` — or, where that lands outside the window (a blob
//! rather than a junction), the vertex of a parabola fitted to `w` across the maximum.
//! Derivation: `docs/notes/tiepoints.md`.

use camera::{GrayImage, Interpolation};
use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TiepointError};

/// Settings of the Förstner operator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForstnerConfig {
    /// Half-size of the square summation window, pixels (2 → 5 × 5).
    pub window_radius_px: usize,
    /// Smallest roundness `q` accepted (0.5–0.75 in Förstner & Gülch 1987).
    pub q_min: f64,
    /// Smallest weight accepted, as a multiple of the image's mean weight (0.5–1.5).
    pub weight_factor: f64,
    /// Half-size of the non-maximum-suppression neighbourhood, pixels.
    pub nms_radius_px: usize,
    /// Candidates closer than this to the image edge are dropped, pixels.
    pub border_px: usize,
}

impl Default for ForstnerConfig {
    fn default() -> Self {
        Self { window_radius_px: 2, q_min: 0.5, weight_factor: 1.0, nms_radius_px: 3, border_px: 8 }
    }
}

impl ForstnerConfig {
    fn validate(&self) -> Result<()> {
        let bad = |name, value: f64, expected| Err(TiepointError::InvalidConfig { name, value, expected });
        if self.window_radius_px == 0 {
            return bad("window_radius_px", 0.0, "≥ 1");
        }
        if !(0.0..=1.0).contains(&self.q_min) {
            return bad("q_min", self.q_min, "0 ≤ q_min ≤ 1");
        }
        if !(self.weight_factor.is_finite() && self.weight_factor >= 0.0) {
            return bad("weight_factor", self.weight_factor, "finite, ≥ 0");
        }
        if self.nms_radius_px == 0 {
            return bad("nms_radius_px", 0.0, "≥ 1");
        }
        Ok(())
    }
}

/// One interest point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InterestPoint {
    /// Subpixel position `(sample, line)`, JPL convention.
    pub position: Point2<f64>,
    /// Förstner weight `det N / tr N`, in (intensity/pixel)² of the image's scale.
    pub weight: f64,
    /// Roundness `q = 4 det N / (tr N)²`, 0…1.
    pub roundness: f64,
}

/// The per-pixel weight and roundness of an image (row-major, zero where undefined).
#[derive(Debug, Clone, PartialEq)]
pub struct ForstnerMaps {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `w` per pixel.
    pub weight: Vec<f64>,
    /// `q` per pixel.
    pub roundness: Vec<f64>,
    /// `Σ gx²`, `Σ gx gy`, `Σ gy²` per pixel.
    tensor: Vec<[f64; 3]>,
    /// `Σ g gᵀ p` per pixel (right-hand side of the junction estimate), in coordinates relative
    /// to the pixel.
    rhs: Vec<[f64; 2]>,
}

/// Sobel gradients `(gx, gy)` of an image, per pixel (zero on the one-pixel border).
pub fn gradients(image: &GrayImage) -> (Vec<f64>, Vec<f64>) {
    let (w, h) = (image.width(), image.height());
    let d = image.data();
    let mut gx = vec![0.0; w * h];
    let mut gy = vec![0.0; w * h];
    if w < 3 || h < 3 {
        return (gx, gy);
    }
    for j in 1..h - 1 {
        for i in 1..w - 1 {
            let at = |di: isize, dj: isize| f64::from(d[(j as isize + dj) as usize * w + (i as isize + di) as usize]);
            let sx = (at(1, -1) + 2.0 * at(1, 0) + at(1, 1)) - (at(-1, -1) + 2.0 * at(-1, 0) + at(-1, 1));
            let sy = (at(-1, 1) + 2.0 * at(0, 1) + at(1, 1)) - (at(-1, -1) + 2.0 * at(0, -1) + at(1, -1));
            gx[j * w + i] = sx / 8.0;
            gy[j * w + i] = sy / 8.0;
        }
    }
    (gx, gy)
}

/// Box sums of `k` channels over a `(2r + 1)²` window by a summed-area table; zero where the window
/// leaves the image.
fn box_sums<const K: usize>(w: usize, h: usize, r: usize, f: impl Fn(usize, usize) -> [f64; K]) -> Vec<[f64; K]> {
    let stride = w + 1;
    let mut sat = vec![[0.0; K]; (w + 1) * (h + 1)];
    for j in 0..h {
        let mut row = [0.0; K];
        for i in 0..w {
            let v = f(i, j);
            for k in 0..K {
                row[k] += v[k];
                sat[(j + 1) * stride + i + 1][k] = sat[j * stride + i + 1][k] + row[k];
            }
        }
    }
    let mut out = vec![[0.0; K]; w * h];
    if w <= 2 * r || h <= 2 * r {
        return out;
    }
    for j in r..h - r {
        for i in r..w - r {
            let (x0, y0, x1, y1) = (i - r, j - r, i + r + 1, j + r + 1);
            let mut s = [0.0; K];
            for (k, sk) in s.iter_mut().enumerate() {
                *sk = sat[y1 * stride + x1][k] - sat[y0 * stride + x1][k] - sat[y1 * stride + x0][k]
                    + sat[y0 * stride + x0][k];
            }
            out[j * w + i] = s;
        }
    }
    out
}

/// Computes the Förstner weight and roundness of every pixel.
pub fn forstner_maps(image: &GrayImage, window_radius_px: usize) -> Result<ForstnerMaps> {
    let (w, h) = (image.width(), image.height());
    let needed = 2 * window_radius_px + 3;
    if w < needed || h < needed {
        return Err(TiepointError::ImageTooSmall { what: "interest operator input", width: w, height: h, needed });
    }
    let (gx, gy) = gradients(image);
    let r = window_radius_px;
    // Channels: gx², gxgy, gy², and Σ g gᵀ p in absolute coordinates (x, y).
    let sums = box_sums::<5>(w, h, r, |i, j| {
        let (a, b) = (gx[j * w + i], gy[j * w + i]);
        let (a, b) = if a.is_finite() && b.is_finite() { (a, b) } else { (0.0, 0.0) };
        let (x, y) = (i as f64, j as f64);
        let (xx, xy, yy) = (a * a, a * b, b * b);
        [xx, xy, yy, xx * x + xy * y, xy * x + yy * y]
    });
    let mut weight = vec![0.0; w * h];
    let mut roundness = vec![0.0; w * h];
    let mut tensor = vec![[0.0; 3]; w * h];
    let mut rhs = vec![[0.0; 2]; w * h];
    for (k, s) in sums.iter().enumerate() {
        let (xx, xy, yy) = (s[0], s[1], s[2]);
        let tr = xx + yy;
        let det = xx * yy - xy * xy;
        if tr > 0.0 && det > 0.0 {
            weight[k] = det / tr;
            roundness[k] = (4.0 * det / (tr * tr)).min(1.0);
        }
        // Relative to the pixel: Σ g gᵀ (p − p0) = Σ g gᵀ p − N p0.
        let (x0, y0) = ((k % w) as f64, (k / w) as f64);
        tensor[k] = [xx, xy, yy];
        rhs[k] = [s[3] - (xx * x0 + xy * y0), s[4] - (xy * x0 + yy * y0)];
    }
    Ok(ForstnerMaps { width: w, height: h, weight, roundness, tensor, rhs })
}

/// Förstner interest points of an image, strongest first.
pub fn forstner(image: &GrayImage, config: &ForstnerConfig) -> Result<Vec<InterestPoint>> {
    config.validate()?;
    let maps = forstner_maps(image, config.window_radius_px)?;
    Ok(points_from_maps(&maps, config))
}

/// The interest points of precomputed maps (see [`forstner`]).
pub fn points_from_maps(maps: &ForstnerMaps, config: &ForstnerConfig) -> Vec<InterestPoint> {
    let (w, h) = (maps.width, maps.height);
    let valid: Vec<f64> = maps.weight.iter().copied().filter(|v| *v > 0.0).collect();
    if valid.is_empty() {
        return Vec::new();
    }
    let mean = valid.iter().sum::<f64>() / valid.len() as f64;
    let w_min = (config.weight_factor * mean).max(f64::MIN_POSITIVE);
    let border = config.border_px.max(config.window_radius_px + 1).max(1);
    if w <= 2 * border || h <= 2 * border {
        return Vec::new();
    }
    let nr = config.nms_radius_px as isize;
    let mut out = Vec::new();
    for j in border..h - border {
        for i in border..w - border {
            let k = j * w + i;
            let wk = maps.weight[k];
            if wk < w_min || maps.roundness[k] < config.q_min {
                continue;
            }
            // Non-maximum suppression; ties broken by index so that a plateau yields one point.
            let mut is_max = true;
            'n: for dj in -nr..=nr {
                for di in -nr..=nr {
                    let (ni, nj) = (i as isize + di, j as isize + dj);
                    if (di, dj) == (0, 0) || ni < 0 || nj < 0 || ni as usize >= w || nj as usize >= h {
                        continue;
                    }
                    let kn = nj as usize * w + ni as usize;
                    let wn = maps.weight[kn];
                    if wn > wk || (wn == wk && kn < k) {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if !is_max {
                continue;
            }
            let position = subpixel(maps, i, j, config.window_radius_px as f64);
            out.push(InterestPoint { position, weight: wk, roundness: maps.roundness[k] });
        }
    }
    out.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    out
}

/// Förstner's junction estimate, or the parabola vertex of `w` where that is farther than a pixel.
fn subpixel(maps: &ForstnerMaps, i: usize, j: usize, reach_px: f64) -> Point2<f64> {
    let w = maps.width;
    let k = j * w + i;
    let [xx, xy, yy] = maps.tensor[k];
    let n = Matrix2::new(xx, xy, xy, yy);
    let b = Vector2::new(maps.rhs[k][0], maps.rhs[k][1]);
    if let Some(d) = n.try_inverse().map(|inv| inv * b)
        && d.x.abs() <= reach_px
        && d.y.abs() <= reach_px
    {
        return Point2::new(i as f64 + d.x, j as f64 + d.y);
    }
    let at = |di: isize, dj: isize| maps.weight[(j as isize + dj) as usize * w + (i as isize + di) as usize];
    let vertex = |m: f64, c: f64, p: f64| {
        let denom = m - 2.0 * c + p;
        if denom < 0.0 { (0.5 * (m - p) / denom).clamp(-0.5, 0.5) } else { 0.0 }
    };
    let c = at(0, 0);
    Point2::new(i as f64 + vertex(at(-1, 0), c, at(1, 0)), j as f64 + vertex(at(0, -1), c, at(0, 1)))
}

/// Settings of distinctness filtering.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistinctnessConfig {
    /// Half-size of the template compared, pixels.
    pub template_radius_px: usize,
    /// Secondary peaks closer than this to the centre are ignored, pixels.
    pub min_shift_px: usize,
    /// Shifts up to this radius (Chebyshev) are searched for secondary peaks, pixels.
    pub max_shift_px: usize,
    /// A point is distinct when its highest secondary correlation peak is below this.
    pub max_self_ncc: f64,
}

impl Default for DistinctnessConfig {
    fn default() -> Self {
        Self { template_radius_px: 5, min_shift_px: 2, max_shift_px: 8, max_self_ncc: 0.8 }
    }
}

/// The highest secondary peak of the template's correlation with its own image: the correlation of
/// the template round `p` with the image shifted by up to `max_shift_px` (Chebyshev) forms a
/// surface whose central peak is the point itself; its other local maxima at least
/// `min_shift_px` from the centre are repetitions (a repeated pattern or an edge scores near 1).
/// `−1` when there is none; `None` where a template leaves the image.
pub fn self_similarity(image: &GrayImage, p: &Point2<f64>, config: &DistinctnessConfig) -> Option<f64> {
    let r = config.template_radius_px as isize;
    let template = crate::ncc::Template::sample(
        image,
        p,
        config.template_radius_px,
        &Matrix2::identity(),
        Interpolation::Bilinear,
    )?;
    let (ci, cj) = (p.x.round() as isize, p.y.round() as isize);
    let s = config.max_shift_px as isize + 1;
    let side = (2 * s + 1) as usize;
    let mut surface = vec![f64::NEG_INFINITY; side * side];
    for dj in -s..=s {
        for di in -s..=s {
            let (x, y) = (ci + di, cj + dj);
            if x - r < 0 || y - r < 0 || x + r >= image.width() as isize || y + r >= image.height() as isize {
                return None;
            }
            if let Some(c) = template.ncc_at_integer(image, x as usize, y as usize) {
                surface[(dj + s) as usize * side + (di + s) as usize] = c;
            }
        }
    }
    let m = config.min_shift_px as isize;
    let mut best = -1.0f64;
    for dj in -(s - 1)..=(s - 1) {
        for di in -(s - 1)..=(s - 1) {
            if di.abs().max(dj.abs()) < m {
                continue;
            }
            let at = |a: isize, b: isize| surface[(b + s) as usize * side + (a + s) as usize];
            let c = at(di, dj);
            let is_peak = (-1..=1)
                .flat_map(|b| (-1..=1).map(move |a| (a, b)))
                .filter(|&(a, b)| (a, b) != (0, 0))
                .all(|(a, b)| at(di + a, dj + b) <= c);
            if is_peak {
                best = best.max(c);
            }
        }
    }
    Some(best)
}

/// Whether a point passes the distinctness test (see [`self_similarity`]).
pub fn is_distinct(image: &GrayImage, p: &Point2<f64>, config: &DistinctnessConfig) -> bool {
    self_similarity(image, p, config).is_some_and(|c| c < config.max_self_ncc)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A bright square with corners at known subpixel positions, area-sampled (8 × 8 per pixel).
    fn square(x0: f64, y0: f64, side: f64) -> GrayImage {
        GrayImage::from_fn(48, 48, |i, j| {
            let mut s = 0.0;
            for b in 0..8 {
                for a in 0..8 {
                    let x = i as f64 - 0.5 + (f64::from(a) + 0.5) / 8.0;
                    let y = j as f64 - 0.5 + (f64::from(b) + 0.5) / 8.0;
                    if x >= x0 && x < x0 + side && y >= y0 && y < y0 + side {
                        s += 1.0;
                    }
                }
            }
            (0.2 + 0.6 * s / 64.0) as f32
        })
    }

    #[test]
    fn finds_the_corners_of_a_square_to_subpixel() {
        let (x0, y0, side) = (12.3, 14.7, 20.0);
        let img = square(x0, y0, side);
        let pts = forstner(&img, &ForstnerConfig::default()).unwrap();
        let corners = [(x0, y0), (x0 + side, y0), (x0, y0 + side), (x0 + side, y0 + side)];
        // Every corner found within 0.3 px (area sampling at 8 × 8 quantises the edge to 1/8 px),
        // and nothing else: edges fail the roundness test, flat areas the weight test.
        for (cx, cy) in corners {
            let best = pts.iter().map(|p| (p.position.x - cx).hypot(p.position.y - cy)).fold(f64::INFINITY, f64::min);
            assert!(best < 0.3, "corner ({cx}, {cy}): nearest point {best:.3} px away in {pts:?}");
        }
        assert_eq!(pts.len(), 4, "{pts:?}");
        assert!(pts.iter().all(|p| p.roundness >= 0.5 && p.weight > 0.0));
    }

    #[test]
    fn rejects_bad_input_without_panicking() {
        assert!(matches!(
            forstner(&GrayImage::new(4, 4), &ForstnerConfig::default()),
            Err(TiepointError::ImageTooSmall { .. })
        ));
        let cfg = ForstnerConfig { q_min: 1.5, ..ForstnerConfig::default() };
        assert!(matches!(forstner(&GrayImage::new(40, 40), &cfg), Err(TiepointError::InvalidConfig { .. })));
        // A flat image and one full of NaN give no points.
        assert!(forstner(&GrayImage::new(40, 40), &ForstnerConfig::default()).unwrap().is_empty());
        let nan = GrayImage::from_fn(40, 40, |_, _| f32::NAN);
        assert!(forstner(&nan, &ForstnerConfig::default()).unwrap().is_empty());
    }

    #[test]
    fn a_periodic_pattern_is_not_distinct_and_a_lone_blob_is() {
        // Stripes of period 6 px crossed with stripes of period 6 px: every window repeats.
        let grid = GrayImage::from_fn(48, 48, |i, j| {
            (0.5 + 0.2
                * (i as f64 * std::f64::consts::TAU / 6.0).sin()
                * (j as f64 * std::f64::consts::TAU / 6.0).sin()) as f32
        });
        let cfg = DistinctnessConfig::default();
        let p = Point2::new(24.0, 24.0);
        assert!(self_similarity(&grid, &p, &cfg).unwrap() > 0.95);
        assert!(!is_distinct(&grid, &p, &cfg));
        let blob = GrayImage::from_fn(48, 48, |i, j| {
            (0.3 + 0.5 * (-((i as f64 - 24.0).powi(2) + (j as f64 - 24.0).powi(2)) / 8.0).exp()) as f32
        });
        assert!(is_distinct(&blob, &p, &cfg));
    }
}
