//! The rover image network (Li et al. 2004, "Bundle Adjustment"): image blocks on adjustable poses.
//!
//! A block is one rigid body — a single image's exterior orientation, or the mast head of a stereo
//! pair — whose pose `t_site_body` is adjusted. Each block carries one or more sensors: a
//! `camera::CameraModel` (CAHV, CAHVOR, CAHVORE, pinhole) expressed in the body frame, i.e. with
//! the known rig (left→right baseline, mast calibration) already applied
//! (`model.transformed_by(&t_body_cam)`). The tie points are 3-D points in the site frame;
//! orbital landmarks enter as [`crate::PointPrior`]s (control points with σ) or, when their map
//! has an unknown common translation, as observations of the map's plan-view sensor
//! ([`PoseBlock::plan_sensor`]) from a block that is the map frame; onboard / VO poses as
//! [`crate::CameraPrior`]s with a full 6×6 covariance ([`pose_prior`]), or their motion between
//! consecutive blocks as [`crate::RelativePrior`]s ([`relative_vector`]; residual
//! `[Log(R_rel R̄ᵀ); t_rel − t̄]` in the `from` body frame).
//!
//! # Conventions
//!
//! The block state is `[ω; t]`: `ω` the rotation vector of `r_site_body` (radians), `t` the
//! position of the body origin in the site frame (metres). Steps and Jacobians are a **left**
//! perturbation in the site frame, tangent `[δθ; δt]`: `t_site_body ← exp(δ)·t_site_body`,
//! `exp(δ)·x = Exp(δθ)·x + δt`. So `∂p_body/∂[δθ; δt] = r_body_site·[[X]ₓ  −I]` for a site point
//! `X`, and `∂pixel/∂X = ∂pixel/∂p_body · r_body_site`.
//!
//! # Incremental mode
//!
//! [`carry_forward`] turns the adjusted recent blocks of one step, with their marginal covariance
//! from [`crate::covariance()`], into priors for the next step, so that a new sol's images are
//! adjusted together with the recent ones at bounded cost. The earlier observations are not
//! repeated in the new step (they are summarised by the priors), so nothing is counted twice.

use camera::CameraModel;
use mars_frames::pose::{Frame, Pose};
use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use crate::error::{BundleError, Result};
use crate::problem::{CameraBlock, CameraPrior, Observation, Prediction, Problem};
use crate::solve::{Covariance, Solution};

/// Image blocks whose sensors are camera models in the body frame.
#[derive(Debug, Clone)]
pub struct PoseBlock {
    /// The sensors, indexed by [`Observation::sensor`]; each model in the body frame.
    pub sensors: Vec<CameraModel>,
    /// The sensor index of an orthographic plan-view sensor, if any (an index past `sensors`):
    /// its observation is the body-frame `(x, y)` of the point in metres. With the block the
    /// frame of an orbital map (`t_site_map`, map axes east, north, up), that is the point's map
    /// easting and northing, so orbital landmarks are control points on an adjustable map
    /// translation ([`PLAN_SENSOR`]).
    pub plan_sensor: Option<u32>,
}

/// The conventional index of the plan-view sensor: past any camera list.
pub const PLAN_SENSOR: u32 = u32::MAX;

impl PoseBlock {
    /// Camera sensors only.
    pub fn new(sensors: Vec<CameraModel>) -> Self {
        Self { sensors, plan_sensor: None }
    }

    /// Camera sensors and the plan-view sensor at [`PLAN_SENSOR`].
    pub fn with_plan_sensor(sensors: Vec<CameraModel>) -> Self {
        Self { sensors, plan_sensor: Some(PLAN_SENSOR) }
    }

    fn is_plan(&self, sensor: u32) -> bool {
        self.plan_sensor == Some(sensor)
    }
}

/// `[ω; t]` of the motion `t_from_to = t_site_from⁻¹ · t_site_to` between two block states (the
/// mean of a [`crate::RelativePrior`] on pose blocks).
pub fn relative_vector(from: &SVector<f64, 6>, to: &SVector<f64, 6>) -> SVector<f64, 6> {
    let (ra, ta) = split(from);
    let (rb, tb) = split(to);
    let r = ra.inverse() * rb;
    let t = ra.inverse() * (tb - ta);
    let w = log_rot(&r);
    SVector::<f64, 6>::new(w.x, w.y, w.z, t.x, t.y, t.z)
}

/// The network problem: 6-parameter pose blocks.
pub type NetworkProblem = Problem<6, PoseBlock>;

/// `[ω; t]` of a pose.
pub fn pose_vector<A: Frame, B: Frame>(t_a_b: &Pose<A, B>) -> SVector<f64, 6> {
    let w = t_a_b.rotation().scaled_axis();
    let t = t_a_b.translation();
    SVector::<f64, 6>::new(w.x, w.y, w.z, t.x, t.y, t.z)
}

/// The pose of a `[ω; t]` vector.
pub fn vector_pose<A: Frame, B: Frame>(v: &SVector<f64, 6>) -> Pose<A, B> {
    let r = UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2]));
    Pose::from_isometry(Isometry3::from_parts(Translation3::new(v[3], v[4], v[5]), r))
}

/// The rotation vector of `r` through its quaternion (atan2: exact near the identity, where the
/// matrix trace's acos loses half the digits or, rounded past one, gives NaN).
fn log_rot(r: &Rotation3<f64>) -> Vector3<f64> {
    UnitQuaternion::from_rotation_matrix(r).scaled_axis()
}

fn split(v: &SVector<f64, 6>) -> (Rotation3<f64>, Vector3<f64>) {
    (Rotation3::new(Vector3::new(v[0], v[1], v[2])), Vector3::new(v[3], v[4], v[5]))
}

impl CameraBlock<6> for PoseBlock {
    /// `(r_site_body, p_site_body)`.
    type Prepared = (Rotation3<f64>, Vector3<f64>);

    fn prepare(&self, c: &SVector<f64, 6>) -> Self::Prepared {
        split(c)
    }

    fn project(&self, c: &Self::Prepared, sensor: u32, x: &Vector3<f64>) -> Option<Prediction<6>> {
        let (r, t) = *c;
        let rt = r.matrix().transpose();
        let p_body = rt * (x - t);
        let (pixel, jp) = if self.is_plan(sensor) {
            (nalgebra::Vector2::new(p_body.x, p_body.y), rt.fixed_rows::<2>(0).into_owned())
        } else {
            let model = self.sensors.get(sensor as usize)?;
            let pr = model.project_with_jacobians(&p_body).ok()?;
            (pr.pixel.coords, pr.d_pixel_d_point * rt)
        };
        let mut jc = SMatrix::<f64, 2, 6>::zeros();
        jc.fixed_view_mut::<2, 3>(0, 0).copy_from(&(jp * x.cross_matrix()));
        jc.fixed_view_mut::<2, 3>(0, 3).copy_from(&(-jp));
        Some(Prediction { pixel, d_pixel_d_camera: jc, d_pixel_d_point: jp })
    }

    fn predict(&self, c: &Self::Prepared, sensor: u32, x: &Vector3<f64>) -> Option<nalgebra::Vector2<f64>> {
        let (r, t) = *c;
        let p_body = r.inverse() * (x - t);
        if self.is_plan(sensor) {
            return Some(nalgebra::Vector2::new(p_body.x, p_body.y));
        }
        let model = self.sensors.get(sensor as usize)?;
        model.project(&p_body).ok().map(|p| p.coords)
    }

    /// `[Log(R_rel · R_meanᵀ); t_rel − t_mean]` of the motion `t_from_to` against `mean`: the
    /// rotation and translation errors in the `from` body frame (where odometry states them).
    fn relative(
        &self,
        from: &SVector<f64, 6>,
        to: &SVector<f64, 6>,
        mean: &SVector<f64, 6>,
    ) -> Option<SVector<f64, 6>> {
        let rel = relative_vector(from, to);
        let (rr, tr) = split(&rel);
        let (rm, tm) = split(mean);
        let w = log_rot(&(rr * rm.inverse()));
        let dt = tr - tm;
        let v = SVector::<f64, 6>::new(w.x, w.y, w.z, dt.x, dt.y, dt.z);
        v.iter().all(|x| x.is_finite()).then_some(v)
    }

    fn retract(&self, c: &SVector<f64, 6>, d: &SVector<f64, 6>) -> SVector<f64, 6> {
        let (r, t) = split(c);
        let e = Rotation3::new(Vector3::new(d[0], d[1], d[2]));
        let r2 = e * r;
        let t2 = e * t + Vector3::new(d[3], d[4], d[5]);
        let w = log_rot(&r2);
        SVector::<f64, 6>::new(w.x, w.y, w.z, t2.x, t2.y, t2.z)
    }

    fn local(&self, c: &SVector<f64, 6>, mean: &SVector<f64, 6>) -> SVector<f64, 6> {
        let (ra, ta) = split(c);
        let (rm, tm) = split(mean);
        let dr = ra * rm.inverse();
        let w = log_rot(&dr);
        let dt = ta - dr * tm;
        SVector::<f64, 6>::new(w.x, w.y, w.z, dt.x, dt.y, dt.z)
    }
}

/// Builds a network problem: `t_site_body` of each block, the initial tie points (site frame),
/// the sensors (camera models in the body frame) and the observations (pixels with σ).
pub fn network_problem<A: Frame, B: Frame>(
    sensors: Vec<CameraModel>,
    poses: &[Pose<A, B>],
    points: Vec<Vector3<f64>>,
    observations: Vec<Observation>,
) -> Result<NetworkProblem> {
    for (i, o) in observations.iter().enumerate() {
        if o.sensor as usize >= sensors.len() && o.sensor != PLAN_SENSOR {
            return Err(BundleError::BadIndex {
                observation: i,
                what: "sensor",
                index: o.sensor as usize,
                count: sensors.len(),
            });
        }
    }
    Problem::new(PoseBlock::with_plan_sensor(sensors), poses.iter().map(pose_vector).collect(), points, observations)
}

/// A prior on block `camera` at `t_site_body` with a 6×6 covariance in the tangent `[δθ; δt]`
/// (rad², m²; a left perturbation in the site frame).
pub fn pose_prior<A: Frame, B: Frame>(
    camera: usize,
    t_site_body: &Pose<A, B>,
    covariance: &Matrix6<f64>,
) -> Result<CameraPrior<6>> {
    CameraPrior::from_covariance(camera, pose_vector(t_site_body), covariance)
}

/// A control point's covariance from a σ per axis (m).
pub fn control_covariance(sigma_m: [f64; 3]) -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(sigma_m[0].powi(2), sigma_m[1].powi(2), sigma_m[2].powi(2)))
}

/// Priors for the next incremental step: block `keep[k]` of `solution` becomes camera `k` of the
/// next problem, with its adjusted pose as the mean and its marginal covariance.
pub fn carry_forward(
    solution: &Solution<6>,
    covariance: &Covariance<6>,
    keep: &[usize],
) -> Result<Vec<CameraPrior<6>>> {
    keep.iter()
        .enumerate()
        .map(|(k, &c)| {
            let mean = *solution.cameras.get(c).ok_or(BundleError::BadIndex {
                observation: 0,
                what: "camera",
                index: c,
                count: solution.cameras.len(),
            })?;
            CameraPrior::from_covariance(k, mean, &covariance.cameras[c])
        })
        .collect()
}
