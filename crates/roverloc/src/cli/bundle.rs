//! `roverloc bundle --bal FILE`: solve a BAL problem and report it as Ceres does.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use bundle::{Gauge, LinearSolver, SolverConfig, Termination};
use serde::Serialize;

/// What `roverloc bundle --bal` reports (one JSON line with `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct BalReport {
    /// The problem file.
    pub file: String,
    /// Cameras.
    pub cameras: usize,
    /// Points.
    pub points: usize,
    /// Observations.
    pub observations: usize,
    /// `½ Σ r²` at the start.
    pub initial_cost: f64,
    /// `½ Σ r²` at the end.
    pub final_cost: f64,
    /// LM iterations (successful and not).
    pub iterations: usize,
    /// Successful iterations.
    pub successful_iterations: usize,
    /// Why it stopped.
    pub termination: Termination,
    /// Wall time of the solve alone, seconds.
    pub solve_seconds: f64,
    /// Of which in the reduced-camera-system factorisations and solves, seconds.
    pub linear_solver_seconds: f64,
    /// Wall time of reading the file, seconds.
    pub read_seconds: f64,
    /// Dense or sparse factorisation of the reduced camera system.
    pub linear_solver: LinearSolver,
    /// Worker threads.
    pub threads: usize,
}

/// Reads and solves `path` with `config` (its gauge is set free, as BAL problems have no datum).
pub fn run_bal(path: &Path, config: &SolverConfig) -> Result<BalReport> {
    let t0 = Instant::now();
    let problem = bundle::bal::read_bal(path).with_context(|| format!("reading {}", path.display()))?;
    let read_seconds = t0.elapsed().as_secs_f64();
    let config = SolverConfig { gauge: Gauge::Free, ..*config };
    let t1 = Instant::now();
    let solution = bundle::solve(&problem, &config)?;
    let solve_seconds = t1.elapsed().as_secs_f64();
    let s = &solution.summary;
    Ok(BalReport {
        file: path.display().to_string(),
        cameras: problem.cameras.len(),
        points: problem.points.len(),
        observations: problem.observations.len(),
        initial_cost: s.initial_cost,
        final_cost: s.final_cost,
        iterations: s.iterations,
        successful_iterations: s.successful_iterations,
        termination: s.termination,
        solve_seconds,
        linear_solver_seconds: s.linear_solver_seconds,
        read_seconds,
        linear_solver: s.linear_solver,
        threads: rayon::current_num_threads(),
    })
}
