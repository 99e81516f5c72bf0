//! Levenberg–Marquardt on the Schur complement of the points (derivation:
//! docs/notes/bundle.md).
//!
//! Each iteration linearises every observation in parallel, eliminates the 3×3 point blocks,
//! builds the reduced camera system `S δc = b` row by row in parallel, factors it (dense Cholesky
//! for small systems, sparse Cholesky with an AMD ordering whose symbolic factorisation is computed
//! once otherwise), and back-substitutes the points. The trust-region update follows Ceres'
//! Levenberg–Marquardt strategy (damping `diag(JᵀJ)/μ`, `μ` grown by `1/max(1/3, 1−(2ρ−1)³)` on
//! success, shrunk by a doubling factor on failure), so iteration counts compare.

// Index loops over parallel arrays (cameras, masks, flags) read closer to the equations.
#![allow(clippy::needless_range_loop)]

use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Mat, Par, Side};
use nalgebra::{Matrix2x3, Matrix3, SMatrix, SVector, Vector2, Vector3};
use rayon::prelude::*;

use crate::error::{BundleError, Result};
use crate::problem::{CameraBlock, Problem};

/// Largest reduced camera system (unknowns) factored densely under [`LinearSolver::Auto`]. On
/// problem-49-7776 (441 unknowns, nearly full) the dense path's linear time was 0.20 s against
/// the sparse path's 0.36 s over 32 iterations; the crossover itself is not yet measured.
pub const DENSE_MAX_UNKNOWNS: usize = 1200;
/// Smallest and largest diagonal entry used for the damping (as Ceres does).
const MIN_DIAGONAL: f64 = 1e-6;
const MAX_DIAGONAL: f64 = 1e32;
/// A point block whose smallest to largest Cholesky pivot, squared, is under this is singular.
const SINGULAR_POINT_RATIO2: f64 = 1e-12;
/// In the covariance, where the reduced system with every point does not factor, a point block
/// this ill-conditioned (a depth known a million times worse than its bearing, e.g. a far point
/// seen by one stereo pair) is left out and the covariance computed again: eliminating it moves
/// `W V⁻¹ Wᵀ` by rounding of order `ε·cond(V)·‖W‖²/‖V‖`, which at `cond(V)` near 10¹² swamped the
/// weakest directions of the reduced system (on gusev-1km seed 101 it made the system
/// indefinite, −2.6·10⁻³ against 1.7·10⁶). What it leaves out is bearing information the other
/// points carry, so the covariance errs on the large side.
const COVARIANCE_POINT_RATIO2: f64 = 1e-6;
/// A step is accepted when the actual cost decrease is at least this share of the model's.
const MIN_RELATIVE_DECREASE: f64 = 1e-3;
/// The smallest trust-region radius before the solver gives up.
const MIN_RADIUS: f64 = 1e-32;

/// A robust loss `ρ(s)` of the squared whitened residual norm `s = |r/σ|²`; the cost is `½ρ(s)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Loss {
    /// `ρ(s) = s`.
    #[default]
    Trivial,
    /// `ρ(s) = s` for `s ≤ k²`, else `2k√s − k²` (`k` in σ units).
    Huber {
        /// The threshold `k`, in σ.
        scale_sigma: f64,
    },
    /// `ρ(s) = k² ln(1 + s/k²)` (`k` in σ units).
    Cauchy {
        /// The scale `k`, in σ.
        scale_sigma: f64,
    },
}

impl Loss {
    /// `(ρ(s), ρ'(s))`.
    fn eval(self, s: f64) -> (f64, f64) {
        match self {
            Loss::Trivial => (s, 1.0),
            Loss::Huber { scale_sigma: k } => {
                let k2 = k * k;
                if s <= k2 {
                    (s, 1.0)
                } else {
                    let r = s.sqrt();
                    (2.0 * k * r - k2, k / r)
                }
            }
            Loss::Cauchy { scale_sigma: k } => {
                let k2 = k * k;
                (k2 * (s / k2).ln_1p(), 1.0 / (1.0 + s / k2))
            }
        }
    }
}

/// How the datum (gauge) is to be handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Gauge {
    /// Fixed cameras, camera priors or three control points are required, else
    /// [`BundleError::GaugeFreedom`].
    #[default]
    RequireDatum,
    /// The gauge is left free and held by the damping alone (BAL problems, as Ceres solves them);
    /// covariances are then unavailable.
    Free,
}

/// The factorisation of the reduced camera system.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum LinearSolver {
    /// Dense up to [`DENSE_MAX_UNKNOWNS`] unknowns, sparse beyond.
    #[default]
    Auto,
    /// Dense Cholesky (faer).
    Dense,
    /// Sparse supernodal/simplicial Cholesky (faer) with an AMD ordering.
    Sparse,
}

/// Solver settings. Defaults are Ceres' (50 iterations, function tolerance 1e-6, …).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverConfig {
    /// Most LM iterations (successful or not) per outlier round.
    pub max_iterations: usize,
    /// Stop when a successful step changes the cost by less than this share of it.
    pub function_tolerance: f64,
    /// Stop when the largest gradient component is below this.
    pub gradient_tolerance: f64,
    /// Stop when the step is smaller than this share of the parameter norm.
    pub parameter_tolerance: f64,
    /// The initial trust-region radius `μ` (damping `diag/μ`).
    pub initial_radius: f64,
    /// The robust loss.
    pub loss: Loss,
    /// The datum policy.
    pub gauge: Gauge,
    /// The factorisation of the reduced camera system.
    pub linear_solver: LinearSolver,
    /// Observations whose whitened residual norm exceeds this (σ) after a round are rejected and
    /// the adjustment is repeated; `None` keeps all.
    pub outlier_threshold_sigma: Option<f64>,
    /// Most rejection rounds.
    pub outlier_rounds: usize,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_radius: 1e4,
            loss: Loss::Trivial,
            gauge: Gauge::RequireDatum,
            linear_solver: LinearSolver::Auto,
            outlier_threshold_sigma: None,
            outlier_rounds: 4,
        }
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Termination {
    /// Function tolerance reached.
    FunctionTolerance,
    /// Gradient tolerance reached.
    GradientTolerance,
    /// Parameter tolerance reached.
    ParameterTolerance,
    /// Iteration limit.
    MaxIterations,
    /// The trust region collapsed (no step decreases the cost).
    NoProgress,
}

/// What the solver did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// `½ Σ ρ(|r/σ|²)` + prior terms at the start.
    pub initial_cost: f64,
    /// The same at the end.
    pub final_cost: f64,
    /// LM iterations, successful or not, over all rounds.
    pub iterations: usize,
    /// Successful iterations.
    pub successful_iterations: usize,
    /// Why the last round stopped.
    pub termination: Termination,
    /// Observations rejected as outliers.
    pub outliers_rejected: usize,
    /// The factorisation used.
    pub linear_solver: LinearSolver,
    /// Unknowns of the reduced camera system.
    pub reduced_unknowns: usize,
    /// Seconds spent in the linear solves (factorisations included).
    pub linear_solver_seconds: f64,
    /// Whitened RMS of the active residual components at the start and end (σ units; pixels
    /// when σ = 1).
    pub rms_before: f64,
    /// See `rms_before`.
    pub rms_after: f64,
}

/// The adjusted parameters.
#[derive(Debug, Clone)]
pub struct Solution<const D: usize> {
    /// Cameras.
    pub cameras: Vec<SVector<f64, D>>,
    /// Points.
    pub points: Vec<Vector3<f64>>,
    /// `false` for observations rejected as outliers (or not projectable).
    pub active: Vec<bool>,
    /// What happened.
    pub summary: Summary,
}

/// Marginal covariances from the reduced camera system at the solution.
#[derive(Debug, Clone)]
pub struct Covariance<const D: usize> {
    /// One `D×D` block per camera, in its tangent (zero for fixed cameras and parameters).
    pub cameras: Vec<SMatrix<f64, D, D>>,
    /// `(point index, 3×3 covariance)` for each requested point.
    pub points: Vec<(usize, Matrix3<f64>)>,
    /// `2·cost / (observations·2 − unknowns)`: the a-posteriori variance factor (≈ 1 when the
    /// σ are right). The covariances are a-priori (not scaled by it).
    pub variance_factor: f64,
    /// Points seen by several camera blocks but left out: ill-conditioned ones, where with them the
    /// reduced system would not factor (see [`covariance`]), and singular ones, whose rays coincide
    /// (blocks at one place) so that nothing fixes their depth. 0 normally; where it is not, the
    /// covariances err on the large side.
    pub points_left_out: usize,
}

/// Adjusts `problem` (see the module docs).
pub fn solve<const D: usize, M: CameraBlock<D>>(problem: &Problem<D, M>, config: &SolverConfig) -> Result<Solution<D>> {
    problem.validate()?;
    if config.gauge == Gauge::RequireDatum {
        problem.check_datum()?;
    }
    let mut engine = Engine::new(problem, config)?;
    let mut active: Vec<bool> = vec![true; problem.observations.len()];
    let mut cameras = problem.cameras.clone();
    let mut points = problem.points.clone();
    // Observations that cannot be projected at the start are left out.
    let prepared: Vec<M::Prepared> = cameras.iter().map(|c| problem.model.prepare(c)).collect();
    for (i, o) in problem.observations.iter().enumerate() {
        if problem.model.predict(&prepared[o.camera], o.sensor, &points[o.point]).is_none() {
            active[i] = false;
        }
    }
    let initial_cost = engine
        .cost(&cameras, &points, &active)
        .ok_or(BundleError::BadStart { invalid: active.iter().filter(|a| !**a).count() })?;
    let rms_before = engine.rms(&cameras, &points, &active);
    let mut iterations = 0;
    let mut successful = 0;
    let mut termination = Termination::MaxIterations;
    let mut final_cost = initial_cost;
    let mut outliers = 0;
    let rounds = if config.outlier_threshold_sigma.is_some() { config.outlier_rounds.max(1) } else { 1 };
    for round in 0..rounds {
        let r = engine.lm(&mut cameras, &mut points, &active)?;
        iterations += r.iterations;
        successful += r.successful;
        termination = r.termination;
        final_cost = r.cost;
        let Some(k) = config.outlier_threshold_sigma else { break };
        if round + 1 == rounds {
            break;
        }
        let rejected = engine.reject(&cameras, &points, &mut active, k);
        if rejected == 0 {
            break;
        }
        outliers += rejected;
        final_cost = engine.cost(&cameras, &points, &active).unwrap_or(f64::INFINITY);
    }
    let rms_after = engine.rms(&cameras, &points, &active);
    let summary = Summary {
        initial_cost,
        final_cost,
        iterations,
        successful_iterations: successful,
        termination,
        outliers_rejected: outliers,
        linear_solver: engine.kind(),
        reduced_unknowns: engine.n,
        linear_solver_seconds: engine.linear_seconds,
        rms_before,
        rms_after,
    };
    Ok(Solution { cameras, points, active, summary })
}

/// Marginal covariances of every camera and of the `points` asked for, at `solution`, from the
/// reduced camera system (never a dense inverse of the whole problem). Needs a datum
/// ([`BundleError::GaugeFreedom`] otherwise) and a non-singular system ([`BundleError::Singular`]).
pub fn covariance<const D: usize, M: CameraBlock<D>>(
    problem: &Problem<D, M>,
    solution: &Solution<D>,
    points: &[usize],
    config: &SolverConfig,
) -> Result<Covariance<D>> {
    problem.validate()?;
    problem.check_datum()?;
    for &j in points {
        if j >= problem.points.len() {
            return Err(BundleError::BadIndex { observation: 0, what: "point", index: j, count: problem.points.len() });
        }
    }
    let mut engine = Engine::new(problem, config)?;
    engine.linearize(&solution.cameras, &solution.points, &solution.active);
    engine.schur(0.0);
    // With every point, or — where rounding in the elimination of ill-conditioned points leaves
    // the reduced system indefinite — without those.
    let factored = match engine.assemble_dense_or_sparse() {
        Ok(f) => Ok(f),
        Err(_) => {
            engine.keep_ratio2 = COVARIANCE_POINT_RATIO2;
            engine.schur(0.0);
            engine.assemble_dense_or_sparse()
        }
    };
    let cost = engine.cost(&solution.cameras, &solution.points, &solution.active).unwrap_or(f64::INFINITY);
    let n = engine.n;
    let active_obs = solution.active.iter().filter(|a| **a).count();
    let free_points = (0..problem.points.len()).filter(|&j| !problem.point_fixed[j]).count();
    let dof = (2 * active_obs
        + (problem.camera_priors.len() + problem.relative_priors.len()) * D
        + 3 * problem.point_priors.len()) as f64
        - (n + 3 * free_points) as f64;
    let variance_factor = if dof > 0.0 { 2.0 * cost / dof } else { f64::NAN };
    let mut cams = vec![SMatrix::<f64, D, D>::zeros(); problem.cameras.len()];
    let mut pts = Vec::with_capacity(points.len());
    if n == 0 {
        for &j in points {
            if engine.vinv[j] == Matrix3::zeros() && !problem.point_fixed[j] {
                return Err(BundleError::Singular { what: "point block", index: j });
            }
            pts.push((j, engine.vinv[j]));
        }
        return Ok(Covariance { cameras: cams, points: pts, variance_factor, points_left_out: 0 });
    }
    // Columns of S⁻¹ wanted: D per free camera, 3 per requested point (S⁻¹ B, B from Y).
    let s = match factored {
        Ok(s) => s,
        Err(e) => return Err(engine.singular_camera().unwrap_or(e)),
    };
    let batch = (4096 / D).max(1);
    let free: Vec<usize> = engine.red_cams.clone();
    for chunk in free.chunks(batch).enumerate() {
        let (ci, cams_chunk) = chunk;
        let first = ci * batch;
        let mut rhs = Mat::<f64>::zeros(n, cams_chunk.len() * D);
        for (q, _) in cams_chunk.iter().enumerate() {
            for a in 0..D {
                rhs[((first + q) * D + a, q * D + a)] = 1.0;
            }
        }
        s.solve(&mut rhs);
        for (q, &c) in cams_chunk.iter().enumerate() {
            let i = first + q;
            let mut m = SMatrix::<f64, D, D>::zeros();
            for a in 0..D {
                for b in 0..D {
                    m[(a, b)] = rhs[(i * D + a, q * D + b)];
                }
            }
            let m = (m + m.transpose()) * 0.5;
            cams[c] = engine.zero_masked(c, m);
        }
    }
    for &j in points {
        if problem.point_fixed[j] {
            pts.push((j, Matrix3::zeros()));
            continue;
        }
        if engine.vinv[j] == Matrix3::zeros() {
            return Err(BundleError::Singular { what: "point block", index: j });
        }
        let mut b = Mat::<f64>::zeros(n, 3);
        for &o in engine.point_obs(j) {
            if let Some(i) = engine.cam_red[problem.observations[o].camera] {
                let y = &engine.y[o];
                for a in 0..D {
                    for c in 0..3 {
                        b[(i * D + a, c)] += y[(a, c)];
                    }
                }
            }
        }
        let mut x = b.clone();
        s.solve(&mut x);
        let mut m = engine.vinv[j];
        for r in 0..3 {
            for c in 0..3 {
                let mut acc = 0.0;
                for k in 0..n {
                    acc += b[(k, r)] * x[(k, c)];
                }
                m[(r, c)] += acc;
            }
        }
        pts.push((j, (m + m.transpose()) * 0.5));
    }
    let points_left_out = engine.left_out;
    Ok(Covariance { cameras: cams, points: pts, variance_factor, points_left_out })
}

struct LmResult {
    iterations: usize,
    successful: usize,
    termination: Termination,
    cost: f64,
}

/// A factored reduced camera system.
enum Factored {
    Dense(faer::linalg::solvers::Llt<f64>),
    Sparse(Box<Sparse>),
}

impl Factored {
    fn solve(&self, rhs: &mut Mat<f64>) {
        match self {
            Factored::Dense(llt) => llt.solve_in_place(rhs.as_mut()),
            Factored::Sparse(sp) => sp.solve(rhs),
        }
    }
}

/// The sparse reduced camera system: a fixed lower-triangular CSC pattern, its symbolic
/// factorisation (computed once) and the numeric factor's buffer (reused).
struct Sparse {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    mem: std::sync::Mutex<MemBuffer>,
    factored: bool,
}

impl Sparse {
    fn factor(&mut self) -> bool {
        let n = self.col_ptr.len() - 1;
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &self.col_ptr, None, &self.row_idx);
        let a = SparseColMatRef::new(sym, &self.values);
        let mut mem = self.mem.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let stack = MemStack::new(&mut mem);
        let ok = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Lower,
                LltRegularization::default(),
                Par::rayon(0),
                stack,
                Default::default(),
            )
            .is_ok();
        self.factored = ok;
        ok
    }

    fn solve(&self, rhs: &mut Mat<f64>) {
        let mut mem = self.mem.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let k = rhs.ncols();
        let need = self.symbolic.solve_in_place_scratch::<f64>(k, Par::rayon(0));
        if mem.len() < need.unaligned_bytes_required() + need.align_bytes() {
            *mem = MemBuffer::new(need);
        }
        let stack = MemStack::new(&mut mem);
        let llt = faer::sparse::linalg::cholesky::LltRef::new(&self.symbolic, &self.l_values);
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), Par::rayon(0), stack);
    }
}

/// The solver's state: problem structure, linearisation and reduced-system buffers.
struct Engine<'p, const D: usize, M> {
    p: &'p Problem<D, M>,
    config: SolverConfig,
    /// Reduced index of each camera (None: fixed).
    cam_red: Vec<Option<usize>>,
    red_cams: Vec<usize>,
    n: usize,
    /// Observations by point (CSR).
    pt_ptr: Vec<usize>,
    pt_obs: Vec<usize>,
    /// The reduced camera of each entry of `pt_obs` (`u32::MAX`: none), for the Schur build's
    /// pair loop to read in order.
    pt_red: Vec<u32>,
    /// Observations by reduced camera (CSR).
    cam_ptr: Vec<usize>,
    cam_obs: Vec<usize>,
    /// Row `i` of the reduced system: reduced cameras `k ≥ i` coupled to `i` (sorted; `i` first).
    rows: Vec<Vec<usize>>,
    row_vals: Vec<Vec<SMatrix<f64, D, D>>>,
    rhs: Vec<SVector<f64, D>>,
    // Linearisation (whitened, robust-weighted).
    r: Vec<Vector2<f64>>,
    jc: Vec<SMatrix<f64, 2, D>>,
    jp: Vec<Matrix2x3<f64>>,
    w: Vec<SMatrix<f64, D, 3>>,
    u: Vec<SMatrix<f64, D, D>>,
    gc: Vec<SVector<f64, D>>,
    v: Vec<Matrix3<f64>>,
    gp: Vec<Vector3<f64>>,
    // Per damping.
    vinv: Vec<Matrix3<f64>>,
    y: Vec<SMatrix<f64, D, 3>>,
    /// Smallest squared pivot ratio of a point block kept in the elimination.
    keep_ratio2: f64,
    /// Points left out as ill-conditioned (not singular) by the last elimination.
    left_out: usize,
    sparse: Option<Sparse>,
    linear_seconds: f64,
    masks: Vec<[bool; D]>,
    /// Per reduced row: `(slot, relative prior)` of the priors whose lower camera is this row.
    rel_slots: Vec<Vec<(usize, usize)>>,
    /// Per relative prior: its whitened Jacobians `(∂r/∂from, ∂r/∂to)`, masked, zero when fixed.
    rel_lin: Vec<(SMatrix<f64, D, D>, SMatrix<f64, D, D>)>,
}

impl<'p, const D: usize, M: CameraBlock<D>> Engine<'p, D, M> {
    fn new(p: &'p Problem<D, M>, config: &SolverConfig) -> Result<Self> {
        let nc = p.cameras.len();
        let np = p.points.len();
        let mut cam_red = vec![None; nc];
        let mut red_cams = Vec::new();
        for c in 0..nc {
            if !p.camera_fixed[c] {
                cam_red[c] = Some(red_cams.len());
                red_cams.push(c);
            }
        }
        let nr = red_cams.len();
        let (pt_ptr, pt_obs) = csr(np, p.observations.iter().map(|o| Some(o.point)));
        let pt_red: Vec<u32> =
            pt_obs.iter().map(|&o| cam_red[p.observations[o].camera].map_or(u32::MAX, |k| k as u32)).collect();
        let (cam_ptr, cam_obs) = csr(nr, p.observations.iter().map(|o| cam_red[o.camera]));
        // Coupling pattern.
        let rows: Vec<Vec<usize>> = (0..nr)
            .into_par_iter()
            .map(|i| {
                let mut ks = vec![i];
                for &o in &cam_obs[cam_ptr[i]..cam_ptr[i + 1]] {
                    let j = p.observations[o].point;
                    if p.point_fixed[j] {
                        continue;
                    }
                    for &o2 in &pt_obs[pt_ptr[j]..pt_ptr[j + 1]] {
                        if let Some(k) = cam_red[p.observations[o2].camera]
                            && k > i
                        {
                            ks.push(k);
                        }
                    }
                }
                ks[1..].sort_unstable();
                ks.dedup();
                ks
            })
            .collect();
        // Relative priors couple their two cameras.
        let mut rows = rows;
        for pr in &p.relative_priors {
            if let (Some(a), Some(b)) = (cam_red[pr.from], cam_red[pr.to]) {
                let (i, k) = (a.min(b), a.max(b));
                if let Err(at) = rows[i][1..].binary_search(&k) {
                    rows[i].insert(at + 1, k);
                }
            }
        }
        let mut rel_slots: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nr];
        for (q, pr) in p.relative_priors.iter().enumerate() {
            if let (Some(a), Some(b)) = (cam_red[pr.from], cam_red[pr.to]) {
                let (i, k) = (a.min(b), a.max(b));
                let slot = rows[i][1..].binary_search(&k).map_or(0, |s| s + 1);
                rel_slots[i].push((slot, q));
            }
        }
        let row_vals = rows.iter().map(|r| vec![SMatrix::zeros(); r.len()]).collect();
        let no = p.observations.len();
        let masks = if p.param_fixed.is_empty() { vec![[false; D]; nc] } else { p.param_fixed.clone() };
        let mut e = Self {
            p,
            config: *config,
            cam_red,
            red_cams,
            n: nr * D,
            pt_ptr,
            pt_obs,
            pt_red,
            cam_ptr,
            cam_obs,
            rows,
            row_vals,
            rhs: vec![SVector::zeros(); nr],
            r: vec![Vector2::zeros(); no],
            jc: vec![SMatrix::zeros(); no],
            jp: vec![Matrix2x3::zeros(); no],
            w: vec![SMatrix::zeros(); no],
            u: vec![SMatrix::zeros(); nr],
            gc: vec![SVector::zeros(); nr],
            v: vec![Matrix3::zeros(); np],
            gp: vec![Vector3::zeros(); np],
            vinv: vec![Matrix3::zeros(); np],
            y: vec![SMatrix::zeros(); no],
            keep_ratio2: SINGULAR_POINT_RATIO2,
            left_out: 0,
            sparse: None,
            linear_seconds: 0.0,
            masks,
            rel_slots,
            rel_lin: vec![(SMatrix::zeros(), SMatrix::zeros()); p.relative_priors.len()],
        };
        if e.kind() == LinearSolver::Sparse && e.n > 0 {
            e.sparse = Some(e.sparse_pattern()?);
        }
        Ok(e)
    }

    fn kind(&self) -> LinearSolver {
        match self.config.linear_solver {
            LinearSolver::Auto => {
                if self.n <= DENSE_MAX_UNKNOWNS {
                    LinearSolver::Dense
                } else {
                    LinearSolver::Sparse
                }
            }
            k => k,
        }
    }

    fn point_obs(&self, j: usize) -> &[usize] {
        &self.pt_obs[self.pt_ptr[j]..self.pt_ptr[j + 1]]
    }

    fn sparse_pattern(&self) -> Result<Sparse> {
        let mut col_ptr = Vec::with_capacity(self.n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (i, ks) in self.rows.iter().enumerate() {
            for a in 0..D {
                for b in a..D {
                    row_idx.push(i * D + b);
                }
                for &k in &ks[1..] {
                    for b in 0..D {
                        row_idx.push(k * D + b);
                    }
                }
                col_ptr.push(row_idx.len());
            }
        }
        let sym = SymbolicSparseColMatRef::new_checked(self.n, self.n, &col_ptr, None, &row_idx);
        let symbolic =
            factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Amd, CholeskySymbolicParams::default())
                .map_err(|e| BundleError::Sparse(format!("{e:?}")))?;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::rayon(0), Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, Par::rayon(0)),
        ]);
        Ok(Sparse {
            values: vec![0.0; row_idx.len()],
            l_values: vec![0.0; symbolic.len_val()],
            col_ptr,
            row_idx,
            symbolic,
            mem: std::sync::Mutex::new(MemBuffer::new(req)),
            factored: false,
        })
    }

    /// The whitened, robust residual of observation `o` and `½ρ`, or `None` if not projectable.
    fn prepare(&self, cams: &[SVector<f64, D>]) -> Vec<M::Prepared> {
        cams.par_iter().map(|c| self.p.model.prepare(c)).collect()
    }

    fn residual(&self, cams: &[M::Prepared], pts: &[Vector3<f64>], o: usize) -> Option<(Vector2<f64>, f64)> {
        let ob = &self.p.observations[o];
        let px = self.p.model.predict(&cams[ob.camera], ob.sensor, &pts[ob.point])?;
        let e = (px - Vector2::new(ob.pixel[0], ob.pixel[1])) / ob.sigma_px;
        let s = e.norm_squared();
        if !s.is_finite() {
            return None;
        }
        Some((e, 0.5 * self.config.loss.eval(s).0))
    }

    fn prior_cost(&self, cams: &[SVector<f64, D>], pts: &[Vector3<f64>]) -> f64 {
        let mut c = 0.0;
        for pr in &self.p.camera_priors {
            c += 0.5 * (pr.sqrt_info * self.p.model.local(&cams[pr.camera], &pr.mean)).norm_squared();
        }
        for pr in &self.p.point_priors {
            c += 0.5 * (pr.sqrt_info * (pts[pr.point] - pr.mean)).norm_squared();
        }
        for pr in &self.p.relative_priors {
            c += match self.p.model.relative(&cams[pr.from], &cams[pr.to], &pr.mean) {
                Some(r) => 0.5 * (pr.sqrt_info * r).norm_squared(),
                None => f64::INFINITY,
            };
        }
        c
    }

    /// The whitened residual of relative prior `q` and its Jacobians (central differences along
    /// the model's retraction), or `None` where the model cannot evaluate it.
    fn relative_linear(
        &self,
        cams: &[SVector<f64, D>],
        q: usize,
    ) -> Option<(SVector<f64, D>, SMatrix<f64, D, D>, SMatrix<f64, D, D>)> {
        let p = self.p;
        let pr = &p.relative_priors[q];
        let m = &p.model;
        let (a, b) = (&cams[pr.from], &cams[pr.to]);
        let r = pr.sqrt_info * m.relative(a, b, &pr.mean)?;
        let mut ja = SMatrix::<f64, D, D>::zeros();
        let mut jb = SMatrix::<f64, D, D>::zeros();
        const H: f64 = 1e-6;
        for k in 0..D {
            let mut d = SVector::<f64, D>::zeros();
            d[k] = H;
            if self.cam_red[pr.from].is_some() && !self.masks[pr.from][k] {
                let plus = m.relative(&m.retract(a, &d), b, &pr.mean)?;
                let minus = m.relative(&m.retract(a, &-d), b, &pr.mean)?;
                ja.set_column(k, &(pr.sqrt_info * (plus - minus) / (2.0 * H)));
            }
            if self.cam_red[pr.to].is_some() && !self.masks[pr.to][k] {
                let plus = m.relative(a, &m.retract(b, &d), &pr.mean)?;
                let minus = m.relative(a, &m.retract(b, &-d), &pr.mean)?;
                jb.set_column(k, &(pr.sqrt_info * (plus - minus) / (2.0 * H)));
            }
        }
        Some((r, ja, jb))
    }

    fn cost(&self, cams: &[SVector<f64, D>], pts: &[Vector3<f64>], active: &[bool]) -> Option<f64> {
        let prep = self.prepare(cams);
        // The terms in parallel, their sum in observation order: a parallel float sum's order
        // follows rayon's work stealing, and a cost that differs in its last bits from run to run
        // can turn a step's acceptance, so the same problem would not give the same solution.
        let terms: Vec<Option<f64>> = (0..self.p.observations.len())
            .into_par_iter()
            .with_min_len(256)
            .map(|o| if active[o] { self.residual(&prep, pts, o).map(|(_, c)| c) } else { Some(0.0) })
            .collect();
        let mut obs = 0.0;
        for t in terms {
            obs += t?;
        }
        let c = obs + self.prior_cost(cams, pts);
        c.is_finite().then_some(c)
    }

    fn rms(&self, cams: &[SVector<f64, D>], pts: &[Vector3<f64>], active: &[bool]) -> f64 {
        let prep = self.prepare(cams);
        let (s, n) = (0..self.p.observations.len())
            .filter(|&o| active[o])
            .filter_map(|o| self.residual(&prep, pts, o))
            .fold((0.0, 0usize), |(s, n), (e, _)| (s + e.norm_squared(), n + 2));
        if n == 0 { 0.0 } else { (s / n as f64).sqrt() }
    }

    fn reject(&self, cams: &[SVector<f64, D>], pts: &[Vector3<f64>], active: &mut [bool], k: f64) -> usize {
        let prep = self.prepare(cams);
        let mut n = 0;
        for o in 0..active.len() {
            if !active[o] {
                continue;
            }
            let bad = self.residual(&prep, pts, o).is_none_or(|(e, _)| e.norm() > k);
            if bad {
                active[o] = false;
                n += 1;
            }
        }
        n
    }

    fn zero_masked(&self, c: usize, mut m: SMatrix<f64, D, D>) -> SMatrix<f64, D, D> {
        for a in 0..D {
            if self.masks[c][a] {
                for b in 0..D {
                    m[(a, b)] = 0.0;
                    m[(b, a)] = 0.0;
                }
            }
        }
        m
    }

    /// Jacobians, gradients and the undamped blocks at `(cams, pts)`.
    fn linearize(&mut self, cams: &[SVector<f64, D>], pts: &[Vector3<f64>], active: &[bool]) {
        let p = self.p;
        let loss = self.config.loss;
        let cam_red = &self.cam_red;
        let masks = &self.masks;
        let prep = self.prepare(cams);
        self.r
            .par_iter_mut()
            .zip(self.jc.par_iter_mut())
            .zip(self.jp.par_iter_mut())
            .zip(self.w.par_iter_mut())
            .enumerate()
            .with_min_len(128)
            .for_each(|(o, (((r, jc), jp), w))| {
                let ob = &p.observations[o];
                let pred = if active[o] { p.model.project(&prep[ob.camera], ob.sensor, &pts[ob.point]) } else { None };
                let Some(pred) = pred else {
                    *r = Vector2::zeros();
                    *jc = SMatrix::zeros();
                    *jp = Matrix2x3::zeros();
                    *w = SMatrix::zeros();
                    return;
                };
                let e = (pred.pixel - Vector2::new(ob.pixel[0], ob.pixel[1])) / ob.sigma_px;
                let (_, d) = loss.eval(e.norm_squared());
                let sw = d.sqrt();
                *r = e * sw;
                let f = sw / ob.sigma_px;
                if cam_red[ob.camera].is_some() {
                    *jc = pred.d_pixel_d_camera * f;
                    for a in 0..D {
                        if masks[ob.camera][a] {
                            jc.column_mut(a).fill(0.0);
                        }
                    }
                } else {
                    *jc = SMatrix::zeros();
                }
                *jp = if p.point_fixed[ob.point] { Matrix2x3::zeros() } else { pred.d_pixel_d_point * f };
                *w = jc.transpose() * *jp;
            });
        let (jc, r, jp) = (&self.jc, &self.r, &self.jp);
        let (cam_ptr, cam_obs) = (&self.cam_ptr, &self.cam_obs);
        self.u.par_iter_mut().zip(self.gc.par_iter_mut()).enumerate().for_each(|(i, (u, g))| {
            *u = SMatrix::zeros();
            *g = SVector::zeros();
            for &o in &cam_obs[cam_ptr[i]..cam_ptr[i + 1]] {
                *u += jc[o].transpose() * jc[o];
                *g += jc[o].transpose() * r[o];
            }
        });
        let (pt_ptr, pt_obs) = (&self.pt_ptr, &self.pt_obs);
        self.v.par_iter_mut().zip(self.gp.par_iter_mut()).enumerate().with_min_len(64).for_each(|(j, (v, g))| {
            *v = Matrix3::zeros();
            *g = Vector3::zeros();
            for &o in &pt_obs[pt_ptr[j]..pt_ptr[j + 1]] {
                *v += jp[o].transpose() * jp[o];
                *g += jp[o].transpose() * r[o];
            }
        });
        for pr in &p.camera_priors {
            if let Some(i) = self.cam_red[pr.camera] {
                let mut a = pr.sqrt_info;
                for k in 0..D {
                    if self.masks[pr.camera][k] {
                        a.column_mut(k).fill(0.0);
                    }
                }
                let res = pr.sqrt_info * p.model.local(&cams[pr.camera], &pr.mean);
                self.u[i] += a.transpose() * a;
                self.gc[i] += a.transpose() * res;
            }
        }
        for q in 0..p.relative_priors.len() {
            let pr = &p.relative_priors[q];
            let (r, ja, jb) =
                self.relative_linear(cams, q).unwrap_or((SVector::zeros(), SMatrix::zeros(), SMatrix::zeros()));
            if let Some(i) = self.cam_red[pr.from] {
                self.u[i] += ja.transpose() * ja;
                self.gc[i] += ja.transpose() * r;
            }
            if let Some(k) = self.cam_red[pr.to] {
                self.u[k] += jb.transpose() * jb;
                self.gc[k] += jb.transpose() * r;
            }
            self.rel_lin[q] = (ja, jb);
        }
        for pr in &p.point_priors {
            if !p.point_fixed[pr.point] {
                let a = pr.sqrt_info;
                self.v[pr.point] += a.transpose() * a;
                self.gp[pr.point] += a.transpose() * (a * (pts[pr.point] - pr.mean));
            }
        }
    }

    /// Damps by `lambda·clamp(diag)`, eliminates the points and builds the reduced system. A
    /// point whose block is singular or ill-conditioned is left out of it (with its observations'
    /// share of the cameras' blocks): one seen from one camera block carries no information on
    /// the cameras; one seen by several whose rays coincide (blocks at one place: a drive of 0 m)
    /// has a depth that nothing determines. Those seen by several are counted in `left_out` (the
    /// covariance is then conservative: the directions they fix are given up).
    fn schur(&mut self, lambda: f64) {
        let p = self.p;
        let (v, pt_ptr, pt_obs) = (&self.v, &self.pt_ptr, &self.pt_obs);
        let jp = &self.jp;
        let keep = self.keep_ratio2;
        // Per point: whether it was left out though seen by several camera blocks.
        let left_out: usize = self
            .vinv
            .par_iter_mut()
            .enumerate()
            .with_min_len(64)
            .map(|(j, vi)| {
                *vi = Matrix3::zeros();
                if p.point_fixed[j] {
                    return 0;
                }
                let mut m = v[j];
                for a in 0..3 {
                    m[(a, a)] += lambda * m[(a, a)].clamp(MIN_DIAGONAL, MAX_DIAGONAL);
                }
                if let Some(c) = m.cholesky() {
                    // Numerically rank-deficient (e.g. seen from one image only): treat as singular.
                    let d = c.l_dirty().diagonal();
                    let (lo, hi) = (d.min(), d.max());
                    if lo * lo > keep * hi * hi {
                        *vi = c.inverse();
                        return 0;
                    }
                    if lo * lo > SINGULAR_POINT_RATIO2 * hi * hi {
                        // Ill-conditioned, not singular: left out (of the covariance only).
                        return 1;
                    }
                }
                // Singular: left out; counted when more than one camera block sees it.
                let mut first = None;
                let mut several = false;
                for &o in &pt_obs[pt_ptr[j]..pt_ptr[j + 1]] {
                    if jp[o].iter().all(|x| *x == 0.0) {
                        continue;
                    }
                    let c = p.observations[o].camera;
                    match first {
                        None => first = Some(c),
                        Some(f) if f != c => several = true,
                        _ => {}
                    }
                }
                usize::from(several)
            })
            .sum();
        self.left_out = left_out;
        let (w, vinv) = (&self.w, &self.vinv);
        self.y.par_iter_mut().enumerate().with_min_len(256).for_each(|(o, y)| {
            *y = w[o] * vinv[p.observations[o].point];
        });
        let (y, gp, u, gc, jc, r) = (&self.y, &self.gp, &self.u, &self.gc, &self.jc, &self.r);
        let (cam_ptr, cam_obs, rows, cam_red, masks, red_cams) =
            (&self.cam_ptr, &self.cam_obs, &self.rows, &self.cam_red, &self.masks, &self.red_cams);
        let (rel_slots, rel_lin, pt_red) = (&self.rel_slots, &self.rel_lin, &self.pt_red);
        let n_red = rows.len();
        // Per worker: the slot of each reduced camera in the row being built (`u32::MAX`: none),
        // set from the row's pattern and cleared after it, in place of a search per pair.
        let scratch = || vec![u32::MAX; n_red];
        self.row_vals.par_iter_mut().zip(self.rhs.par_iter_mut()).enumerate().for_each_init(
            scratch,
            |slot_of, (i, (vals, rhs))| {
                let ks = &rows[i];
                for (s, &k) in ks.iter().enumerate() {
                    slot_of[k] = s as u32;
                }
                for m in vals.iter_mut() {
                    *m = SMatrix::zeros();
                }
                let mut diag = u[i];
                for a in 0..D {
                    diag[(a, a)] += lambda * u[i][(a, a)].clamp(MIN_DIAGONAL, MAX_DIAGONAL);
                }
                vals[0] = diag;
                *rhs = -gc[i];
                for &o in &cam_obs[cam_ptr[i]..cam_ptr[i + 1]] {
                    let j = p.observations[o].point;
                    if p.point_fixed[j] {
                        continue;
                    }
                    if vinv[j] == Matrix3::zeros() {
                        // A point left out (no information on the cameras): its observations' share
                        // of U and g goes too.
                        vals[0] -= jc[o].transpose() * jc[o];
                        *rhs += jc[o].transpose() * r[o];
                        continue;
                    }
                    let yo = &y[o];
                    *rhs += yo * gp[j];
                    let range = pt_ptr[j]..pt_ptr[j + 1];
                    for (&o2, &k) in pt_obs[range.clone()].iter().zip(&pt_red[range]) {
                        // No reduced camera (`u32::MAX`) or one before this row.
                        let k = k as usize;
                        if k < i || k == u32::MAX as usize {
                            continue;
                        }
                        let slot = match slot_of[k] {
                            u32::MAX => 0,
                            s => s as usize,
                        };
                        // vals[slot] −= Y_o W_o2ᵀ, accumulated in place (no temporaries), column by
                        // column of the D × D block.
                        // Column-major slices, zipped: no bounds checks in the inner loop.
                        let (ys, ws) = (yo.as_slice(), w[o2].as_slice());
                        let (y0, rest) = ys.split_at(D);
                        let (y1, y2) = rest.split_at(D);
                        for (b, col) in vals[slot].as_mut_slice().chunks_exact_mut(D).enumerate() {
                            let (x0, x1, x2) = (ws[b], ws[D + b], ws[2 * D + b]);
                            for (((dv, a0), a1), a2) in col.iter_mut().zip(y0).zip(y1).zip(y2) {
                                *dv -= a0 * x0 + a1 * x1 + a2 * x2;
                            }
                        }
                    }
                }
                for &(slot, q) in &rel_slots[i] {
                    let pr = &p.relative_priors[q];
                    let (ja, jb) = &rel_lin[q];
                    // Block (i, k) of S: the lower camera's Jacobian on the left.
                    if cam_red[pr.from] == Some(i) {
                        vals[slot] += ja.transpose() * jb;
                    } else {
                        vals[slot] += jb.transpose() * ja;
                    }
                }
                let c = red_cams[i];
                for a in 0..D {
                    if masks[c][a] {
                        for m in vals.iter_mut() {
                            m.row_mut(a).fill(0.0);
                        }
                        vals[0].column_mut(a).fill(0.0);
                        vals[0][(a, a)] = 1.0;
                        rhs[a] = 0.0;
                    }
                }
                // Masked parameters of the coupled cameras: zero their columns.
                for (s, &k) in ks.iter().enumerate().skip(1) {
                    let ck = red_cams[k];
                    for b in 0..D {
                        if masks[ck][b] {
                            vals[s].column_mut(b).fill(0.0);
                        }
                    }
                }
                for &k in ks {
                    slot_of[k] = u32::MAX;
                }
            },
        );
    }

    fn dense_matrix(&self) -> Mat<f64> {
        let n = self.n;
        let mut s = Mat::<f64>::zeros(n, n);
        for (i, ks) in self.rows.iter().enumerate() {
            for (slot, &k) in ks.iter().enumerate() {
                let m = &self.row_vals[i][slot];
                for a in 0..D {
                    for b in 0..D {
                        s[(i * D + a, k * D + b)] = m[(a, b)];
                        s[(k * D + b, i * D + a)] = m[(a, b)];
                    }
                }
            }
        }
        s
    }

    fn fill_sparse(&mut self) {
        let Some(sp) = self.sparse.as_mut() else { return };
        let (rows, row_vals) = (&self.rows, &self.row_vals);
        let col_ptr = &sp.col_ptr;
        // Split the values into one chunk per camera (its D columns are contiguous).
        let mut chunks = Vec::with_capacity(rows.len());
        let mut rest: &mut [f64] = &mut sp.values;
        for i in 0..rows.len() {
            let len = col_ptr[(i + 1) * D] - col_ptr[i * D];
            let (head, tail) = rest.split_at_mut(len);
            chunks.push(head);
            rest = tail;
        }
        chunks.into_par_iter().enumerate().for_each(|(i, chunk)| {
            let vals = &row_vals[i];
            let mut q = 0;
            for a in 0..D {
                for b in a..D {
                    chunk[q] = vals[0][(a, b)];
                    q += 1;
                }
                for m in &vals[1..] {
                    for b in 0..D {
                        chunk[q] = m[(a, b)];
                        q += 1;
                    }
                }
            }
        });
    }

    /// Factors the current reduced system; the sparse buffers move into the result and come back
    /// with [`Self::restore`].
    fn assemble_dense_or_sparse(&mut self) -> Result<Factored> {
        let singular = BundleError::Singular { what: "reduced camera system", index: 0 };
        if self.kind() == LinearSolver::Dense {
            let s = self.dense_matrix();
            let llt = s.llt(Side::Lower).map_err(|_| singular)?;
            Ok(Factored::Dense(llt))
        } else {
            self.fill_sparse();
            let mut sp = self.sparse.take().ok_or(BundleError::Singular { what: "reduced camera system", index: 0 })?;
            if !sp.factor() {
                self.sparse = Some(sp);
                return Err(singular);
            }
            Ok(Factored::Sparse(Box::new(sp)))
        }
    }

    /// The first camera whose own block of the reduced system is not positive definite (a camera
    /// nothing determines), for an error that names it.
    fn singular_camera(&self) -> Option<BundleError> {
        self.row_vals.iter().enumerate().find_map(|(i, vals)| {
            let m = (vals[0] + vals[0].transpose()) * 0.5;
            m.cholesky().is_none().then(|| BundleError::Singular { what: "camera", index: self.red_cams[i] })
        })
    }

    fn restore(&mut self, f: Factored) {
        if let Factored::Sparse(sp) = f {
            self.sparse = Some(*sp);
        }
    }

    /// Solves the reduced system; `None` if it is not positive definite.
    fn solve_reduced(&mut self) -> Option<Vec<f64>> {
        let t = Instant::now();
        let n = self.n;
        let mut b = Mat::<f64>::zeros(n, 1);
        for (i, r) in self.rhs.iter().enumerate() {
            for a in 0..D {
                b[(i * D + a, 0)] = r[a];
            }
        }
        let ok = if n == 0 {
            true
        } else {
            match self.assemble_dense_or_sparse() {
                Ok(f) => {
                    f.solve(&mut b);
                    self.restore(f);
                    true
                }
                Err(_) => false,
            }
        };
        self.linear_seconds += t.elapsed().as_secs_f64();
        let x: Vec<f64> = (0..n).map(|k| b[(k, 0)]).collect();
        (ok && x.iter().all(|v| v.is_finite())).then_some(x)
    }

    fn lm(
        &mut self,
        cams: &mut Vec<SVector<f64, D>>,
        pts: &mut Vec<Vector3<f64>>,
        active: &[bool],
    ) -> Result<LmResult> {
        let cfg = self.config;
        let mut cost = self
            .cost(cams, pts, active)
            .ok_or(BundleError::BadStart { invalid: active.iter().filter(|a| !**a).count() })?;
        let mut radius = cfg.initial_radius;
        let mut decrease_factor = 2.0;
        let mut iterations = 0;
        let mut successful = 0;
        let mut termination = Termination::MaxIterations;
        self.linearize(cams, pts, active);
        let p = self.p;
        while iterations < cfg.max_iterations {
            let gmax = self
                .gc
                .iter()
                .flat_map(|g| g.iter())
                .chain(self.gp.iter().enumerate().filter(|(j, _)| !p.point_fixed[*j]).flat_map(|(_, g)| g.iter()))
                .fold(0.0f64, |m, v| m.max(v.abs()));
            if gmax <= cfg.gradient_tolerance {
                termination = Termination::GradientTolerance;
                break;
            }
            iterations += 1;
            let lambda = 1.0 / radius;
            self.schur(lambda);
            let step = self.solve_reduced();
            let Some(dc) = step else {
                radius /= decrease_factor;
                decrease_factor *= 2.0;
                if radius < MIN_RADIUS {
                    termination = Termination::NoProgress;
                    break;
                }
                continue;
            };
            // Back-substitute the points.
            let (vinv, gp, w, pt_ptr, pt_obs, cam_red) =
                (&self.vinv, &self.gp, &self.w, &self.pt_ptr, &self.pt_obs, &self.cam_red);
            let dp: Vec<Vector3<f64>> = (0..p.points.len())
                .into_par_iter()
                .with_min_len(64)
                .map(|j| {
                    if p.point_fixed[j] {
                        return Vector3::zeros();
                    }
                    let mut b = -gp[j];
                    for &o in &pt_obs[pt_ptr[j]..pt_ptr[j + 1]] {
                        if let Some(i) = cam_red[p.observations[o].camera] {
                            let d = SVector::<f64, D>::from_column_slice(&dc[i * D..(i + 1) * D]);
                            b -= w[o].transpose() * d;
                        }
                    }
                    vinv[j] * b
                })
                .collect();
            // Model decrease ½(−gᵀδ + λ δᵀ D δ).
            let mut gd = 0.0;
            let mut dd = 0.0;
            let mut step_norm2 = 0.0;
            for (i, g) in self.gc.iter().enumerate() {
                for a in 0..D {
                    let d = dc[i * D + a];
                    gd += g[a] * d;
                    dd += self.u[i][(a, a)].clamp(MIN_DIAGONAL, MAX_DIAGONAL) * d * d;
                    step_norm2 += d * d;
                }
            }
            for (j, d) in dp.iter().enumerate() {
                if p.point_fixed[j] {
                    continue;
                }
                gd += self.gp[j].dot(d);
                for a in 0..3 {
                    dd += self.v[j][(a, a)].clamp(MIN_DIAGONAL, MAX_DIAGONAL) * d[a] * d[a];
                }
                step_norm2 += d.norm_squared();
            }
            let model_decrease = 0.5 * (-gd + lambda * dd);
            let x_norm2: f64 =
                cams.iter().map(|c| c.norm_squared()).sum::<f64>() + pts.iter().map(|x| x.norm_squared()).sum::<f64>();
            if step_norm2.sqrt() <= cfg.parameter_tolerance * (x_norm2.sqrt() + cfg.parameter_tolerance) {
                termination = Termination::ParameterTolerance;
                break;
            }
            let new_cams: Vec<SVector<f64, D>> = cams
                .iter()
                .enumerate()
                .map(|(c, x)| match self.cam_red[c] {
                    Some(i) => {
                        let d = SVector::<f64, D>::from_column_slice(&dc[i * D..(i + 1) * D]);
                        p.model.retract(x, &d)
                    }
                    None => *x,
                })
                .collect();
            let new_pts: Vec<Vector3<f64>> = pts.iter().zip(&dp).map(|(x, d)| x + d).collect();
            let new_cost = self.cost(&new_cams, &new_pts, active);
            let rho = match new_cost {
                Some(nc) if model_decrease > 0.0 => (cost - nc) / model_decrease,
                _ => f64::NEG_INFINITY,
            };
            if rho > MIN_RELATIVE_DECREASE {
                let nc = new_cost.unwrap_or(cost);
                let change = cost - nc;
                *cams = new_cams;
                *pts = new_pts;
                cost = nc;
                successful += 1;
                radius = (radius / (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3))).min(1e16);
                decrease_factor = 2.0;
                tracing::debug!(iteration = iterations, cost, radius, "bundle: step accepted");
                if change.abs() <= cfg.function_tolerance * cost {
                    termination = Termination::FunctionTolerance;
                    break;
                }
                self.linearize(cams, pts, active);
            } else {
                radius /= decrease_factor;
                decrease_factor *= 2.0;
                if radius < MIN_RADIUS {
                    termination = Termination::NoProgress;
                    break;
                }
            }
        }
        Ok(LmResult { iterations, successful, termination, cost })
    }
}

/// Compressed rows: for each key in `0..n`, the indices of the items mapping to it.
fn csr(n: usize, keys: impl Iterator<Item = Option<usize>> + Clone) -> (Vec<usize>, Vec<usize>) {
    let mut ptr = vec![0usize; n + 1];
    for k in keys.clone().flatten() {
        ptr[k + 1] += 1;
    }
    for i in 0..n {
        ptr[i + 1] += ptr[i];
    }
    let mut fill = ptr.clone();
    let mut idx = vec![0usize; ptr[n]];
    for (o, k) in keys.enumerate() {
        if let Some(k) = k {
            idx[fill[k]] = o;
            fill[k] += 1;
        }
    }
    (ptr, idx)
}
