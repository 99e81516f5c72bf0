//! The epipolar segment: where a pixel of image A can appear in image B, given both camera models
//! in one frame and a range of distances along A's ray; and the width of the search band about it
//! from the uncertainty of the relative orientation.
//!
//! The models may be non-linear (CAHVOR, CAHVORE), so the "line" is a polyline: points of A's ray
//! spaced evenly in inverse distance (so evenly in disparity) projected through B's model.

use camera::{CameraModel, ImageSize};
use nalgebra::Point2;
use serde::{Deserialize, Serialize};

/// Distances along the first image's ray to search, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthRange {
    /// Nearest, metres (> 0).
    pub min_m: f64,
    /// Farthest, metres.
    pub max_m: f64,
}

impl Default for DepthRange {
    fn default() -> Self {
        Self { min_m: 1.0, max_m: 80.0 }
    }
}

/// The 1-σ uncertainty of the orientation of image B relative to image A.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct OrientationUncertainty {
    /// Relative position, 1-σ per axis, metres.
    pub position_sigma_m: f64,
    /// Relative attitude, 1-σ per axis, radians.
    pub attitude_sigma_rad: f64,
}

impl OrientationUncertainty {
    /// The 1-σ image displacement, pixels, of a point `range_m` from a camera of focal length
    /// `focal_px` caused by this uncertainty: `f · √(σ_θ² + (σ_t / d)²)` (small angles; the
    /// position error seen across the line of sight).
    pub fn sigma_px(&self, focal_px: f64, range_m: f64) -> f64 {
        let t = self.position_sigma_m / range_m.max(1e-3);
        focal_px * self.attitude_sigma_rad.hypot(t)
    }
}

/// An epipolar segment in image B.
#[derive(Debug, Clone, PartialEq)]
pub struct EpipolarSegment {
    /// Projections into B of A's ray, nearest first, only those in front of B and inside its image
    /// (extended by the margin asked for).
    pub points: Vec<Point2<f64>>,
    /// Distance along A's ray of each point, metres.
    pub depths_m: Vec<f64>,
    /// Distance from B's centre of each point, metres.
    pub ranges_b_m: Vec<f64>,
}

/// A's ray through `pixel_a` from `depth.min_m` to `depth.max_m`, in `steps` (≥ 2) points even in
/// inverse distance, projected into B; points that do not project, or fall farther than `margin_px`
/// outside B's image, are dropped. `None` if A's ray cannot be formed.
pub fn epipolar_segment(
    model_a: &CameraModel,
    model_b: &CameraModel,
    pixel_a: &Point2<f64>,
    depth: &DepthRange,
    size_b: ImageSize,
    steps: usize,
    margin_px: f64,
) -> Option<EpipolarSegment> {
    let ray = model_a.unproject(pixel_a).ok()?;
    let steps = steps.max(2);
    let (inv_near, inv_far) = (1.0 / depth.min_m.max(1e-3), 1.0 / depth.max_m.max(depth.min_m.max(1e-3)));
    let centre_b = model_b.centre();
    let mut seg = EpipolarSegment { points: Vec::new(), depths_m: Vec::new(), ranges_b_m: Vec::new() };
    for k in 0..steps {
        let t = k as f64 / (steps - 1) as f64;
        let d = 1.0 / (inv_near + t * (inv_far - inv_near));
        let x = ray.at(d);
        let Ok(px) = model_b.project(&x) else { continue };
        let inside = px.x >= -margin_px
            && px.y >= -margin_px
            && px.x <= size_b.width as f64 - 1.0 + margin_px
            && px.y <= size_b.height as f64 - 1.0 + margin_px;
        if inside && px.x.is_finite() && px.y.is_finite() {
            seg.points.push(px);
            seg.depths_m.push(d);
            seg.ranges_b_m.push((x - centre_b).norm());
        }
    }
    Some(seg)
}

/// The horizontal focal length of a model in pixels (from its linear part).
pub fn focal_px(model: &CameraModel) -> Option<f64> {
    model.cahv_info().ok().map(|i| i.hs).filter(|f| f.is_finite() && *f > 0.0)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use camera::cahv::Cahv;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn the_true_match_lies_on_the_segment() {
        let r = Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()]);
        let pp = Point2::new(63.5, 63.5);
        let a =
            CameraModel::Cahv(Cahv::from_optical_frame(Vector3::new(0.0, -0.1, 0.0), &r, 150.0, 150.0, pp).unwrap());
        let b = CameraModel::Cahv(Cahv::from_optical_frame(Vector3::new(0.0, 0.1, 0.0), &r, 150.0, 150.0, pp).unwrap());
        let x = Vector3::new(5.0, 0.3, 0.4);
        let pa = a.project(&x).unwrap();
        let pb = b.project(&x).unwrap();
        let seg =
            epipolar_segment(&a, &b, &pa, &DepthRange { min_m: 1.0, max_m: 50.0 }, ImageSize::new(128, 128), 64, 0.0)
                .unwrap();
        // Distance from the true match to the polyline: below 0.01 px (linear cameras: a straight
        // line, sampled finely).
        let d = seg
            .points
            .windows(2)
            .map(|s| {
                let (p, q) = (s[0].coords, s[1].coords);
                let t = ((pb.coords - p).dot(&(q - p)) / (q - p).norm_squared()).clamp(0.0, 1.0);
                (pb.coords - (p + (q - p) * t)).norm()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(d < 0.01, "{d}");
        // 3σ of 1 mrad at f = 150 px is 0.45 px.
        let u = OrientationUncertainty { position_sigma_m: 0.0, attitude_sigma_rad: 0.001 };
        assert!((u.sigma_px(150.0, 5.0) - 0.15).abs() < 1e-12);
    }
}
