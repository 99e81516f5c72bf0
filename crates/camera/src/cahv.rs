//! CAHV: the linear (perspective) camera model of Yakimovsky & Cunningham (1978).
//!
//! A point `P` (in the model's frame) images at
//!
//! ```text
//! x = (P − C)·H / (P − C)·A        (sample)
//! y = (P − C)·V / (P − C)·A        (line)
//! ```
//!
//! with `C` the centre of projection, `A` the optical axis, and `H = hs·H' + hc·A`,
//! `V = vs·V' + vc·A` (see [`CahvInfo`]). Derivations: `docs/notes/camera-models.md` §1.
//!
//! `A` (and CAHVOR's and CAHVORE's `O`) are used **as given**, as JPL's cmod does: labels print it to six or seven digits, so
//! `|A| − 1` is up to ~1e-5, and normalising it would move a pixel `x` by `x·(|A| − 1)` (0.01 px at
//! the edge of a 1024² image). Every formula here holds for any `A` (`|A| = 1` to
//! [`AXIS_NORM_TOLERANCE`] is checked only to catch a wrong component); the derived quantities
//! `hc = A·H`, `hs = |A × H|`, … are JPL's, which take `|A| = 1`.

use nalgebra::{Isometry3, Matrix2x3, Matrix3, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{CameraError, Result, check_finite3};
use crate::model::{Projection, Ray, pose_jacobian};

/// How far `|A|` (and CAHVOR's and CAHVORE's `|O|`) may be from 1 in a valid model: both are
/// kept as given (module docs); a larger deviation is a wrong component, not rounding.
pub const AXIS_NORM_TOLERANCE: f64 = 1e-3;
/// Smallest accepted `hs`, `vs` (pixels per unit tangent) and `|H' × V'|`.
pub(crate) const MIN_SCALE: f64 = 1e-9;

/// The CAHV linear camera model. Vectors are in the model's frame (for MER: the rover frame);
/// `c` in metres, `a` the axis as given (unit to [`AXIS_NORM_TOLERANCE`]), `h`, `v` in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cahv {
    /// Centre of projection `C`, metres.
    pub c: Vector3<f64>,
    /// Optical axis `A` (the normal of the image plane), as given: `|A| = 1` to
    /// [`AXIS_NORM_TOLERANCE`].
    pub a: Vector3<f64>,
    /// Horizontal vector `H`, pixels.
    pub h: Vector3<f64>,
    /// Vertical vector `V`, pixels.
    pub v: Vector3<f64>,
}

/// The quantities derived from a CAHV model (Yakimovsky & Cunningham 1978).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CahvInfo {
    /// Horizontal image centre `hc = A·H`, pixels (sample of the principal point).
    pub hc: f64,
    /// Vertical image centre `vc = A·V`, pixels (line of the principal point).
    pub vc: f64,
    /// Horizontal scale `hs = |A × H|`: the focal length in horizontal pixels.
    pub hs: f64,
    /// Vertical scale `vs = |A × V|`: the focal length in vertical pixels.
    pub vs: f64,
    /// Unit image-plane horizontal axis `H' = (H − hc·A)/hs`.
    pub h_prime: Vector3<f64>,
    /// Unit image-plane vertical axis `V' = (V − vc·A)/vs`.
    pub v_prime: Vector3<f64>,
    /// Angle between `H'` and `V'`, radians (π/2 for square axes).
    pub theta_rad: f64,
}

impl CahvInfo {
    /// The principal point `(hc, vc)`, pixels.
    pub fn principal_point(&self) -> Point2<f64> {
        Point2::new(self.hc, self.vc)
    }

    /// Horizontal focal length, pixels (`hs`).
    pub fn focal_h_px(&self) -> f64 {
        self.hs
    }

    /// Vertical focal length, pixels (`vs`).
    pub fn focal_v_px(&self) -> f64 {
        self.vs
    }

    /// Instantaneous field of view at the principal point, radians per pixel (horizontal).
    pub fn ifov_h_rad(&self) -> f64 {
        1.0 / self.hs
    }

    /// Linear (CAHV) field of view of an image `width × height`, radians: the angle between the
    /// rays through the outer edges of the first and last pixels (`−0.5` and `width − 0.5`).
    pub fn linear_fov_rad(&self, width: usize, height: usize) -> (f64, f64) {
        let w = width as f64;
        let h = height as f64;
        let fh = ((self.hc + 0.5) / self.hs).atan() + ((w - 0.5 - self.hc) / self.hs).atan();
        let fv = ((self.vc + 0.5) / self.vs).atan() + ((h - 0.5 - self.vc) / self.vs).atan();
        (fh, fv)
    }
}

impl Cahv {
    /// A validated model.
    pub fn new(c: Vector3<f64>, a: Vector3<f64>, h: Vector3<f64>, v: Vector3<f64>) -> Result<Self> {
        let m = Self { c, a, h, v };
        m.validate()?;
        Ok(m)
    }

    /// A linear camera at `c` whose optical frame (x right = sample, y down = line, z forward
    /// along `A`) has rotation `r_world_cam`, with focal lengths and principal point in pixels.
    pub fn from_optical_frame(
        c: Vector3<f64>,
        r_world_cam: &Matrix3<f64>,
        focal_h_px: f64,
        focal_v_px: f64,
        principal_point: Point2<f64>,
    ) -> Result<Self> {
        let x = r_world_cam.column(0).into_owned();
        let y = r_world_cam.column(1).into_owned();
        let a = r_world_cam.column(2).into_owned();
        Self::new(c, a, focal_h_px * x + principal_point.x * a, focal_v_px * y + principal_point.y * a)
    }

    /// Checks the model: finite vectors, `|A| = 1` (to [`AXIS_NORM_TOLERANCE`]), `hs`, `vs` > 0
    /// and `H' ∦ V'`.
    pub fn validate(&self) -> Result<()> {
        validate_cahv(&self.c, &self.a, &self.h, &self.v, "CAHV")
    }

    /// The derived quantities `hc, vc, hs, vs, H', V'`.
    pub fn info(&self) -> Result<CahvInfo> {
        self.validate()?;
        let hc = self.a.dot(&self.h);
        let vc = self.a.dot(&self.v);
        let hs = self.a.cross(&self.h).norm();
        let vs = self.a.cross(&self.v).norm();
        let h_prime = (self.h - hc * self.a) / hs;
        let v_prime = (self.v - vc * self.a) / vs;
        let theta_rad = h_prime.dot(&v_prime).clamp(-1.0, 1.0).acos();
        Ok(CahvInfo { hc, vc, hs, vs, h_prime, v_prime, theta_rad })
    }

    /// Projects a point of the model's frame to a pixel.
    pub fn project(&self, p: &Vector3<f64>) -> Result<Point2<f64>> {
        check_finite3(p, "point")?;
        let q = p - self.c;
        let alpha = q.dot(&self.a);
        if alpha <= 0.0 {
            return Err(CameraError::BehindCamera { depth_m: alpha });
        }
        finite_pixel(q.dot(&self.h) / alpha, q.dot(&self.v) / alpha)
    }

    /// Projection with its Jacobians (`d_pixel_d_pose` for a left perturbation `[δθ; δt]` of the
    /// camera in the model's frame; see [`Projection`]).
    pub fn project_with_jacobians(&self, p: &Vector3<f64>) -> Result<Projection> {
        check_finite3(p, "point")?;
        let (pixel, j) = project_relative(&self.a, &self.h, &self.v, &(p - self.c))?;
        Ok(Projection { pixel, d_pixel_d_point: j, d_pixel_d_pose: pose_jacobian(&j, p) })
    }

    /// The ray of a pixel: origin `C`, unit direction `∝ (V − yA) × (H − xA)` on the side of `A`.
    pub fn unproject(&self, px: &Point2<f64>) -> Result<Ray> {
        let direction = linear_ray(&self.a, &self.h, &self.v, px, "CAHV")?;
        Ok(Ray { origin: self.c, direction })
    }

    /// The same camera moved by `iso` (`C' = R C + t`, `A' = R A`, `H' = R H`, `V' = R V`). With
    /// `iso = t_site_rover`, a model in the rover frame becomes a model in the site frame.
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        let r = iso.rotation;
        Self { c: iso.transform_point(&self.c.into()).coords, a: r * self.a, h: r * self.h, v: r * self.v }
    }

    /// The model for an image resampled by `sx`, `sy` (new pixels per old pixel), in the JPL pixel
    /// convention: `x' = (x + ½)·sx − ½`, so `H' = sx·H + ½(sx − 1)·A`.
    pub fn rescaled(&self, sx: f64, sy: f64) -> Self {
        let (h, v) = rescale_hv(&self.a, &self.h, &self.v, sx, sy);
        Self { h, v, ..*self }
    }
}

/// `H`, `V` of an image rescaled by `sx`, `sy` in the JPL pixel convention.
pub(crate) fn rescale_hv(
    a: &Vector3<f64>,
    h: &Vector3<f64>,
    v: &Vector3<f64>,
    sx: f64,
    sy: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    (sx * h + 0.5 * (sx - 1.0) * a, sy * v + 0.5 * (sy - 1.0) * a)
}

/// Validation shared by every CAHV-family model.
pub(crate) fn validate_cahv(
    c: &Vector3<f64>,
    a: &Vector3<f64>,
    h: &Vector3<f64>,
    v: &Vector3<f64>,
    model: &'static str,
) -> Result<()> {
    check_finite3(c, "C")?;
    check_finite3(a, "A")?;
    check_finite3(h, "H")?;
    check_finite3(v, "V")?;
    if (a.norm() - 1.0).abs() > AXIS_NORM_TOLERANCE {
        return Err(CameraError::DegenerateModel { model, reason: "A is not a unit vector (to 1e-3)" });
    }
    let ah = a.cross(h);
    let av = a.cross(v);
    if ah.norm() < MIN_SCALE {
        return Err(CameraError::DegenerateModel { model, reason: "H is zero or parallel to A" });
    }
    if av.norm() < MIN_SCALE {
        return Err(CameraError::DegenerateModel { model, reason: "V is zero or parallel to A" });
    }
    if ah.normalize().cross(&av.normalize()).norm() < MIN_SCALE {
        return Err(CameraError::DegenerateModel { model, reason: "H' is parallel to V'" });
    }
    Ok(())
}

/// Checks that `(x, y)` is finite and wraps it.
pub(crate) fn finite_pixel(x: f64, y: f64) -> Result<Point2<f64>> {
    if x.is_finite() && y.is_finite() { Ok(Point2::new(x, y)) } else { Err(CameraError::NotFinite { what: "pixel" }) }
}

/// The CAHV projection of a vector `q` relative to `C` (or of a distorted vector `p''`), with its
/// Jacobian `∂(x, y)/∂q = [(H − xA)ᵀ; (V − yA)ᵀ] / (q·A)`.
pub(crate) fn project_relative(
    a: &Vector3<f64>,
    h: &Vector3<f64>,
    v: &Vector3<f64>,
    q: &Vector3<f64>,
) -> Result<(Point2<f64>, Matrix2x3<f64>)> {
    let alpha = q.dot(a);
    if alpha <= 0.0 {
        return Err(CameraError::BehindCamera { depth_m: alpha });
    }
    let pixel = finite_pixel(q.dot(h) / alpha, q.dot(v) / alpha)?;
    let rh = (h - pixel.x * a) / alpha;
    let rv = (v - pixel.y * a) / alpha;
    let j = Matrix2x3::new(rh.x, rh.y, rh.z, rv.x, rv.y, rv.z);
    Ok((pixel, j))
}

/// The unit direction of the linear (CAHV) ray of a pixel: the intersection of the planes
/// `(P − C)·(H − xA) = 0` and `(P − C)·(V − yA) = 0`, on the side where `(P − C)·A > 0`.
pub(crate) fn linear_ray(
    a: &Vector3<f64>,
    h: &Vector3<f64>,
    v: &Vector3<f64>,
    px: &Point2<f64>,
    model: &'static str,
) -> Result<Vector3<f64>> {
    if !(px.x.is_finite() && px.y.is_finite()) {
        return Err(CameraError::NotFinite { what: "pixel" });
    }
    let f = h - px.x * a;
    let g = v - px.y * a;
    let mut d = g.cross(&f);
    let n = d.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(CameraError::DegenerateModel { model, reason: "H − xA is parallel to V − yA" });
    }
    d /= n;
    if d.dot(a) < 0.0 {
        d = -d;
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn camera() -> Cahv {
        let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.3).into_inner();
        Cahv::from_optical_frame(Vector3::new(1.0, 2.0, -1.5), &r, 1200.0, 1190.0, Point2::new(511.2, 515.7)).unwrap()
    }

    #[test]
    fn info_recovers_construction() {
        let m = camera();
        let i = m.info().unwrap();
        assert_relative_eq!(i.hc, 511.2, epsilon = 1e-9);
        assert_relative_eq!(i.vc, 515.7, epsilon = 1e-9);
        assert_relative_eq!(i.hs, 1200.0, epsilon = 1e-9);
        assert_relative_eq!(i.vs, 1190.0, epsilon = 1e-9);
        assert_relative_eq!(i.theta_rad, std::f64::consts::FRAC_PI_2, epsilon = 1e-12);
        // The principal point is where A images.
        let p = m.project(&(m.c + 3.0 * m.a)).unwrap();
        assert_relative_eq!(p.x, 511.2, epsilon = 1e-9);
        assert_relative_eq!(p.y, 515.7, epsilon = 1e-9);
    }

    #[test]
    fn unproject_inverts_project() {
        let m = camera();
        for &(x, y) in &[(0.0, 0.0), (1023.0, 0.0), (511.5, 511.5), (17.3, 999.9)] {
            let ray = m.unproject(&Point2::new(x, y)).unwrap();
            let back = m.project(&ray.at(7.5)).unwrap();
            assert!((back.x - x).abs() < 1e-9 && (back.y - y).abs() < 1e-9);
        }
    }

    #[test]
    fn rescale_in_jpl_convention() {
        // Halving: old pixel centres 0 and 1 average to new pixel centre 0 at x_old = 0.5.
        let m = camera();
        let s = m.rescaled(0.5, 0.5);
        let ray = m.unproject(&Point2::new(0.5, 0.5)).unwrap();
        let p = s.project(&ray.at(4.0)).unwrap();
        assert_relative_eq!(p.x, 0.0, epsilon = 1e-9);
        assert_relative_eq!(p.y, 0.0, epsilon = 1e-9);
    }

    #[test]
    fn degenerate_models_are_errors() {
        let z = Vector3::zeros();
        let a = Vector3::z();
        assert!(Cahv::new(z, z, Vector3::x(), Vector3::y()).is_err());
        assert!(Cahv::new(z, a, 5.0 * a, Vector3::y()).is_err());
        assert!(Cahv::new(z, a, Vector3::x(), 2.0 * Vector3::x()).is_err());
        assert!(Cahv::new(Vector3::new(f64::NAN, 0.0, 0.0), a, Vector3::x(), Vector3::y()).is_err());
        // A model built by hand past validation still never panics.
        let bad = Cahv { c: z, a, h: a, v: a };
        assert!(bad.unproject(&Point2::new(1.0, 2.0)).is_err());
        assert!(bad.info().is_err());
    }

    #[test]
    fn bad_points_are_errors() {
        let m = camera();
        assert!(matches!(m.project(&Vector3::new(f64::NAN, 0.0, 0.0)), Err(CameraError::NotFinite { .. })));
        assert!(matches!(m.project(&(m.c - m.a)), Err(CameraError::BehindCamera { .. })));
        assert!(m.project(&m.c).is_err());
        assert!(m.unproject(&Point2::new(f64::INFINITY, 0.0)).is_err());
    }
}
