//! Solves a BAL problem and prints one JSON line (as `roverloc bundle --bal FILE --json`, without
//! the rest of the workspace): `cargo run --release -p bundle --example bal_solve -- FILE [dense|sparse|auto] [MAX_ITER] [FTOL]`.
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::time::Instant;

use bundle::{Gauge, LinearSolver, SolverConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or("usage: bal_solve FILE [dense|sparse|auto] [MAX_ITER] [FTOL]")?;
    let linear_solver = match args.get(2).map(String::as_str) {
        Some("dense") => LinearSolver::Dense,
        Some("sparse") => LinearSolver::Sparse,
        _ => LinearSolver::Auto,
    };
    let max_iterations = args.get(3).map_or(Ok(50), |s| s.parse())?;
    let function_tolerance = args.get(4).map_or(Ok(1e-6), |s| s.parse())?;
    let t0 = Instant::now();
    let problem = bundle::bal::read_bal(std::path::Path::new(path))?;
    let read_s = t0.elapsed().as_secs_f64();
    let config = SolverConfig {
        gauge: Gauge::Free,
        linear_solver,
        max_iterations,
        function_tolerance,
        ..SolverConfig::default()
    };
    let t1 = Instant::now();
    let sol = bundle::solve(&problem, &config)?;
    let solve_s = t1.elapsed().as_secs_f64();
    let s = &sol.summary;
    println!(
        "{{\"initial_cost\":{:e},\"final_cost\":{:.10e},\"iterations\":{},\"successful\":{},\"termination\":\"{:?}\",\"solve_seconds\":{:.4},\"linear_seconds\":{:.4},\"read_seconds\":{:.3},\"linear\":\"{:?}\"}}",
        s.initial_cost,
        s.final_cost,
        s.iterations,
        s.successful_iterations,
        s.termination,
        solve_s,
        s.linear_solver_seconds,
        read_s,
        s.linear_solver
    );
    Ok(())
}
