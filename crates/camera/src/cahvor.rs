//! CAHVOR: CAHV with radial distortion about the optical axis `O` (Gennery 2001).
//!
//! With `p' = P − C`:
//!
//! ```text
//! ω  = p'·O                 (distance along O)
//! λ  = p' − ω O             (the part perpendicular to O)
//! τ  = λ·λ / ω²             (squared tangent of the angle off O)
//! μ  = r0 + r1 τ + r2 τ²
//! p'' = p' + μ λ
//! x = p''·H / p''·A,  y = p''·V / p''·A
//! ```
//!
//! Derivations, Jacobian and the inversion: `docs/notes/camera-models.md` §2.

use nalgebra::{Isometry3, Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::cahv::{AXIS_NORM_TOLERANCE, Cahv, linear_ray, project_relative, rescale_hv, validate_cahv};
use crate::error::{CameraError, Result, check_finite3};
use crate::model::{ImageSize, Projection, Ray, pose_jacobian, refine_ray};

/// Largest number of Newton steps of an inversion.
pub(crate) const MAX_NEWTON: usize = 100;
/// Relative step below which a Newton inversion has converged.
pub(crate) const NEWTON_TOLERANCE: f64 = 1e-15;

/// The CAHVOR model: CAHV vectors plus the unit distortion axis `O` and the radial coefficients
/// `R = (r0, r1, r2)` (dimensionless; powers of the squared tangent `τ`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cahvor {
    /// Centre of projection `C`, metres.
    pub c: Vector3<f64>,
    /// Optical axis `A`, as given (unit to [`crate::cahv::AXIS_NORM_TOLERANCE`]; see [`crate::cahv`]).
    pub a: Vector3<f64>,
    /// Horizontal vector `H`, pixels.
    pub h: Vector3<f64>,
    /// Vertical vector `V`, pixels.
    pub v: Vector3<f64>,
    /// Optical axis of the distortion, `O`, as given (unit to [`AXIS_NORM_TOLERANCE`]).
    pub o: Vector3<f64>,
    /// Radial distortion `R = (r0, r1, r2)`.
    pub r: Vector3<f64>,
}

impl Cahvor {
    /// A validated model.
    pub fn new(
        c: Vector3<f64>,
        a: Vector3<f64>,
        h: Vector3<f64>,
        v: Vector3<f64>,
        o: Vector3<f64>,
        r: Vector3<f64>,
    ) -> Result<Self> {
        let m = Self { c, a, h, v, o, r };
        m.validate()?;
        Ok(m)
    }

    /// Checks the model: the CAHV checks, a unit `O` not perpendicular to `A`, finite `R`.
    pub fn validate(&self) -> Result<()> {
        validate_cahv(&self.c, &self.a, &self.h, &self.v, "CAHVOR")?;
        validate_or(&self.a, &self.o, &self.r, "CAHVOR")
    }

    /// The linear part `C, A, H, V`.
    pub fn linear_part(&self) -> Cahv {
        Cahv { c: self.c, a: self.a, h: self.h, v: self.v }
    }

    /// The distorted vector `p''` of a point and its Jacobian `∂p''/∂P`.
    fn distort(&self, p: &Vector3<f64>) -> Result<(Vector3<f64>, Matrix3<f64>)> {
        check_finite3(p, "point")?;
        let pc = p - self.c;
        let omega = pc.dot(&self.o);
        if omega <= 0.0 {
            return Err(CameraError::BehindCamera { depth_m: omega });
        }
        let lambda = pc - omega * self.o;
        let ll = lambda.dot(&lambda);
        let tau = ll / (omega * omega);
        let (r0, r1, r2) = (self.r.x, self.r.y, self.r.z);
        let mu = r0 + (r1 + r2 * tau) * tau;
        let pp = pc + mu * lambda;
        // ∂λ/∂P = Π = I − OOᵀ ;  ∂τ/∂P = 2λᵀΠ/ω² − 2(λ·λ)Oᵀ/ω³ ;  ∂μ/∂τ = r1 + 2 r2 τ.
        // (λᵀΠ = λᵀ only for a unit O; O is kept as given.)
        let perp = Matrix3::identity() - self.o * self.o.transpose();
        let d_tau = 2.0 * (perp * lambda) / (omega * omega) - 2.0 * ll / (omega * omega * omega) * self.o;
        let d_mu = (r1 + 2.0 * r2 * tau) * d_tau;
        let j = Matrix3::identity() + mu * perp + lambda * d_mu.transpose();
        Ok((pp, j))
    }

    /// Projects a point of the model's frame to a pixel.
    pub fn project(&self, p: &Vector3<f64>) -> Result<Point2<f64>> {
        let (pp, _) = self.distort(p)?;
        Ok(project_relative(&self.a, &self.h, &self.v, &pp)?.0)
    }

    /// Projection with its Jacobians (left perturbation `[δθ; δt]`, see [`Projection`]).
    pub fn project_with_jacobians(&self, p: &Vector3<f64>) -> Result<Projection> {
        let (pp, j_pp) = self.distort(p)?;
        let (pixel, j) = project_relative(&self.a, &self.h, &self.v, &pp)?;
        let d_pixel_d_point = j * j_pp;
        Ok(Projection { pixel, d_pixel_d_point, d_pixel_d_pose: pose_jacobian(&d_pixel_d_point, p) })
    }

    /// The ray of a pixel (origin `C`). The linear ray's tangent off `O`, `s''`, is undistorted by
    /// Newton's method on `s (1 + r0 + r1 s² + r2 s⁴) = s''`.
    pub fn unproject(&self, px: &Point2<f64>) -> Result<Ray> {
        let d = linear_ray(&self.a, &self.h, &self.v, px, "CAHVOR")?;
        let omega = d.dot(&self.o);
        if omega <= 0.0 {
            return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
        }
        let lambda = d - omega * self.o;
        let s_dist = lambda.norm() / omega;
        if s_dist < 1e-300 {
            return Ok(Ray { origin: self.c, direction: self.o });
        }
        let s = solve_odd_quintic(1.0 + self.r.x, self.r.y, self.r.z, s_dist, self.a.cross(&self.h).norm(), px)?;
        let direction = (self.o + s / s_dist * lambda / omega).normalize();
        let ray = Ray { origin: self.c, direction };
        if self.o.norm() == 1.0 {
            return Ok(ray);
        }
        // The inversion above takes |O| = 1; with O as given, refine the ray (through C) to the
        // forward model.
        refine_ray(|p| self.project_with_jacobians(p), px, ray, false)
    }

    /// The same camera moved by `iso` (`C, A, H, V, O` rotated, `C` translated; `R` unchanged).
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        let r = iso.rotation;
        Self {
            c: iso.transform_point(&self.c.into()).coords,
            a: r * self.a,
            h: r * self.h,
            v: r * self.v,
            o: r * self.o,
            r: self.r,
        }
    }

    /// The model of the image resampled by `sx`, `sy` (JPL convention, see [`Cahv::rescaled`]).
    pub fn rescaled(&self, sx: f64, sy: f64) -> Self {
        let (h, v) = rescale_hv(&self.a, &self.h, &self.v, sx, sy);
        Self { h, v, ..*self }
    }
}

/// Checks `O` and `R` (shared with CAHVORE).
pub(crate) fn validate_or(a: &Vector3<f64>, o: &Vector3<f64>, r: &Vector3<f64>, model: &'static str) -> Result<()> {
    check_finite3(o, "O")?;
    check_finite3(r, "R")?;
    if (o.norm() - 1.0).abs() > AXIS_NORM_TOLERANCE {
        return Err(CameraError::DegenerateModel { model, reason: "O is not a unit vector (to 1e-3)" });
    }
    if o.dot(a) <= 1e-6 {
        return Err(CameraError::DegenerateModel { model, reason: "O is perpendicular to or opposite A" });
    }
    Ok(())
}

/// Solves `k1 s + k3 s³ + k5 s⁵ = target` for `s ≥ 0` by Newton's method from `target / k1`.
/// `scale_px` converts a residual in tangent units to pixels for the error report.
pub(crate) fn solve_odd_quintic(
    k1: f64,
    k3: f64,
    k5: f64,
    target: f64,
    scale_px: f64,
    px: &Point2<f64>,
) -> Result<f64> {
    if k1 <= 0.0 {
        return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
    }
    let mut s = target / k1;
    for iteration in 1..=MAX_NEWTON {
        let s2 = s * s;
        let f = s * (k1 + s2 * (k3 + s2 * k5)) - target;
        let deriv = k1 + s2 * (3.0 * k3 + 5.0 * k5 * s2);
        if !(deriv > 0.0 && f.is_finite()) {
            // Beyond the fold of the distortion polynomial: no pixel there is imaged.
            return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
        }
        let step = f / deriv;
        s -= step;
        if step.abs() <= NEWTON_TOLERANCE * (1.0 + s.abs()) {
            if s < 0.0 {
                return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
            }
            return Ok(s);
        }
        if iteration == MAX_NEWTON {
            return Err(CameraError::NotConverged { iterations: iteration, residual_px: f.abs() * scale_px });
        }
    }
    Err(CameraError::NotConverged { iterations: MAX_NEWTON, residual_px: f64::NAN })
}

/// Photogrammetric (interior orientation) parameters of a camera: focal lengths and principal
/// point in pixels (JPL convention), Brown radial coefficients in the **forward** (OpenCV)
/// convention on normalised coordinates: `x_d = x_n (1 + k1 r² + k2 r⁴ + k3 r⁶)`, `r² = x_n² + y_n²`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Photogrammetric {
    /// Horizontal focal length, pixels.
    pub focal_h_px: f64,
    /// Vertical focal length, pixels.
    pub focal_v_px: f64,
    /// Principal point `(sample, line)`, pixels.
    pub principal_point: Point2<f64>,
    /// Radial `k1` (normalised coordinates).
    pub k1: f64,
    /// Radial `k2`.
    pub k2: f64,
    /// Radial `k3` (CAHVOR has no τ³ term: a non-zero `k3` is fitted, see [`Self::to_cahvor`]).
    pub k3: f64,
}

impl Photogrammetric {
    /// From a focal length in millimetres and a square pixel pitch in millimetres.
    pub fn from_mm(focal_mm: f64, pixel_pitch_mm: f64, principal_point: Point2<f64>, k: [f64; 3]) -> Result<Self> {
        if !(pixel_pitch_mm.is_finite() && pixel_pitch_mm > 0.0) {
            return Err(CameraError::InvalidParameter {
                name: "pixel_pitch_mm",
                value: pixel_pitch_mm,
                expected: "> 0",
            });
        }
        let f = focal_mm / pixel_pitch_mm;
        let p = Self { focal_h_px: f, focal_v_px: f, principal_point, k1: k[0], k2: k[1], k3: k[2] };
        p.check()?;
        Ok(p)
    }

    fn check(&self) -> Result<()> {
        for (name, value) in [("focal_h_px", self.focal_h_px), ("focal_v_px", self.focal_v_px)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(CameraError::InvalidParameter { name, value, expected: "finite and > 0" });
            }
        }
        for (name, value) in [
            ("principal_point.x", self.principal_point.x),
            ("principal_point.y", self.principal_point.y),
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
        ] {
            if !value.is_finite() {
                return Err(CameraError::InvalidParameter { name, value, expected: "finite" });
            }
        }
        Ok(())
    }

    /// The CAHVOR model of this camera posed at `t_world_cam` (optical frame: +x along samples,
    /// +y along lines, +z forward): `C = t`, `A = O = z`, `H = f_h x + x0 A`, `V = f_v y + y0 A`,
    /// `R = (0, k1, k2)` — exact when `k3 = 0`, since CAHVOR's `τ` is the squared normalised
    /// radius. With `k3 ≠ 0`, `(r0, r1, r2)` are the least-squares fit (weighted by the radius) of
    /// `k1 τ + k2 τ² + k3 τ³` over `τ` from 0 to the corners of an image of `size`.
    pub fn to_cahvor(&self, t_world_cam: &Isometry3<f64>, size: ImageSize) -> Result<Cahvor> {
        self.check()?;
        let rot = t_world_cam.rotation.to_rotation_matrix().into_inner();
        let x = rot.column(0).into_owned();
        let y = rot.column(1).into_owned();
        let a = rot.column(2).into_owned();
        let r = if self.k3 == 0.0 { Vector3::new(0.0, self.k1, self.k2) } else { self.fit_r(size)? };
        Cahvor::new(
            t_world_cam.translation.vector,
            a,
            self.focal_h_px * x + self.principal_point.x * a,
            self.focal_v_px * y + self.principal_point.y * a,
            a,
            r,
        )
    }

    /// Weighted least-squares `(r0, r1, r2)` for a non-zero `k3`.
    fn fit_r(&self, size: ImageSize) -> Result<Vector3<f64>> {
        let (w, h) = (size.width as f64 - 1.0, size.height as f64 - 1.0);
        let pp = self.principal_point;
        let tau_max = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h)]
            .iter()
            .map(|(x, y)| ((x - pp.x) / self.focal_h_px).powi(2) + ((y - pp.y) / self.focal_v_px).powi(2))
            .fold(0.0, f64::max);
        let mut n = Matrix3::<f64>::zeros();
        let mut b = Vector3::<f64>::zeros();
        const SAMPLES: usize = 256;
        for i in 0..=SAMPLES {
            let tau = tau_max * i as f64 / SAMPLES as f64;
            let weight = tau; // squared radius: the displacement in pixels ∝ s · Δμ
            let row = Vector3::new(1.0, tau, tau * tau);
            let target = tau * (self.k1 + tau * (self.k2 + tau * self.k3));
            n += weight * row * row.transpose();
            b += weight * target * row;
        }
        n.lu().solve(&b).ok_or(CameraError::DegenerateModel { model: "CAHVOR", reason: "radial fit is singular" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn model() -> Cahvor {
        let p = Photogrammetric {
            focal_h_px: 1222.5,
            focal_v_px: 1222.5,
            principal_point: Point2::new(512.3, 509.8),
            k1: -0.02,
            k2: 0.004,
            k3: 0.0,
        };
        let iso =
            Isometry3::from_parts(Translation3::new(0.5, 0.2, -1.5), UnitQuaternion::from_euler_angles(-1.3, 0.2, 0.4));
        p.to_cahvor(&iso, ImageSize::new(1024, 1024)).unwrap()
    }

    #[test]
    fn on_axis_point_images_at_principal_point() {
        let m = model();
        let p = m.project(&(m.c + 4.0 * m.a)).unwrap();
        assert!((p.x - 512.3).abs() < 1e-9 && (p.y - 509.8).abs() < 1e-9);
        let ray = m.unproject(&Point2::new(512.3, 509.8)).unwrap();
        assert!((ray.direction - m.o).norm() < 1e-9);
    }

    #[test]
    fn round_trip_corners() {
        let m = model();
        for &(x, y) in &[(0.0, 0.0), (1023.0, 1023.0), (0.0, 1023.0), (700.0, 3.0)] {
            let ray = m.unproject(&Point2::new(x, y)).unwrap();
            let q = m.project(&ray.at(12.0)).unwrap();
            assert!((q.x - x).abs() < 1e-9 && (q.y - y).abs() < 1e-9, "{x} {y} -> {q}");
        }
    }

    #[test]
    fn bad_models_and_points() {
        let m = model();
        assert!(Cahvor { o: Vector3::zeros(), ..m }.validate().is_err());
        assert!(Cahvor { o: -m.a, ..m }.validate().is_err());
        assert!(Cahvor { r: Vector3::new(f64::NAN, 0.0, 0.0), ..m }.validate().is_err());
        assert!(Cahvor { h: m.a, ..m }.validate().is_err());
        assert!(m.project(&(m.c - m.o)).is_err());
        assert!(m.project(&Vector3::new(0.0, f64::NAN, 0.0)).is_err());
        // A distortion that folds over: far pixels have no ray, and that is an error, not a panic.
        let folded = Cahvor { r: Vector3::new(0.0, -0.8, 0.0), ..m };
        assert!(folded.unproject(&Point2::new(-3000.0, -3000.0)).is_err());
        assert!(Photogrammetric::from_mm(14.67, 0.0, Point2::origin(), [0.0; 3]).is_err());
    }
}
