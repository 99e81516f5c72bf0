//! `bundle`: sparse bundle adjustment with covariance, for the rover's image network and for the
//! public BAL benchmark.
//!
//! - [`problem`]: a general problem — cameras of `D` parameters ([`CameraBlock`]), 3-D points,
//!   observations with σ, fixed cameras / parameters / points, Gaussian priors on cameras (full
//!   `D×D` covariance) and points (control points).
//! - [`solve()`]: Levenberg–Marquardt on the Schur complement of the points, the reduced camera
//!   system factored densely (small) or by faer's sparse Cholesky with an AMD ordering whose
//!   symbolic factorisation is reused; Jacobians and the Schur build in parallel (rayon); Huber and
//!   Cauchy losses; outlier rejection; explicit gauge ([`Gauge`]).
//! - [`covariance()`]: the marginal covariance of every camera and of requested points from the
//!   reduced camera system only.
//! - [`bal`]: the BAL reader and Snavely's camera; [`network`]: the rover image network (CAHV /
//!   CAHVOR / CAHVORE cameras on adjustable poses, stereo rigs, pose priors, control points,
//!   incremental adjustment).
//!
//! Derivations: docs/notes/bundle.md.
//!
//! # Conventions
//!
//! - Residuals are `predicted − measured`, whitened by the observation's σ; the cost is
//!   `½ Σ ρ(|r/σ|²)` plus `½|prior residual|²`, as Ceres reports it.
//! - Camera Jacobians are taken along [`CameraBlock::retract`]: additive for the BAL camera (as in
//!   Ceres), a **left** perturbation `[δθ; δt]` (rotation first, radians, then metres) of the pose
//!   `t_site_body` for the rover network (`network`).
//! - Pixels follow the camera model's convention (JPL `(sample, line)` for `camera::CameraModel`).
//!
//! # Example
//!
//! ```
//! use bundle::bal::parse_bal;
//! use bundle::{Gauge, SolverConfig, solve};
//! // Two cameras looking down −Z at one point (Snavely's camera, BAL text).
//! let text = "2 1 2\n0 0 10 5\n1 0 -8 4\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0\n0\n0\n1\n0\n-5\n100\n0\n0\n0.1\n0\n0\n";
//! let mut problem = parse_bal(text, "example").unwrap();
//! problem.camera_fixed = vec![true, true];
//! let config = SolverConfig { gauge: Gauge::RequireDatum, ..SolverConfig::default() };
//! let solution = solve(&problem, &config).unwrap();
//! assert!(solution.summary.final_cost < solution.summary.initial_cost);
//! ```

pub mod bal;
pub mod error;
pub mod network;
pub mod problem;
pub mod solve;

pub use error::{BundleError, Result};
pub use problem::{CameraBlock, CameraPrior, Observation, PointPrior, Prediction, Problem, RelativePrior};
pub use solve::{
    Covariance, Gauge, LinearSolver, Loss, Solution, SolverConfig, Summary, Termination, covariance, solve,
};
