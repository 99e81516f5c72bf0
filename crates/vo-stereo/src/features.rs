//! The Förstner interest operator with grid selection and a minimum spacing.
//!
//! The operator is `tiepoints::forstner` (roundness `q = 4 det N / tr² N`, weight
//! `w = det N / tr N` of the gradients' structure tensor `N` over a window); VO adds the even
//! spread its motion estimate needs: one feature per grid cell, a minimum spacing, a cap.

use camera::GrayImage;
use nalgebra::Point2;
use tiepoints::{ForstnerConfig, forstner};

use crate::VoError;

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
    /// The denser spacing of the candidates a VO step examines before it keeps those that stay
    /// in view at `min_spacing_px` (see [`crate::step::select_points`]), pixels.
    pub candidate_spacing_px: f64,
    /// Pixels left free at the border.
    pub border_px: usize,
    /// At most this many features (the strongest).
    pub max_features: usize,
}

/// Interest points of `image`: the Förstner operator of the `tiepoints` crate (3 × 3 non-maximum
/// suppression, subpixel junction estimate), the best per grid cell of `min_spacing_px`, then
/// thinned greedily (strongest first) to the minimum spacing, at most `max_features`.
///
/// # Errors
/// [`VoError::BadInput`] when the image is too small for the operator's window or the settings
/// are out of range.
pub fn detect(image: &GrayImage, cfg: &FeatureConfig) -> Result<Vec<Feature>, VoError> {
    let fc = ForstnerConfig {
        window_radius_px: cfg.window_half_px.max(1),
        q_min: cfg.min_roundness,
        weight_factor: cfg.min_weight_fraction,
        nms_radius_px: 1,
        border_px: cfg.border_px.max(cfg.window_half_px + 2),
    };
    let points = forstner(image, &fc).map_err(|e| VoError::BadInput { what: format!("interest operator: {e}") })?;
    let (w, h) = (image.width(), image.height());
    let cell = cfg.min_spacing_px.max(2.0);
    let cols = (w as f64 / cell).ceil() as usize + 1;
    let rows = (h as f64 / cell).ceil() as usize + 1;
    let mut best: Vec<Option<Feature>> = vec![None; cols * rows];
    for p in &points {
        let (x, y) = (p.position.x, p.position.y);
        if !(x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0) {
            continue;
        }
        let k = ((y / cell) as usize).min(rows - 1) * cols + ((x / cell) as usize).min(cols - 1);
        if best[k].is_none_or(|o| o.weight < p.weight) {
            best[k] = Some(Feature { pixel: p.position, weight: p.weight });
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
    Ok(kept)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A sand plain with one rock: a faint texture (smoothed noise of a few DN) over the whole
    /// 256² image and a high-contrast block in one corner, 20× the sand's amplitude over a
    /// sixteenth of the image, so that the image's mean Förstner weight is the rock's, about 25×
    /// the sand's (a Hazcam frame of gusev-1km's sand, rocks and the horizon against the sky has
    /// 20× its median). VO's settings must still take their features from the sand, evenly.
    #[test]
    fn the_sand_gives_features_beside_a_bright_rock() {
        const N: usize = 256;
        let mut state = 0x2545_f491_u64;
        let mut noise = vec![0.0f64; N * N];
        for v in &mut noise {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            *v = (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5;
        }
        // Smoothed by a 3×3 box, so the texture has a corner structure at a few pixels.
        let at = |i: usize, j: usize| noise[j.min(N - 1) * N + i.min(N - 1)];
        let sand = |i: usize, j: usize| {
            let mut s = 0.0;
            for dj in 0..3 {
                for di in 0..3 {
                    s += at(i + di, j + dj);
                }
            }
            s / 9.0
        };
        let rock = |i: usize, j: usize| i >= 192 && j >= 192;
        let img = GrayImage::from_fn(N, N, |i, j| {
            let amplitude = if rock(i, j) { 20.0 * 60.0 } else { 60.0 };
            (1000.0 + amplitude * sand(i, j)) as f32
        });
        let cfg = crate::VoConfig::for_image_size(N).features;
        let f = detect(&img, &cfg).unwrap();
        let in_sand = f.iter().filter(|p| !rock(p.pixel.x as usize, p.pixel.y as usize)).count();
        // The cap is 200 features at 6.4 px spacing, the strongest first: the rock's cells take
        // their share and the sand the rest (164 here). With half the mean weight as threshold
        // (the setting before) the image gave 37 features, 1 of them in the sand.
        assert!(f.len() >= 150, "{} features", f.len());
        assert!(in_sand >= 100, "{in_sand} of {} features in the sand", f.len());
        // Spread: every quarter of the sand's left half holds some.
        for (x0, y0) in [(0.0, 0.0), (128.0, 0.0), (0.0, 128.0)] {
            let n = f
                .iter()
                .filter(|p| (x0..x0 + 128.0).contains(&p.pixel.x) && (y0..y0 + 128.0).contains(&p.pixel.y))
                .count();
            assert!(n >= 20, "{n} features in the quarter at ({x0}, {y0})");
        }
    }

    /// A checkerboard of 16-pixel squares, blurred by a 3×3 box: its interest points are the
    /// square corners.
    #[test]
    fn corners_of_a_checkerboard_are_found_to_a_third_of_a_pixel_and_spaced() {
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
            candidate_spacing_px: 8.0,
            border_px: 6,
            max_features: 100,
        };
        let f = detect(&img, &cfg).unwrap();
        // Interior corners at multiples of 16 between 16 and 80 (at the pixel boundary 15.5 in the
        // JPL convention: pixel 16 starts the new square): 5×5 = 25.
        assert_eq!(f.len(), 25, "{f:?}");
        for p in &f {
            let ex = ((p.pixel.x + 0.5) / 16.0).round() * 16.0 - 0.5;
            let ey = ((p.pixel.y + 0.5) / 16.0).round() * 16.0 - 0.5;
            // 0.3 px: `tiepoints::forstner`'s junction estimate lands up to 0.22 px off these
            // blurred corners. VO needs no more: the template is taken where the feature is and
            // least-squares matching finds that same point in the other images.
            assert!((p.pixel.x - ex).abs() < 0.3 && (p.pixel.y - ey).abs() < 0.3, "{p:?}");
        }
        for a in &f {
            for b in &f {
                assert!(a == b || (a.pixel - b.pixel).norm() >= 8.0);
            }
        }
    }
}
