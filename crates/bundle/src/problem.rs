//! The general problem: cameras of `D` parameters, 3-D points, 2-D observations, priors.
//!
//! A camera model is anything that implements [`CameraBlock`]: the BAL Snavely camera
//! ([`crate::bal::Snavely`], `D = 9`) and the rover image network ([`crate::network::PoseBlock`],
//! `D = 6`). The solver ([`crate::solve`]) is written once, for any `D`.

use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};

use crate::error::{BundleError, Result};

/// A projection with its Jacobians.
#[derive(Debug, Clone, Copy)]
pub struct Prediction<const D: usize> {
    /// Predicted measurement (pixel or normalised image coordinates).
    pub pixel: Vector2<f64>,
    /// `∂pixel/∂camera` along the camera's tangent (see [`CameraBlock::retract`]).
    pub d_pixel_d_camera: SMatrix<f64, 2, D>,
    /// `∂pixel/∂point`.
    pub d_pixel_d_point: Matrix2x3<f64>,
}

/// A camera parameterisation: how it projects a point and how it is updated.
pub trait CameraBlock<const D: usize>: Sync {
    /// What is computed once per camera and evaluation (e.g. its rotation matrix).
    type Prepared: Send + Sync;
    /// Prepares `camera` for the projections of its observations.
    fn prepare(&self, camera: &SVector<f64, D>) -> Self::Prepared;
    /// The prediction of an observation by `sensor` of `point` from a prepared camera, with its
    /// Jacobians; `None` where the projection is undefined (point on the focal plane, outside the
    /// model).
    fn project(&self, camera: &Self::Prepared, sensor: u32, point: &Vector3<f64>) -> Option<Prediction<D>>;
    /// The prediction alone (the default evaluates the Jacobians too).
    fn predict(&self, camera: &Self::Prepared, sensor: u32, point: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.project(camera, sensor, point).map(|p| p.pixel)
    }
    /// The camera moved by a tangent step `delta` (the Jacobians are with respect to this step).
    fn retract(&self, camera: &SVector<f64, D>, delta: &SVector<f64, D>) -> SVector<f64, D>;
    /// The tangent `camera ⊖ mean` (so that `retract(mean, local(c, mean)) ≈ c`); used by priors,
    /// whose Jacobian is taken as the identity (exact at the mean).
    fn local(&self, camera: &SVector<f64, D>, mean: &SVector<f64, D>) -> SVector<f64, D>;
    /// The residual of a relative prior ([`RelativePrior`]): how far the motion from camera
    /// `from` to camera `to` is from `mean`, in a tangent whose covariance the prior states;
    /// `None` (the default) for a parameterisation without relative motion (BAL's camera). Its
    /// Jacobians are taken by central differences along [`Self::retract`].
    fn relative(
        &self,
        from: &SVector<f64, D>,
        to: &SVector<f64, D>,
        mean: &SVector<f64, D>,
    ) -> Option<SVector<f64, D>> {
        let _ = (from, to, mean);
        None
    }
}

/// One image measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The camera (parameter block) index.
    pub camera: usize,
    /// The point index.
    pub point: usize,
    /// Which sensor of the camera block took it (0 for BAL; left/right of a stereo pair).
    pub sensor: u32,
    /// The measurement, in the units of [`CameraBlock::project`] (pixels).
    pub pixel: [f64; 2],
    /// Its standard deviation, same units (isotropic), from matching; 1 for BAL.
    pub sigma_px: f64,
}

/// A Gaussian prior on a camera: `½ |sqrt_info · (camera ⊖ mean)|²`.
#[derive(Debug, Clone, Copy)]
pub struct CameraPrior<const D: usize> {
    /// The camera index.
    pub camera: usize,
    /// The prior mean.
    pub mean: SVector<f64, D>,
    /// An upper-triangular square root of the information matrix (`sqrt_infoᵀ·sqrt_info = Σ⁻¹`).
    pub sqrt_info: SMatrix<f64, D, D>,
}

impl<const D: usize> CameraPrior<D> {
    /// A prior from a mean and a full covariance (in the camera's tangent).
    pub fn from_covariance(camera: usize, mean: SVector<f64, D>, covariance: &SMatrix<f64, D, D>) -> Result<Self> {
        let sqrt_info = sqrt_information(covariance).ok_or(BundleError::Singular { what: "prior", index: camera })?;
        Ok(Self { camera, mean, sqrt_info })
    }
}

/// A Gaussian prior on the motion between two cameras (odometry, VO):
/// `½ |sqrt_info · relative(from, to, mean)|²` with [`CameraBlock::relative`].
#[derive(Debug, Clone, Copy)]
pub struct RelativePrior<const D: usize> {
    /// The camera the motion starts from.
    pub from: usize,
    /// The camera it ends at.
    pub to: usize,
    /// The measured motion, in the model's relative parameterisation.
    pub mean: SVector<f64, D>,
    /// An upper-triangular square root of the information matrix of the residual.
    pub sqrt_info: SMatrix<f64, D, D>,
}

impl<const D: usize> RelativePrior<D> {
    /// A relative prior from the measured motion and the covariance of its residual.
    pub fn from_covariance(
        from: usize,
        to: usize,
        mean: SVector<f64, D>,
        covariance: &SMatrix<f64, D, D>,
    ) -> Result<Self> {
        let sqrt_info =
            sqrt_information(covariance).ok_or(BundleError::Singular { what: "relative prior", index: to })?;
        Ok(Self { from, to, mean, sqrt_info })
    }
}

/// A Gaussian prior on a point (a ground control point, e.g. an orbital landmark).
#[derive(Debug, Clone, Copy)]
pub struct PointPrior {
    /// The point index.
    pub point: usize,
    /// The prior mean.
    pub mean: Vector3<f64>,
    /// Square root of the information matrix.
    pub sqrt_info: Matrix3<f64>,
}

impl PointPrior {
    /// A prior from a mean and a covariance.
    pub fn from_covariance(point: usize, mean: Vector3<f64>, covariance: &Matrix3<f64>) -> Result<Self> {
        let sqrt_info = sqrt_information(covariance).ok_or(BundleError::Singular { what: "prior", index: point })?;
        Ok(Self { point, mean, sqrt_info })
    }
}

/// `R` with `Rᵀ R = Σ⁻¹` (the transposed Cholesky factor of the information), or `None` when `Σ`
/// is not positive definite.
pub fn sqrt_information<const N: usize>(covariance: &SMatrix<f64, N, N>) -> Option<SMatrix<f64, N, N>> {
    let info = covariance.try_inverse()?;
    let info = (info + info.transpose()) * 0.5;
    let l = info.cholesky()?.l();
    Some(l.transpose())
}

/// A bundle-adjustment problem.
#[derive(Debug, Clone)]
pub struct Problem<const D: usize, M> {
    /// The camera model.
    pub model: M,
    /// Camera parameters.
    pub cameras: Vec<SVector<f64, D>>,
    /// Points.
    pub points: Vec<Vector3<f64>>,
    /// Observations.
    pub observations: Vec<Observation>,
    /// Cameras held fixed (the datum), one flag per camera.
    pub camera_fixed: Vec<bool>,
    /// Parameters held fixed within free cameras (e.g. the intrinsics of a BAL camera); empty for
    /// none, else one mask per camera.
    pub param_fixed: Vec<[bool; D]>,
    /// Points held fixed (known control), one flag per point.
    pub point_fixed: Vec<bool>,
    /// Camera priors (onboard / VO poses, or an earlier solution's marginals).
    pub camera_priors: Vec<CameraPrior<D>>,
    /// Point priors (control points with σ).
    pub point_priors: Vec<PointPrior>,
    /// Priors on the motion between two cameras (needs [`CameraBlock::relative`]).
    pub relative_priors: Vec<RelativePrior<D>>,
}

impl<const D: usize, M: CameraBlock<D>> Problem<D, M> {
    /// A problem with nothing fixed and no priors; indices and values are checked.
    pub fn new(
        model: M,
        cameras: Vec<SVector<f64, D>>,
        points: Vec<Vector3<f64>>,
        observations: Vec<Observation>,
    ) -> Result<Self> {
        let p = Self {
            model,
            camera_fixed: vec![false; cameras.len()],
            point_fixed: vec![false; points.len()],
            cameras,
            points,
            observations,
            param_fixed: Vec::new(),
            camera_priors: Vec::new(),
            point_priors: Vec::new(),
            relative_priors: Vec::new(),
        };
        p.validate()?;
        Ok(p)
    }

    /// Checks every index and value (called by the solver too).
    pub fn validate(&self) -> Result<()> {
        let (nc, np) = (self.cameras.len(), self.points.len());
        for (i, c) in self.cameras.iter().enumerate() {
            if c.iter().any(|v| !v.is_finite()) {
                return Err(BundleError::NotFinite { what: "camera", index: i });
            }
        }
        for (i, p) in self.points.iter().enumerate() {
            if p.iter().any(|v| !v.is_finite()) {
                return Err(BundleError::NotFinite { what: "point", index: i });
            }
        }
        for (i, o) in self.observations.iter().enumerate() {
            if o.camera >= nc {
                return Err(BundleError::BadIndex { observation: i, what: "camera", index: o.camera, count: nc });
            }
            if o.point >= np {
                return Err(BundleError::BadIndex { observation: i, what: "point", index: o.point, count: np });
            }
            if !o.pixel[0].is_finite() || !o.pixel[1].is_finite() {
                return Err(BundleError::NotFinite { what: "observation", index: i });
            }
            if !(o.sigma_px.is_finite() && o.sigma_px > 0.0) {
                return Err(BundleError::NotFinite { what: "sigma", index: i });
            }
        }
        if self.camera_fixed.len() != nc || self.point_fixed.len() != np {
            return Err(BundleError::BadIndex {
                observation: 0,
                what: "fixed-flag",
                index: self.camera_fixed.len(),
                count: nc,
            });
        }
        if !self.param_fixed.is_empty() && self.param_fixed.len() != nc {
            return Err(BundleError::BadIndex {
                observation: 0,
                what: "param-mask",
                index: self.param_fixed.len(),
                count: nc,
            });
        }
        for pr in &self.camera_priors {
            if pr.camera >= nc {
                return Err(BundleError::BadIndex {
                    observation: 0,
                    what: "camera prior",
                    index: pr.camera,
                    count: nc,
                });
            }
        }
        for (i, pr) in self.relative_priors.iter().enumerate() {
            for c in [pr.from, pr.to] {
                if c >= nc {
                    return Err(BundleError::BadIndex { observation: i, what: "relative prior", index: c, count: nc });
                }
            }
            if pr.from == pr.to {
                return Err(BundleError::BadIndex {
                    observation: i,
                    what: "relative prior (from = to)",
                    index: pr.to,
                    count: nc,
                });
            }
            if self.model.relative(&self.cameras[pr.from], &self.cameras[pr.to], &pr.mean).is_none() {
                return Err(BundleError::Unsupported { what: "relative priors", index: i });
            }
        }
        for pr in &self.point_priors {
            if pr.point >= np {
                return Err(BundleError::BadIndex { observation: 0, what: "point prior", index: pr.point, count: np });
            }
        }
        Ok(())
    }

    /// Whether the datum is fixed: a fixed camera, a camera prior, or three control points.
    pub fn check_datum(&self) -> Result<()> {
        if self.camera_fixed.iter().any(|&f| f) || !self.camera_priors.is_empty() {
            return Ok(());
        }
        let control = self.point_fixed.iter().filter(|&&f| f).count() + self.point_priors.len();
        if control >= 3 { Ok(()) } else { Err(BundleError::GaugeFreedom { control_points: control }) }
    }
}
