//! The [`CameraModel`] enum over every model, its shared result types, linearisation to CAHV,
//! field of view, and [`CameraSpec`] (a model with its image size).

use std::path::Path;

use mars_frames::pose::{Frame, Pose};
use nalgebra::{Isometry3, Matrix2x3, Matrix2x6, Point2, Vector3};
use serde::{Deserialize, Serialize};

use crate::cahv::{Cahv, CahvInfo};
use crate::cahvor::Cahvor;
use crate::cahvore::Cahvore;
use crate::error::{CameraError, Result};
use crate::pinhole::Pinhole;

/// Border samples per image edge used when fitting a linear field (linearisation, rectification).
pub(crate) const BORDER_SAMPLES_PER_EDGE: usize = 64;
/// Bisection steps when fitting a field that must lie inside the input image.
const FIT_BISECTION_STEPS: usize = 52;

/// A ray in the model's frame: `origin + t · direction`, `t > 0`, `direction` of unit length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ray {
    /// Where the ray starts (the centre of projection, or CAHVORE's moving entrance pupil), m.
    pub origin: Vector3<f64>,
    /// Unit direction.
    pub direction: Vector3<f64>,
}

impl Ray {
    /// The point at distance `t_m` along the ray.
    pub fn at(&self, t_m: f64) -> Vector3<f64> {
        self.origin + t_m * self.direction
    }
}

/// A projection with its Jacobians.
///
/// `d_pixel_d_pose` is with respect to a **left** perturbation of the camera in the model's frame:
/// the model becomes `model.transformed(&exp(δ))` with `exp(δ)·x = Exp(δθ)·x + δt`, tangent order
/// `[δθ; δt]` (rotation first, radians, then translation, metres). Because that moves the point
/// by `exp(δ)⁻¹` in the camera's eyes, `d_pixel_d_pose = d_pixel_d_point · [ [p]ₓ  −I ]`.
/// The same holds for a left perturbation of the rover pose `t_site_rover` when the model is
/// carried into the site frame by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Pixel `(sample, line)`.
    pub pixel: Point2<f64>,
    /// `∂pixel/∂p`, 2×3, pixels per metre.
    pub d_pixel_d_point: Matrix2x3<f64>,
    /// `∂pixel/∂[δθ; δt]`, 2×6.
    pub d_pixel_d_pose: Matrix2x6<f64>,
}

/// `d_pixel_d_point · [ [p]ₓ  −I ]` (see [`Projection`]).
pub(crate) fn pose_jacobian(j: &Matrix2x3<f64>, p: &Vector3<f64>) -> Matrix2x6<f64> {
    let jr = j * p.cross_matrix();
    let mut out = Matrix2x6::zeros();
    out.fixed_view_mut::<2, 3>(0, 0).copy_from(&jr);
    out.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-j));
    out
}

/// Ranges (metres) at which [`refine_ray`] puts a ray's points back on the forward model.
const REFINE_RANGES_M: [f64; 2] = [1.0, 100.0];
/// Gauss–Newton steps of [`refine_ray`], and the pixel residual at which it stops.
const REFINE_STEPS: usize = 10;
const REFINE_TOLERANCE_PX: f64 = 1e-11;

/// Moves the points of an approximate `ray` of pixel `px` (at [`REFINE_RANGES_M`], across the
/// ray) until the forward model `project` puts them on `px`, and returns the ray through them —
/// through the old origin when `move_origin` is false (models whose rays all pass through `C`).
/// Used where an analytic inverse takes `|O| = 1` and the model keeps `O` as given.
pub(crate) fn refine_ray(
    project: impl Fn(&Vector3<f64>) -> Result<Projection>,
    px: &Point2<f64>,
    ray: Ray,
    move_origin: bool,
) -> Result<Ray> {
    let d = ray.direction;
    let e1 = d.cross(&if d.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }).normalize();
    let e2 = d.cross(&e1);
    let mut refined = [Vector3::zeros(); 2];
    for (slot, &t) in refined.iter_mut().zip(&REFINE_RANGES_M) {
        let mut p = ray.at(t);
        for _ in 0..REFINE_STEPS {
            let pr = project(&p)?;
            let r = px - pr.pixel;
            if r.norm() < REFINE_TOLERANCE_PX {
                break;
            }
            let j = pr.d_pixel_d_point;
            let m = nalgebra::Matrix2::from_columns(&[j * e1, j * e2]);
            let step = m.lu().solve(&r).ok_or(CameraError::OutsideDomain { x: px.x, y: px.y })?;
            p += step.x * e1 + step.y * e2;
        }
        *slot = p;
    }
    let origin =
        if move_origin { refined[0] - (refined[1] - refined[0]).normalize() * REFINE_RANGES_M[0] } else { ray.origin };
    let far = refined[1] - origin;
    let n = far.norm();
    if !(n.is_finite() && n > 0.0) {
        return Err(CameraError::OutsideDomain { x: px.x, y: px.y });
    }
    Ok(Ray { origin, direction: far / n })
}

/// An image size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ImageSize {
    /// Samples per line.
    pub width: usize,
    /// Lines.
    pub height: usize,
}

impl ImageSize {
    /// A size.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height }
    }

    /// The centre of the image in the JPL convention, `((w − 1)/2, (h − 1)/2)`.
    pub fn centre(&self) -> Point2<f64> {
        Point2::new((self.width as f64 - 1.0) / 2.0, (self.height as f64 - 1.0) / 2.0)
    }

    /// Whether a pixel lies within `[0, w − 1] × [0, h − 1]` (pixel centres).
    pub fn contains(&self, px: &Point2<f64>) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x <= self.width as f64 - 1.0 && px.y <= self.height as f64 - 1.0
    }

    /// Pixels (centres) around the border, `per_edge` on each edge, corners included.
    pub(crate) fn border(&self, per_edge: usize) -> Vec<Point2<f64>> {
        let (w, h) = (self.width as f64 - 1.0, self.height as f64 - 1.0);
        let n = per_edge.max(2);
        let mut out = Vec::with_capacity(4 * n);
        for i in 0..n {
            let t = i as f64 / (n - 1) as f64;
            out.push(Point2::new(t * w, 0.0));
            out.push(Point2::new(t * w, h));
            out.push(Point2::new(0.0, t * h));
            out.push(Point2::new(w, t * h));
        }
        out
    }

    fn check(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::InvalidParameter {
                name: "image size",
                value: (self.width.min(self.height)) as f64,
                expected: "width and height ≥ 1",
            });
        }
        Ok(())
    }
}

/// How a linear field is fitted to the field of another image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Coverage {
    /// The output image contains every border pixel of the input (no input pixel is lost; the
    /// output's corners may see outside the input).
    Full,
    /// Every output border pixel sees inside the input image (no empty output pixel; some input
    /// field is cut).
    #[default]
    Inside,
}

/// Field of view, radians: angles between the rays through opposite outer pixel edges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FieldOfView {
    /// Between the middles of the left and right edges.
    pub horizontal_rad: f64,
    /// Between the middles of the top and bottom edges.
    pub vertical_rad: f64,
    /// Between the upper-left and lower-right corners.
    pub diagonal_rad: f64,
}

/// Any of the camera models, in the frame its vectors are given in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum CameraModel {
    /// Linear CAHV.
    Cahv(Cahv),
    /// CAHVOR: CAHV plus radial distortion about `O`.
    Cahvor(Cahvor),
    /// CAHVORE: CAHVOR plus a moving entrance pupil and the perspective/fisheye/general
    /// linearity.
    Cahvore(Cahvore),
    /// Pinhole with Brown–Conrady radial-tangential distortion.
    Pinhole(Pinhole),
}

impl From<Cahv> for CameraModel {
    fn from(m: Cahv) -> Self {
        Self::Cahv(m)
    }
}
impl From<Cahvor> for CameraModel {
    fn from(m: Cahvor) -> Self {
        Self::Cahvor(m)
    }
}
impl From<Cahvore> for CameraModel {
    fn from(m: Cahvore) -> Self {
        Self::Cahvore(m)
    }
}
impl From<Pinhole> for CameraModel {
    fn from(m: Pinhole) -> Self {
        Self::Pinhole(m)
    }
}

impl CameraModel {
    /// The model's name (`"CAHV"`, `"CAHVOR"`, `"CAHVORE"`, `"pinhole"`).
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Cahv(_) => "CAHV",
            Self::Cahvor(_) => "CAHVOR",
            Self::Cahvore(_) => "CAHVORE",
            Self::Pinhole(_) => "pinhole",
        }
    }

    /// Checks the model's parameters.
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Cahv(m) => m.validate(),
            Self::Cahvor(m) => m.validate(),
            Self::Cahvore(m) => m.validate(),
            Self::Pinhole(m) => m.validate(),
        }
    }

    /// Projects a point of the model's frame to a pixel `(sample, line)`.
    pub fn project(&self, p: &Vector3<f64>) -> Result<Point2<f64>> {
        match self {
            Self::Cahv(m) => m.project(p),
            Self::Cahvor(m) => m.project(p),
            Self::Cahvore(m) => m.project(p),
            Self::Pinhole(m) => m.project(p),
        }
    }

    /// Projection with the Jacobians with respect to the point and the camera pose (see
    /// [`Projection`] for the perturbation).
    pub fn project_with_jacobians(&self, p: &Vector3<f64>) -> Result<Projection> {
        match self {
            Self::Cahv(m) => m.project_with_jacobians(p),
            Self::Cahvor(m) => m.project_with_jacobians(p),
            Self::Cahvore(m) => m.project_with_jacobians(p),
            Self::Pinhole(m) => m.project_with_jacobians(p),
        }
    }

    /// The ray of a pixel.
    pub fn unproject(&self, px: &Point2<f64>) -> Result<Ray> {
        match self {
            Self::Cahv(m) => m.unproject(px),
            Self::Cahvor(m) => m.unproject(px),
            Self::Cahvore(m) => m.unproject(px),
            Self::Pinhole(m) => m.unproject(px),
        }
    }

    /// The same camera moved by `iso` (rotates `C, A, H, V, O` and translates `C`; for the
    /// pinhole, `t_world_cam ← iso · t_world_cam`). A rover-frame model becomes a site-frame model
    /// with `model.transformed(&t_site_rover.iso)`.
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        match self {
            Self::Cahv(m) => Self::Cahv(m.transformed(iso)),
            Self::Cahvor(m) => Self::Cahvor(m.transformed(iso)),
            Self::Cahvore(m) => Self::Cahvore(m.transformed(iso)),
            Self::Pinhole(m) => Self::Pinhole(m.transformed(iso)),
        }
    }

    /// The model carried by a frame-tagged pose: a model in frame `B` becomes the model in frame
    /// `A` (`t_site_rover` takes a rover-frame MER model to the site frame).
    pub fn transformed_by<A: Frame, B: Frame>(&self, t_a_b: &Pose<A, B>) -> Self {
        self.transformed(&t_a_b.iso)
    }

    /// The model of the image resampled by `sx`, `sy` (new pixels per old pixel) in the JPL
    /// pixel convention (`x' = (x + ½)·sx − ½`).
    pub fn rescaled(&self, sx: f64, sy: f64) -> Self {
        match self {
            Self::Cahv(m) => Self::Cahv(m.rescaled(sx, sy)),
            Self::Cahvor(m) => Self::Cahvor(m.rescaled(sx, sy)),
            Self::Cahvore(m) => Self::Cahvore(m.rescaled(sx, sy)),
            Self::Pinhole(m) => Self::Pinhole(m.rescaled(sx, sy)),
        }
    }

    /// The centre of projection `C` (for the pinhole, the camera position; for CAHVORE, the
    /// entrance pupil on the axis).
    pub fn centre(&self) -> Vector3<f64> {
        match self {
            Self::Cahv(m) => m.c,
            Self::Cahvor(m) => m.c,
            Self::Cahvore(m) => m.c,
            Self::Pinhole(m) => m.t_world_cam.translation.vector,
        }
    }

    /// The linear part `C, A, H, V` of the model (for the pinhole, its CAHV equivalent without
    /// distortion).
    pub fn linear_part(&self) -> Result<Cahv> {
        match self {
            Self::Cahv(m) => Ok(*m),
            Self::Cahvor(m) => Ok(m.linear_part()),
            Self::Cahvore(m) => Ok(m.linear_part()),
            Self::Pinhole(m) => m.linear_part(),
        }
    }

    /// `hc, vc, hs, vs, H', V'` of the model's linear part.
    pub fn cahv_info(&self) -> Result<CahvInfo> {
        self.linear_part()?.info()
    }

    /// The field of view of an image of `size`, from the rays through the outer pixel edges.
    pub fn field_of_view(&self, size: ImageSize) -> Result<FieldOfView> {
        size.check()?;
        let (w, h) = (size.width as f64, size.height as f64);
        let c = size.centre();
        let dir = |x: f64, y: f64| -> Result<Vector3<f64>> { Ok(self.unproject(&Point2::new(x, y))?.direction) };
        let angle = |a: Vector3<f64>, b: Vector3<f64>| a.cross(&b).norm().atan2(a.dot(&b));
        Ok(FieldOfView {
            horizontal_rad: angle(dir(-0.5, c.y)?, dir(w - 0.5, c.y)?),
            vertical_rad: angle(dir(c.x, -0.5)?, dir(c.x, h - 0.5)?),
            diagonal_rad: angle(dir(-0.5, -0.5)?, dir(w - 0.5, h - 0.5)?),
        })
    }

    /// The linear (CAHV) model of the same camera for an image of `output` size, as JPL's
    /// linearized products: same `C`; `A` along the ray of the input image's centre, so that ray
    /// images at the output's centre `((w − 1)/2, (h − 1)/2)`; square, orthogonal pixels with
    /// `H'` along the input's horizontal; the focal length chosen so that the output covers the
    /// input's field as `coverage` says. See `docs/notes/camera-models.md` §6.
    pub fn linearized(&self, input: ImageSize, output: ImageSize, coverage: Coverage) -> Result<Cahv> {
        input.check()?;
        output.check()?;
        let a = self.unproject(&input.centre())?.direction;
        let frame = axes_about(&a, &self.cahv_info()?)?;
        let f = fit_focal(&[(self, self.centre())], input, &frame, output, coverage)?;
        frame.cahv(self.centre(), f, output)
    }

    /// Parses a model from RON text and validates it; `file` names the source in errors.
    pub fn from_ron_str(text: &str, file: &str) -> Result<Self> {
        let m: Self = ron::from_str(text)
            .map_err(|source| CameraError::Ron { file: file.to_owned(), source: Box::new(source) })?;
        m.validate()?;
        Ok(m)
    }

    /// The model as RON text.
    pub fn to_ron_string(&self) -> String {
        // Serialising plain numbers and vectors cannot fail; an empty string would be reported by
        // the reader.
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default()).unwrap_or_default()
    }
}

/// An orthonormal linear-camera frame `(H₀, V₀, A₀)`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinearFrame {
    pub h0: Vector3<f64>,
    pub v0: Vector3<f64>,
    pub a0: Vector3<f64>,
}

impl LinearFrame {
    /// Tangents `(d·H₀/d·A₀, d·V₀/d·A₀)` of a direction; `None` at or beyond 90° from `A₀`.
    fn tangents(&self, d: &Vector3<f64>) -> Option<(f64, f64)> {
        let z = d.dot(&self.a0);
        if z <= 1e-12 {
            return None;
        }
        Some((d.dot(&self.h0) / z, d.dot(&self.v0) / z))
    }

    /// The direction of an output pixel for focal length `f`.
    fn direction(&self, px: &Point2<f64>, f: f64, output: ImageSize) -> Vector3<f64> {
        let c = output.centre();
        (self.a0 + (px.x - c.x) / f * self.h0 + (px.y - c.y) / f * self.v0).normalize()
    }

    /// The CAHV model at `c` with focal length `f` (pixels) and the principal point at the
    /// output's centre.
    pub(crate) fn cahv(&self, c: Vector3<f64>, f: f64, output: ImageSize) -> Result<Cahv> {
        let pp = output.centre();
        Cahv::new(c, self.a0, f * self.h0 + pp.x * self.a0, f * self.v0 + pp.y * self.a0)
    }
}

/// Axes about `a`: `H₀` is the input's `H'` made orthogonal to `a`, `V₀ = ±a × H₀` on the side of
/// the input's `V'`.
pub(crate) fn axes_about(a: &Vector3<f64>, info: &CahvInfo) -> Result<LinearFrame> {
    axes_with_horizontal(a, &info.h_prime, &info.v_prime)
}

/// Axes with `A₀ = a/|a|`, `H₀` = `h` made orthogonal to `A₀`, and `V₀ = ±A₀ × H₀` on the side of
/// `v_hint`.
pub(crate) fn axes_with_horizontal(a: &Vector3<f64>, h: &Vector3<f64>, v_hint: &Vector3<f64>) -> Result<LinearFrame> {
    let degenerate = CameraError::DegenerateModel { model: "linear frame", reason: "axis parallel to H'" };
    let a0 =
        a.try_normalize(1e-12).ok_or(CameraError::DegenerateModel { model: "linear frame", reason: "zero axis" })?;
    let h0 = (h - h.dot(&a0) * a0).try_normalize(1e-9).ok_or(degenerate)?;
    let mut v0 = a0.cross(&h0);
    if v0.dot(v_hint) < 0.0 {
        v0 = -v0;
    }
    Ok(LinearFrame { h0, v0, a0 })
}

/// Fits the focal length (pixels) of a linear camera with frame `frame` and image `output` to the
/// fields of one or more models (each with the centre the linear camera will have).
pub(crate) fn fit_focal(
    models: &[(&CameraModel, Vector3<f64>)],
    input: ImageSize,
    frame: &LinearFrame,
    output: ImageSize,
    coverage: Coverage,
) -> Result<f64> {
    let c = output.centre();
    let (half_w, half_h) = (c.x.max(0.5), c.y.max(0.5));
    let wide = || CameraError::DegenerateModel { model: "linearisation", reason: "field reaches 90° from the axis" };
    // Full coverage: the largest focal length that keeps every input border ray inside.
    let mut f_full = f64::INFINITY;
    for (m, _) in models {
        for px in input.border(BORDER_SAMPLES_PER_EDGE) {
            let d = m.unproject(&px)?.direction;
            let (tx, ty) = frame.tangents(&d).ok_or_else(wide)?;
            if tx.abs() > 1e-15 {
                f_full = f_full.min(half_w / tx.abs());
            }
            if ty.abs() > 1e-15 {
                f_full = f_full.min(half_h / ty.abs());
            }
        }
    }
    if !(f_full.is_finite() && f_full > 0.0) {
        return Err(wide());
    }
    if coverage == Coverage::Full {
        return Ok(f_full);
    }
    // Inside: the smallest focal length whose output border sees only inside every input.
    // Every output border pixel is checked, so that no output pixel between samples is lost.
    let output_border = output.border(output.width.max(output.height));
    let inside = |f: f64| -> bool {
        models.iter().all(|(m, centre)| {
            output_border.iter().all(|px| {
                let p = centre + frame.direction(px, f, output);
                m.project(&p).map(|q| input.contains(&q)).unwrap_or(false)
            })
        })
    };
    let (mut lo, mut hi) = (f_full, f_full);
    let mut shrink = 0;
    while inside(lo) && shrink < 60 {
        // Unusual fields (pincushion): the full-coverage focal length already sees inside.
        hi = lo;
        lo *= 0.5;
        shrink += 1;
    }
    let mut grow = 0;
    while !inside(hi) {
        hi *= 2.0;
        grow += 1;
        if grow > 60 {
            return Err(CameraError::NotConverged { iterations: grow, residual_px: f64::NAN });
        }
    }
    for _ in 0..FIT_BISECTION_STEPS {
        let mid = 0.5 * (lo + hi);
        if inside(mid) { hi = mid } else { lo = mid }
    }
    Ok(hi)
}

/// A camera: a name, its model and its image size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSpec {
    /// The camera's name (`"navcam_left"`).
    pub name: String,
    /// The model, in the frame its vectors are given in.
    pub model: CameraModel,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
}

impl CameraSpec {
    /// The image size.
    pub fn size(&self) -> ImageSize {
        ImageSize::new(self.width, self.height)
    }

    /// The same camera for an image of `width × height` (the model rescaled in the JPL
    /// convention, e.g. a 1024² camera binned to 256² for tests).
    pub fn resized(&self, width: usize, height: usize) -> Result<Self> {
        self.size().check()?;
        ImageSize::new(width, height).check()?;
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Ok(Self { name: self.name.clone(), model: self.model.rescaled(sx, sy), width, height })
    }

    /// The field of view of the whole image.
    pub fn field_of_view(&self) -> Result<FieldOfView> {
        self.model.field_of_view(self.size())
    }

    /// The camera moved by `iso`.
    pub fn transformed(&self, iso: &Isometry3<f64>) -> Self {
        Self { model: self.model.transformed(iso), ..self.clone() }
    }

    /// Parses a camera from RON text and validates it; `file` names the source in errors.
    pub fn from_ron_str(text: &str, file: &str) -> Result<Self> {
        let c: Self = ron::from_str(text)
            .map_err(|source| CameraError::Ron { file: file.to_owned(), source: Box::new(source) })?;
        c.model.validate()?;
        c.size().check()?;
        Ok(c)
    }

    /// Loads a camera from a RON file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).map_err(|source| CameraError::Io { path: path.to_path_buf(), source })?;
        Self::from_ron_str(&text, &path.display().to_string())
    }
}
