//! Image pyramids for coarse-to-fine correlation search (the cross-site matcher here, VO's
//! tracking in `vo-stereo`).
//!
//! Level 0 is the image; level `l + 1` averages 2 × 2 blocks of level `l` (a box prefilter, enough
//! against aliasing for a correlation search that ends with least-squares matching at level 0). In
//! the JPL convention (origin at the centre of the first pixel) the block of pixels `2i, 2i + 1`
//! is centred at `2i + 0.5`, so a position maps between levels as `x_{l+1} = (x_l − 0.5) / 2` and
//! `x_l = 2 x_{l+1} + 0.5`.

use camera::GrayImage;
use nalgebra::Point2;

/// An image and its successively halved versions.
#[derive(Debug, Clone, PartialEq)]
pub struct Pyramid {
    levels: Vec<GrayImage>,
}

impl Pyramid {
    /// The pyramid of `image` with at most `max_levels` levels (at least the image itself), halving
    /// while the coarser level stays at least `min_side_px` on its shorter side.
    pub fn new(image: &GrayImage, max_levels: usize, min_side_px: usize) -> Self {
        let mut levels = vec![image.clone()];
        while levels.len() < max_levels.max(1) {
            let Some(last) = levels.last() else { break };
            let (w, h) = (last.width() / 2, last.height() / 2);
            if w.min(h) < min_side_px.max(1) {
                break;
            }
            let d = last.data();
            let lw = last.width();
            let half = GrayImage::from_fn(w, h, |i, j| {
                let k = 2 * j * lw + 2 * i;
                0.25 * (d[k] + d[k + 1] + d[k + lw] + d[k + lw + 1])
            });
            levels.push(half);
        }
        Self { levels }
    }

    /// Number of levels (1 = the image only).
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// Whether the pyramid is empty (never: level 0 always exists).
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// Level `l` (clamped to the coarsest).
    pub fn level(&self, l: usize) -> &GrayImage {
        let k = l.min(self.levels.len().saturating_sub(1));
        &self.levels[k]
    }
}

/// A level-0 position at level `l`.
pub fn to_level(p: &Point2<f64>, l: usize) -> Point2<f64> {
    let s = f64::from(1u32 << l.min(16));
    // x_l = (x_0 + 0.5) / 2^l − 0.5, the composition of x_{l+1} = (x_l − 0.5) / 2.
    Point2::new((p.x + 0.5) / s - 0.5, (p.y + 0.5) / s - 0.5)
}

/// A level-`l` position at level 0.
pub fn from_level(p: &Point2<f64>, l: usize) -> Point2<f64> {
    let s = f64::from(1u32 << l.min(16));
    Point2::new((p.x + 0.5) * s - 0.5, (p.y + 0.5) * s - 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear ramp stays a ramp under 2 × 2 averaging: the value at a mapped position is the same
    /// at every level, which checks the level ↔ level-0 mapping to 1e-4 DN.
    #[test]
    fn a_ramp_keeps_its_value_at_mapped_positions_on_every_level() {
        let img = GrayImage::from_fn(64, 48, |i, j| (3.0 * i as f64 + 5.0 * j as f64) as f32);
        let pyr = Pyramid::new(&img, 4, 4);
        assert_eq!(pyr.len(), 4);
        assert_eq!((pyr.level(3).width(), pyr.level(3).height()), (8, 6));
        let p0 = Point2::new(21.3, 17.8);
        let v0 = 3.0 * p0.x + 5.0 * p0.y;
        for l in 1..4 {
            let pl = to_level(&p0, l);
            let v = pyr.level(l).sample_bilinear(pl.x, pl.y).unwrap_or(f64::NAN);
            assert!((v - v0).abs() < 1e-4, "level {l}: {v} vs {v0}");
            let back = from_level(&pl, l);
            assert!((back - p0).norm() < 1e-12);
        }
    }

    #[test]
    fn halving_stops_at_the_smallest_side() {
        let img = GrayImage::from_fn(40, 40, |_, _| 1.0);
        assert_eq!(Pyramid::new(&img, 8, 10).len(), 3);
        assert_eq!(Pyramid::new(&img, 0, 10).len(), 1);
    }
}
