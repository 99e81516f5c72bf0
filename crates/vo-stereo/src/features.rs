//! The Förstner interest operator with grid selection and a minimum spacing.
//!
//! Written here while the `tiepoints` crate's operator is built in parallel; the same definition
//! (roundness `q = 4 det N / tr² N`, weight `w = det N / tr N` of the gradients' structure tensor
//! `N` over a window).

use camera::GrayImage;
use nalgebra::Point2;

/// An interest point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feature {
    /// Subpixel position `(sample, line)`.
    pub pixel: Point2<f64>,
    /// Förstner weight `det N / tr N`, DN² per pixel².
    pub weight: f64,
}

/// Settings of the interest operator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureConfig {
    /// Half side of the structure-tensor window, pixels.
    pub window_half_px: usize,
    /// Smallest roundness `q` kept (0 for an edge, 1 for a round corner).
    pub min_roundness: f64,
    /// Smallest weight kept, as a fraction of the image's mean weight.
    pub min_weight_fraction: f64,
    /// Minimum spacing between kept features, pixels (also the grid cell of the selection).
    pub min_spacing_px: f64,
    /// Pixels left free at the border.
    pub border_px: usize,
    /// At most this many features (the strongest).
    pub max_features: usize,
}

/// Förstner weight and roundness at every pixel (zero at the border).
fn forstner(image: &GrayImage, half: usize) -> (Vec<f64>, Vec<f64>) {
    let (w, h) = (image.width(), image.height());
    let d = image.data();
    let at = |i: usize, j: usize| f64::from(d[j * w + i]);
    let mut gxx = vec![0.0; w * h];
    let mut gyy = vec![0.0; w * h];
    let mut gxy = vec![0.0; w * h];
    for j in 1..h.saturating_sub(1) {
        for i in 1..w.saturating_sub(1) {
            let gx = 0.5 * (at(i + 1, j) - at(i - 1, j));
            let gy = 0.5 * (at(i, j + 1) - at(i, j - 1));
            gxx[j * w + i] = gx * gx;
            gyy[j * w + i] = gy * gy;
            gxy[j * w + i] = gx * gy;
        }
    }
    // Box sums by an integral image.
    let integral = |v: &[f64]| {
        let mut s = vec![0.0; (w + 1) * (h + 1)];
        for j in 0..h {
            let mut row = 0.0;
            for i in 0..w {
                row += v[j * w + i];
                s[(j + 1) * (w + 1) + i + 1] = s[j * (w + 1) + i + 1] + row;
            }
        }
        s
    };
    let (sxx, syy, sxy) = (integral(&gxx), integral(&gyy), integral(&gxy));
    let boxsum = |s: &[f64], i0: usize, j0: usize, i1: usize, j1: usize| {
        s[j1 * (w + 1) + i1] - s[j0 * (w + 1) + i1] - s[j1 * (w + 1) + i0] + s[j0 * (w + 1) + i0]
    };
    let mut weight = vec![0.0; w * h];
    let mut round = vec![0.0; w * h];
    let m = half + 1;
    for j in m..h.saturating_sub(m) {
        for i in m..w.saturating_sub(m) {
            let (i0, j0, i1, j1) = (i - half, j - half, i + half + 1, j + half + 1);
            let a = boxsum(&sxx, i0, j0, i1, j1);
            let b = boxsum(&syy, i0, j0, i1, j1);
            let c = boxsum(&sxy, i0, j0, i1, j1);
            let det = a * b - c * c;
            let tr = a + b;
            if tr > 0.0 && det > 0.0 {
                weight[j * w + i] = det / tr;
                round[j * w + i] = 4.0 * det / (tr * tr);
            }
        }
    }
    (weight, round)
}

/// Interest points of `image`: Förstner local maxima above the thresholds, the best per grid cell
/// of `min_spacing_px`, then thinned greedily (strongest first) to the minimum spacing.
pub fn detect(image: &GrayImage, cfg: &FeatureConfig) -> Vec<Feature> {
    let (w, h) = (image.width(), image.height());
    let (weight, round) = forstner(image, cfg.window_half_px);
    let mean = weight.iter().sum::<f64>() / (w * h).max(1) as f64;
    let min_w = cfg.min_weight_fraction * mean;
    let b = cfg.border_px.max(cfg.window_half_px + 2);
    let cell = cfg.min_spacing_px.max(2.0);
    let cols = (w as f64 / cell).ceil() as usize + 1;
    let rows = (h as f64 / cell).ceil() as usize + 1;
    let mut best: Vec<Option<Feature>> = vec![None; cols * rows];
    for j in b..h.saturating_sub(b) {
        for i in b..w.saturating_sub(b) {
            let v = weight[j * w + i];
            if v <= min_w || v <= 0.0 || round[j * w + i] < cfg.min_roundness {
                continue;
            }
            // 3×3 non-maximum suppression.
            let mut is_max = true;
            'n: for dj in 0..3 {
                for di in 0..3 {
                    if (di, dj) != (1, 1) && weight[(j + dj - 1) * w + i + di - 1] > v {
                        is_max = false;
                        break 'n;
                    }
                }
            }
            if !is_max {
                continue;
            }
            // Subpixel by a parabola through the weights on each axis.
            let sub = |m: f64, c: f64, p: f64| {
                let den = m - 2.0 * c + p;
                if den < 0.0 { (0.5 * (m - p) / den).clamp(-0.5, 0.5) } else { 0.0 }
            };
            let dx = sub(weight[j * w + i - 1], v, weight[j * w + i + 1]);
            let dy = sub(weight[(j - 1) * w + i], v, weight[(j + 1) * w + i]);
            let f = Feature { pixel: Point2::new(i as f64 + dx, j as f64 + dy), weight: v };
            let k = (j as f64 / cell) as usize * cols + (i as f64 / cell) as usize;
            if best[k].is_none_or(|o| o.weight < v) {
                best[k] = Some(f);
            }
        }
    }
    let mut cands: Vec<Feature> = best.into_iter().flatten().collect();
    cands.sort_by(|a, b| b.weight.total_cmp(&a.weight));
    let mut kept: Vec<Feature> = Vec::new();
    let s2 = cfg.min_spacing_px * cfg.min_spacing_px;
    for c in cands {
        if kept.len() >= cfg.max_features {
            break;
        }
        if kept.iter().all(|k| (k.pixel - c.pixel).norm_squared() >= s2) {
            kept.push(c);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkerboard of 16-pixel squares, blurred by a 3×3 box: its interest points are the
    /// square corners.
    #[test]
    fn corners_of_a_checkerboard_are_found_to_a_tenth_of_a_pixel_and_spaced() {
        let sharp = GrayImage::from_fn(96, 96, |i, j| if ((i / 16) + (j / 16)) % 2 == 0 { 100.0 } else { 900.0 });
        let img = GrayImage::from_fn(96, 96, |i, j| {
            let mut s = 0.0;
            for dj in -1i64..=1 {
                for di in -1i64..=1 {
                    let x = (i as i64 + di).clamp(0, 95) as usize;
                    let y = (j as i64 + dj).clamp(0, 95) as usize;
                    s += f64::from(sharp.get(x, y).unwrap_or(0.0));
                }
            }
            (s / 9.0) as f32
        });
        let cfg = FeatureConfig {
            window_half_px: 2,
            min_roundness: 0.5,
            min_weight_fraction: 1.0,
            min_spacing_px: 8.0,
            border_px: 6,
            max_features: 100,
        };
        let f = detect(&img, &cfg);
        // Interior corners at multiples of 16 between 16 and 80 (at the pixel boundary 15.5 in the
        // JPL convention: pixel 16 starts the new square): 5×5 = 25.
        assert_eq!(f.len(), 25, "{f:?}");
        for p in &f {
            let ex = ((p.pixel.x + 0.5) / 16.0).round() * 16.0 - 0.5;
            let ey = ((p.pixel.y + 0.5) / 16.0).round() * 16.0 - 0.5;
            assert!((p.pixel.x - ex).abs() < 0.1 && (p.pixel.y - ey).abs() < 0.1, "{p:?}");
        }
        for a in &f {
            for b in &f {
                assert!(a == b || (a.pixel - b.pixel).norm() >= 8.0);
            }
        }
    }
}
