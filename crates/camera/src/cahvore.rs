//! CAHVORE: CAHVOR generalised to fish-eye lenses and a moving entrance pupil (Gennery 2006).
//!
//! With `p' = P − C`, `ζ = p'·O`, `λ⃗ = p' − ζ O`, `λ = |λ⃗|`, `u = λ⃗/λ`, the incidence angle `θ`
//! of the ray at the entrance pupil `C + s(θ) O`, `s(θ) = (θ/sin θ − 1)(e0 + e1 θ² + e2 θ⁴)`,
//! solves
//!
//! ```text
//! f(θ) = ζ sin θ − λ cos θ − (θ − sin θ)(e0 + e1 θ² + e2 θ⁴) = 0
//! ```
//!
//! The linearity `L` maps `θ` to the tangent-like `χ`: `χ = tan(Lθ)/L` (`L > 0`),
//! `χ = sin(Lθ)/L` (`L < 0`), `χ = θ` (`L = 0`); perspective is `L = 1` (type 1), fisheye `L = 0`
//! (type 2), general `L = P` (type 3). Radial distortion then scales it:
//! `χ'' = χ (1 + r0 + r1 χ² + r2 χ⁴)`, and the pixel is the CAHV projection of `O + χ'' u`.
//! Derivations: `docs/notes/camera-models.md` §3.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Isometry3, Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::cahv::{Cahv, linear_ray, project_relative, rescale_hv, validate_cahv};
use crate::cahvor::{MAX_NEWTON, NEWTON_TOLERANCE, solve_odd_quintic, validate_or};
use crate::error::{CameraError, Result, check_finite3};
use crate::model::{Projection, Ray, pose_jacobian, refine_ray};

/// Below this angle off `O` (radians) the small-angle forms are used (their error is `O(θ²)`
/// relative, < 1e-16).
const THETA_SMALL: f64 = 1e-8;
/// `|L|` below this is the fisheye (`χ = θ`).
const LINEARITY_EPSILON: f64 = 1e-15;

/// The CAHVORE model type (JPL `mtype`) and its linearity `L` (JPL `mparm` for type 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CahvoreType {
    /// Type 1: perspective, `L = 1`.
    Perspective,
    /// Type 2: fisheye, `L = 0`.
    Fisheye,
    /// Type 3: general, `L = P`.
    General {
        /// The linearity parameter `P`.
        p: f64,
    },
}

impl CahvoreType {
    /// The linearity `L`.
    pub fn linearity(&self) -> f64 {
        match self {
            Self::Perspective => 1.0,
            Self::Fisheye => 0.0,
            Self::General { p } => *p,
        }
    }

    /// JPL's type number (1, 2, 3).
    pub fn jpl_type(&self) -> u8 {
        match self {
            Self::Perspective => 1,
            Self::Fisheye => 2,
            Self::General { .. } => 3,
        }
    }
}

/// The CAHVORE model: CAHVOR plus the entrance-pupil coefficients `E = (e0, e1, e2)` (metres) and
/// the model type.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cahvore {
    /// Centre `C` (the entrance pupil for rays along `O`), metres.
    pub c: Vector3<f64>,
    /// Optical axis `A`, as given (unit to [`crate::cahv::AXIS_NORM_TOLERANCE`]; see [`crate::cahv`]).
    pub a: Vector3<f64>,
    /// Horizontal vector `H`, pixels.
    pub h: Vector3<f64>,
    /// Vertical vector `V`, pixels.
    pub v: Vector3<f64>,
    /// Distortion axis `O`, as given (unit to [`crate::cahv::AXIS_NORM_TOLERANCE`]).
    pub o: Vector3<f64>,
    /// Radial distortion `R = (r0, r1, r2)` on `χ`.
    pub r: Vector3<f64>,
    /// Entrance-pupil motion `E = (e0, e1, e2)`, metres.
    pub e: Vector3<f64>,
    /// Type and linearity.
    pub kind: CahvoreType,
}

/// `χ(θ)` and `dχ/dθ` for linearity `l`.
fn chi_of_theta(l: f64, theta: f64) -> (f64, f64) {
    if l > LINEARITY_EPSILON {
        let c = (l * theta).cos();
        ((l * theta).tan() / l, 1.0 / (c * c))
    } else if l < -LINEARITY_EPSILON {
        ((l * theta).sin() / l, (l * theta).cos())
    } else {
        (theta, 1.0)
    }
}

/// `θ/sin θ − 1`, with its series near 0.
fn theta_over_sin_minus_one(theta: f64) -> f64 {
    if theta.abs() < 1e-4 {
        let t2 = theta * theta;
        t2 / 6.0 + 7.0 * t2 * t2 / 360.0
    } else {
        theta / theta.sin() - 1.0
    }
}

impl Cahvore {
    /// A validated model.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        c: Vector3<f64>,
        a: Vector3<f64>,
        h: Vector3<f64>,
        v: Vector3<f64>,
        o: Vector3<f64>,
        r: Vector3<f64>,
        e: Vector3<f64>,
        kind: CahvoreType,
    ) -> Result<Self> {
        let m = Self { c, a, h, v, o, r, e, kind };
        m.validate()?;
        Ok(m)
    }

    /// Checks the model: the CAHVOR checks, finite `E`, a finite linearity.
    pub fn validate(&self) -> Result<()> {
        validate_cahv(&self.c, &self.a, &self.h, &self.v, "CAHVORE")?;
        validate_or(&self.a, &self.o, &self.r, "CAHVORE")?;
        check_finite3(&self.e, "E")?;
        let l = self.kind.linearity();
        if !l.is_finite() {
            return Err(CameraError::InvalidParameter { name: "linearity", value: l, expected: "finite" });
        }
        Ok(())
    }

    /// The linear part `C, A, H, V`.
    pub fn linear_part(&self) -> Cahv {
        Cahv { c: self.c, a: self.a, h: self.h, v: self.v }
    }

    /// The entrance-pupil shift `s(θ)` along `O`, metres.
    pub fn pupil_shift_m(&self, theta: f64) -> f64 {
        let t2 = theta * theta;
        theta_over_sin_minus_one(theta) * (self.e.x + t2 * (self.e.y + t2 * self.e.z))
    }

    /// The vector `q = O + χ'' u` whose CAHV projection is the pixel, with `∂q/∂P`.
    fn undistorted_direction(&self, p: &Vector3<f64>) -> Result<(Vector3<f64>, Matrix3<f64>)> {
        check_finite3(p, "point")?;
        let pc = p - self.c;
        let zeta = pc.dot(&self.o);
        let lambda3 = pc - zeta * self.o;
        let lambda = lambda3.norm();
        if lambda <= 1e-12 * pc.norm() && zeta <= 0.0 {
            // On the axis, behind: no incidence plane, and outside every type's field.
            return Err(CameraError::BehindCamera { depth_m: zeta });
        }
        let theta0 = lambda.atan2(zeta);
        let (r0, r1, r2) = (self.r.x, self.r.y, self.r.z);
        let oo = self.o * self.o.transpose();
        if theta0 < THETA_SMALL {
            if zeta <= 0.0 {
                return Err(CameraError::BehindCamera { depth_m: zeta });
            }
            // θ → 0: χ ≈ θ ≈ λ/ζ and q = O + (1 + r0) λ⃗/ζ.
            let k = 1.0 + r0;
            let q = self.o + k / zeta * lambda3;
            let j = k * ((Matrix3::identity() - oo) / zeta - lambda3 * self.o.transpose() / (zeta * zeta));
            return Ok((q, j));
        }
        let (e0, e1, e2) = (self.e.x, self.e.y, self.e.z);
        // Newton on f(θ) from the angle seen from C.
        let mut theta = theta0;
        let mut upsilon = 0.0;
        let mut converged = false;
        for _ in 0..MAX_NEWTON {
            let (s, c) = theta.sin_cos();
            let t2 = theta * theta;
            let e_th = e0 + t2 * (e1 + t2 * e2);
            let de_th = theta * (2.0 * e1 + 4.0 * e2 * t2);
            let f = zeta * s - lambda * c - (theta - s) * e_th;
            upsilon = zeta * c + lambda * s - (1.0 - c) * e_th - (theta - s) * de_th;
            if !(upsilon > 0.0 && f.is_finite()) {
                return Err(CameraError::BehindCamera { depth_m: zeta });
            }
            let step = f / upsilon;
            theta -= step;
            if step.abs() <= NEWTON_TOLERANCE * (1.0 + theta.abs()) {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(CameraError::NotConverged { iterations: MAX_NEWTON, residual_px: f64::NAN });
        }
        let l = self.kind.linearity();
        if !(theta > 0.0 && theta < PI && theta * l.abs() < FRAC_PI_2) {
            return Err(CameraError::BehindCamera { depth_m: zeta });
        }
        let (chi, dchi) = chi_of_theta(l, theta);
        let chi2 = chi * chi;
        let g = chi * (1.0 + r0 + chi2 * (r1 + chi2 * r2));
        let dg = (1.0 + r0 + chi2 * (3.0 * r1 + 5.0 * r2 * chi2)) * dchi;
        let u = lambda3 / lambda;
        let q = self.o + g * u;
        // With Π = I − OOᵀ = ∂λ⃗/∂P (O as given, so Π is a projector only for a unit O):
        // ∂θ/∂P = (−sin θ Oᵀ + cos θ uᵀΠ)/υ ;  ∂u/∂P = (I − uuᵀ) Π / λ.
        let (s, c) = theta.sin_cos();
        let perp = Matrix3::identity() - oo;
        let d_theta = (-s * self.o + c * (perp * u)) / upsilon;
        let du = (Matrix3::identity() - u * u.transpose()) * perp / lambda;
        let j = dg * u * d_theta.transpose() + g * du;
        Ok((q, j))
    }

    /// Projects a point of the model's frame to a pixel.
    pub fn project(&self, p: &Vector3<f64>) -> Result<Point2<f64>> {
        let (q, _) = self.undistorted_direction(p)?;
        Ok(project_relative(&self.a, &self.h, &self.v, &q)?.0)
    }

    /// Projection with its Jacobians (left perturbation `[δθ; δt]`, see [`Projection`]).
    pub fn project_with_jacobians(&self, p: &Vector3<f64>) -> Result<Projection> {
        let (q, j_q) = self.undistorted_direction(p)?;
        let (pixel, j) = project_relative(&self.a, &self.h, &self.v, &q)?;
        let d_pixel_d_point = j * j_q;
        Ok(Projection { pixel, d_pixel_d_point, d_pixel_d_pose: pose_jacobian(&d_pixel_d_point, p) })
    }

    /// The ray of a pixel: `χ''` from the linear ray, `χ` by Newton's method on the radial
    /// polynomial, `θ` from the linearity; origin `C + s(θ) O`, direction `sin θ u + cos θ O`.
    pub fn unproject(&self, px: &Point2<f64>) -> Result<Ray> {
        let d = linear_ray(&self.a, &self.h, &self.v, px, "CAHVORE")?;
        let zeta = d.dot(&self.o);
        if zeta <= 0.0 {
            return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
        }
        let lambda3 = d - zeta * self.o;
        let chi_dist = lambda3.norm() / zeta;
        if chi_dist < 1e-300 {
            return Ok(Ray { origin: self.c, direction: self.o });
        }
        let chi = solve_odd_quintic(1.0 + self.r.x, self.r.y, self.r.z, chi_dist, self.a.cross(&self.h).norm(), px)?;
        let l = self.kind.linearity();
        let theta = if l > LINEARITY_EPSILON {
            (l * chi).atan() / l
        } else if l < -LINEARITY_EPSILON {
            if (l * chi).abs() >= 1.0 {
                return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
            }
            (l * chi).asin() / l
        } else {
            chi
        };
        if !(theta < PI && theta * l.abs() < FRAC_PI_2) {
            return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
        }
        let u = lambda3 / lambda3.norm();
        let (s, c) = theta.sin_cos();
        let ray =
            Ray { origin: self.c + self.pupil_shift_m(theta) * self.o, direction: (s * u + c * self.o).normalize() };
        if self.o.norm() == 1.0 {
            return Ok(ray);
        }
        // The inversion above takes |O| = 1; with O as given, refine the ray to the forward model.
        refine_ray(|p| self.project_with_jacobians(p), px, ray, true)
    }

    /// The same camera moved by `iso` (`C, A, H, V, O` rotated, `C` translated; `R, E` unchanged).
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        let r = iso.rotation;
        Self {
            c: iso.transform_point(&self.c.into()).coords,
            a: r * self.a,
            h: r * self.h,
            v: r * self.v,
            o: r * self.o,
            ..*self
        }
    }

    /// The model of the image resampled by `sx`, `sy` (JPL convention, see [`Cahv::rescaled`]).
    pub fn rescaled(&self, sx: f64, sy: f64) -> Self {
        let (h, v) = rescale_hv(&self.a, &self.h, &self.v, sx, sy);
        Self { h, v, ..*self }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fisheye() -> Cahvore {
        // Optical frame = model frame: A = O = z, H = f x + hc z, V = f y + vc z.
        let f = 300.0;
        Cahvore::new(
            Vector3::new(0.1, -0.2, 0.3),
            Vector3::z(),
            Vector3::new(f, 0.0, 511.5),
            Vector3::new(0.0, f, 511.5),
            Vector3::new(0.01, -0.02, 1.0).normalize(),
            Vector3::new(0.0, 0.02, -0.002),
            Vector3::new(0.001, 0.004, -0.002),
            CahvoreType::Fisheye,
        )
        .unwrap()
    }

    #[test]
    fn fisheye_is_equidistant_without_distortion() {
        // Type 2 with R = E = 0: image radius = f θ.
        let m = Cahvore { o: Vector3::z(), r: Vector3::zeros(), e: Vector3::zeros(), ..fisheye() };
        let theta = 1.2_f64;
        let p = m.c + Vector3::new(theta.sin(), 0.0, theta.cos()) * 5.0;
        let px = m.project(&p).unwrap();
        assert!((px.x - (511.5 + 300.0 * theta)).abs() < 1e-9, "{px}");
        assert!((px.y - 511.5).abs() < 1e-9);
    }

    #[test]
    fn perspective_without_pupil_motion_is_cahvor() {
        let m = Cahvore { kind: CahvoreType::Perspective, e: Vector3::zeros(), ..fisheye() };
        let or = crate::Cahvor { c: m.c, a: m.a, h: m.h, v: m.v, o: m.o, r: m.r };
        let p = m.c + Vector3::new(0.4, -0.3, 1.0);
        let a = m.project(&p).unwrap();
        let b = or.project(&p).unwrap();
        assert!((a - b).norm() < 1e-9, "{a} vs {b}");
    }

    #[test]
    fn pupil_moves_and_round_trip_holds() {
        let m = fisheye();
        let px = Point2::new(3.0, 1020.0);
        let ray = m.unproject(&px).unwrap();
        assert!((ray.origin - m.c).norm() > 1e-5, "pupil should move off C at a wide angle");
        for t in [0.05, 1.0, 100.0] {
            let q = m.project(&ray.at(t)).unwrap();
            assert!((q - px).norm() < 1e-8, "{t}: {q}");
        }
    }

    #[test]
    fn general_type_negative_linearity_round_trip() {
        let m = Cahvore { kind: CahvoreType::General { p: -0.3 }, ..fisheye() };
        let px = Point2::new(100.0, 800.0);
        let ray = m.unproject(&px).unwrap();
        let q = m.project(&ray.at(3.0)).unwrap();
        assert!((q - px).norm() < 1e-8);
    }

    #[test]
    fn bad_inputs() {
        let m = fisheye();
        assert!(m.project(&Vector3::new(f64::NAN, 1.0, 1.0)).is_err());
        assert!(m.project(&(m.c - 2.0 * m.o)).is_err());
        assert!(Cahvore { kind: CahvoreType::General { p: f64::NAN }, ..m }.validate().is_err());
        assert!(Cahvore { e: Vector3::new(f64::INFINITY, 0.0, 0.0), ..m }.validate().is_err());
    }
}
