//! Stereo matching along the epipolar curve and triangulation with a 3-D covariance.

use camera::{CameraModel, GrayImage, Interpolation};
use nalgebra::{Matrix2, Matrix3, Matrix4, Matrix4x3, Point2, Vector3, Vector4};
use tiepoints::{LsmConfig, Template, least_squares_match};

/// Settings of the stereo matcher.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoConfig {
    /// Half side of the correlation template, pixels.
    pub template_half_px: usize,
    /// Nearest and farthest range searched, metres.
    pub range_m: [f64; 2],
    /// Smallest correlation accepted (at the search and after least squares).
    pub min_ncc: f64,
    /// Floor of the matching precision, pixels (1-σ): LSM's own estimate is optimistic on
    /// rendered texture.
    pub min_sigma_px: f64,
    /// Largest left-right disagreement of a match, pixels.
    pub max_lr_px: f64,
}

impl StereoConfig {
    /// The least-squares matching settings of this matcher (template, correlation floor; at most
    /// 3 px from the correlation peak, scale within 1.5×).
    pub fn lsm(&self) -> LsmConfig {
        LsmConfig {
            template_radius_px: self.template_half_px,
            max_iterations: 30,
            convergence_px: 0.02,
            max_shift_px: 3.0,
            max_scale_change: 1.5,
            min_ncc: self.min_ncc,
        }
    }
}

/// A feature matched in both images of a pair and triangulated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoPoint {
    /// Pixel in the left image.
    pub left_px: Point2<f64>,
    /// Pixel in the right image.
    pub right_px: Point2<f64>,
    /// Position in the models' frame (the rover frame), metres.
    pub position: Vector3<f64>,
    /// Its covariance, m².
    pub covariance: Matrix3<f64>,
    /// How the position moves per pixel of disparity offset: the change of `position` when the
    /// right pixel moves by +1 px along the image's x axis (metres per pixel), the linearisation of
    /// the triangulation that [`crate::calibration`] estimates the pair's offset with.
    pub d_position_d_disparity: Vector3<f64>,
    /// Covariances of the left and right pixels, px² (the matching floor; LSM's estimate added on
    /// the right).
    pub pixel_covariance: [Matrix2<f64>; 2],
}

/// The best correlation of `template` along the epipolar curve of the left ray `(o, d)` in `right`,
/// by inverse range at steps that move the projection by about half a pixel. Returns the pixel
/// and its correlation.
fn epipolar_search(
    template: &Template,
    right: &GrayImage,
    right_model: &CameraModel,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    cfg: &StereoConfig,
) -> Option<(Point2<f64>, f64, f64)> {
    let (inv_near, inv_far) = (1.0 / cfg.range_m[0], 1.0 / cfg.range_m[1]);
    let px_of = |inv: f64| right_model.project(&(o + d / inv)).ok();
    let (a, b) = (px_of(inv_far)?, px_of(inv_near)?);
    let length = (b - a).norm().max(1.0);
    let steps = (2.0 * length).ceil() as usize;
    let mut best: Option<(Point2<f64>, f64, f64)> = None;
    let mut scores = Vec::with_capacity(steps + 1);
    for k in 0..=steps {
        let inv = inv_far + (inv_near - inv_far) * k as f64 / steps as f64;
        let Some(px) = px_of(inv) else {
            scores.push(-1.0);
            continue;
        };
        let score = template.ncc_at(right, &px).unwrap_or(-1.0);
        scores.push(score);
        if best.is_none_or(|(_, s, _)| score > s) {
            best = Some((px, score, inv));
        }
    }
    let (px, score, inv) = best?;
    // Uniqueness: no other peak within 0.05 of the best farther than 3 px along the curve.
    let kbest = ((inv - inv_far) / (inv_near - inv_far) * steps as f64).round() as usize;
    for (k, &s) in scores.iter().enumerate() {
        if k.abs_diff(kbest) > 6 && s > score - 0.05 {
            let local_max = (k == 0 || scores[k - 1] <= s) && (k + 1 >= scores.len() || scores[k + 1] <= s);
            if local_max {
                return None;
            }
        }
    }
    Some((px, score, inv))
}

/// Matches `left_px` of `left` into `right` and triangulates it. `None` when the match is weak,
/// ambiguous, inconsistent left–right, or the point is out of range.
pub fn match_and_triangulate(
    left: &GrayImage,
    right: &GrayImage,
    left_model: &CameraModel,
    right_model: &CameraModel,
    left_px: &Point2<f64>,
    cfg: &StereoConfig,
) -> Option<StereoPoint> {
    let half = cfg.template_half_px;
    let template = Template::sample(left, left_px, half, &Matrix2::identity(), Interpolation::Bilinear)?;
    let ray = left_model.unproject(left_px).ok()?;
    let (px0, score, _) = epipolar_search(&template, right, right_model, &ray.origin, &ray.direction, cfg)?;
    if score < cfg.min_ncc {
        return None;
    }
    let lsm_cfg = cfg.lsm();
    let m = least_squares_match(left, left_px, right, &px0, &Matrix2::identity(), &lsm_cfg).ok()?;
    // Left–right check: the matched right patch matched back into the left.
    let a_inv = m.affine.try_inverse()?;
    let back = least_squares_match(right, &m.position, left, left_px, &a_inv, &lsm_cfg).ok()?;
    if (back.position - left_px).norm() > cfg.max_lr_px {
        return None;
    }
    let floor = Matrix2::identity() * cfg.min_sigma_px.powi(2);
    // The feature's own position carries the floor; the match adds LSM's estimate.
    let cov_l = floor;
    let cov_r = floor + m.covariance_px2;
    triangulate(left_model, right_model, left_px, &m.position, &cov_l, &cov_r, cfg.range_m).map(
        |(position, covariance, d_position_d_disparity)| StereoPoint {
            left_px: *left_px,
            right_px: m.position,
            position,
            covariance,
            d_position_d_disparity,
            pixel_covariance: [cov_l, cov_r],
        },
    )
}

/// The point seen at `pl` in the left and `pr` in the right image: the least-squares intersection
/// of the rays, refined by Gauss–Newton on the reprojection error weighted by the pixel
/// covariances; its covariance is `(Jᵀ Σ⁻¹ J)⁻¹` with `J` the models' 4×3 projection Jacobian; and
/// its sensitivity to the right pixel's x (m/px): at the solution the weighted least squares
/// moves by `(Jᵀ W J)⁻¹ Jᵀ W e₃` per pixel (`e₃` the right pixel's x row).
pub fn triangulate(
    left_model: &CameraModel,
    right_model: &CameraModel,
    pl: &Point2<f64>,
    pr: &Point2<f64>,
    cov_l: &Matrix2<f64>,
    cov_r: &Matrix2<f64>,
    range_m: [f64; 2],
) -> Option<(Vector3<f64>, Matrix3<f64>, Vector3<f64>)> {
    let rl = left_model.unproject(pl).ok()?;
    let rr = right_model.unproject(pr).ok()?;
    // Closest points of the two rays.
    let w0 = rl.origin - rr.origin;
    let (a, b, c) = (rl.direction.dot(&rl.direction), rl.direction.dot(&rr.direction), rr.direction.dot(&rr.direction));
    let (d, e) = (rl.direction.dot(&w0), rr.direction.dot(&w0));
    let den = a * c - b * b;
    if den.abs() < 1e-12 {
        return None;
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    let mut x = 0.5 * (rl.at(s) + rr.at(t));
    let wl = cov_l.try_inverse()?;
    let wr = cov_r.try_inverse()?;
    let mut w = Matrix4::zeros();
    w.fixed_view_mut::<2, 2>(0, 0).copy_from(&wl);
    w.fixed_view_mut::<2, 2>(2, 2).copy_from(&wr);
    let mut h = Matrix3::zeros();
    let mut jtw_x = Vector3::zeros();
    for _ in 0..8 {
        let jl = left_model.project_with_jacobians(&x).ok()?;
        let jr = right_model.project_with_jacobians(&x).ok()?;
        let mut j = Matrix4x3::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&jl.d_pixel_d_point);
        j.fixed_view_mut::<2, 3>(2, 0).copy_from(&jr.d_pixel_d_point);
        let r = Vector4::new(pl.x - jl.pixel.x, pl.y - jl.pixel.y, pr.x - jr.pixel.x, pr.y - jr.pixel.y);
        h = j.transpose() * w * j;
        jtw_x = (j.transpose() * w).column(2).into_owned();
        let dx = h.try_inverse()? * (j.transpose() * w * r);
        x += dx;
        if dx.norm() < 1e-9 {
            break;
        }
    }
    let range = (x - rl.origin).norm();
    if !(range >= range_m[0] && range <= range_m[1]) {
        return None;
    }
    let cov = h.try_inverse()?;
    let sensitivity = cov * jtw_x;
    (cov.iter().chain(sensitivity.iter()).all(|v| v.is_finite())).then_some((x, cov, sensitivity))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use camera::Cahv;

    /// A linear stereo pair along +Y, 10 cm apart, looking along +X (rover frame), f = 200 px.
    fn pair() -> (CameraModel, CameraModel) {
        // Optical frame: x right (rover +Y), y down (rover +Z), z forward (rover +X).
        let r = Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let pp = Point2::new(127.5, 127.5);
        let l = Cahv::from_optical_frame(Vector3::zeros(), &r, 200.0, 200.0, pp).unwrap();
        let rt = Cahv::from_optical_frame(Vector3::new(0.0, 0.1, 0.0), &r, 200.0, 200.0, pp).unwrap();
        (CameraModel::Cahv(l), CameraModel::Cahv(rt))
    }

    /// The sensitivity to the right pixel's x is the derivative of the triangulated point: central
    /// differences of ±0.01 px agree to 1 % at 1.5 and 4 m, and a larger right x (less disparity)
    /// moves the point away.
    #[test]
    fn the_disparity_sensitivity_is_the_derivative_of_the_triangulation() {
        let (l, r) = pair();
        let c = Matrix2::identity() * 0.04;
        for x in [Vector3::new(1.5, 0.2, 0.4), Vector3::new(4.0, -0.5, 0.6)] {
            let (pl, pr) = (l.project(&x).unwrap(), r.project(&x).unwrap());
            let (x0, _, s) = triangulate(&l, &r, &pl, &pr, &c, &c, [0.5, 50.0]).unwrap();
            assert!((x0 - x).norm() < 1e-6, "{x0} vs {x}");
            let h = 0.01;
            let at = |dx: f64| triangulate(&l, &r, &pl, &Point2::new(pr.x + dx, pr.y), &c, &c, [0.5, 50.0]).unwrap().0;
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!((fd - s).norm() < 0.01 * fd.norm(), "finite difference {fd} vs {s}");
            assert!(s.x > 0.0, "{s}");
        }
    }
}
