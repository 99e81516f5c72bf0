//! Integration tests of the rover-network adjustment: recovery, gauge, outliers, covariance,
//! incremental mode, dense/sparse agreement.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stderr)]

use bundle::network::{NetworkProblem, carry_forward, control_covariance, network_problem, pose_prior, pose_vector};
use bundle::{BundleError, Gauge, LinearSolver, Loss, Observation, PointPrior, SolverConfig, covariance, solve};
use camera::{Cahv, CameraModel};
use mars_frames::pose::{Pose, Rover, Site};
use nalgebra::{Isometry3, Matrix3, Matrix6, Point2, Rotation3, SVector, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Pixel noise σ of the synthetic matches.
const SIGMA_PX: f64 = 0.5;
const IMAGE_PX: f64 = 1024.0;

/// A rover-like network: at each site a panorama of `pairs` stereo pairs on a 1.5 m mast (one
/// mast pose per pair, left/right 0.2 m apart as known sensors), ground tie points around.
struct Net {
    truth_poses: Vec<Pose<Site, Rover>>,
    truth_points: Vec<Vector3<f64>>,
    sensors: Vec<CameraModel>,
    observations: Vec<Observation>,
    /// The site of each block.
    site_of: Vec<usize>,
}

fn sensors() -> Vec<CameraModel> {
    // Optical frame (x right, y down, z forward) in the body frame (x forward, y right, z down).
    let r_body_cam = Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()]);
    let pp = Point2::new(IMAGE_PX / 2.0 - 0.5, IMAGE_PX / 2.0 - 0.5);
    [-0.1, 0.1]
        .iter()
        .map(|&y| {
            CameraModel::from(
                Cahv::from_optical_frame(Vector3::new(0.0, y, 0.0), &r_body_cam, 700.0, 700.0, pp).unwrap(),
            )
        })
        .collect()
}

fn network(seed: u64, sites: &[Vector3<f64>], pairs: usize, points_per_site: usize) -> Net {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let sensors = sensors();
    let mut truth_poses = Vec::new();
    let mut site_of = Vec::new();
    for (s, o) in sites.iter().enumerate() {
        for k in 0..pairs {
            let yaw = 2.0 * std::f64::consts::PI * k as f64 / pairs as f64 + 0.3 * s as f64;
            let r = UnitQuaternion::from_euler_angles(0.0, -0.45, yaw);
            let t = o + Vector3::new(0.0, 0.0, -1.5);
            truth_poses.push(Pose::from_isometry(Isometry3::from_parts(Translation3::from(t), r)));
            site_of.push(s);
        }
    }
    let mut truth_points = Vec::new();
    for o in sites {
        for _ in 0..points_per_site {
            let a = rng.random_range(0.0..2.0 * std::f64::consts::PI);
            let d = rng.random_range(2.5..12.0);
            let h = if rng.random_bool(0.2) { -rng.random_range(0.0..0.6) } else { 0.05 * n01.sample(&mut rng) };
            truth_points.push(o + Vector3::new(d * a.cos(), d * a.sin(), h));
        }
    }
    let mut observations = Vec::new();
    for (c, pose) in truth_poses.iter().enumerate() {
        for (j, x) in truth_points.iter().enumerate() {
            let p_body = pose.inverse().transform_point(&(*x).into()).coords;
            for (sidx, m) in sensors.iter().enumerate() {
                let Ok(px) = m.project(&p_body) else { continue };
                let forward = p_body.x; // depth along the body's forward axis
                if forward < 0.5 || px.x < 0.0 || px.y < 0.0 || px.x > IMAGE_PX - 1.0 || px.y > IMAGE_PX - 1.0 {
                    continue;
                }
                let pixel = [px.x + SIGMA_PX * n01.sample(&mut rng), px.y + SIGMA_PX * n01.sample(&mut rng)];
                observations.push(Observation { camera: c, point: j, sensor: sidx as u32, pixel, sigma_px: SIGMA_PX });
            }
        }
    }
    Net { truth_poses, truth_points, sensors, observations, site_of }
}

/// The problem with perturbed initial poses (except block 0, the datum) and points.
fn perturbed(net: &Net, seed: u64) -> NetworkProblem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let n01 = Normal::new(0.0, 1.0).unwrap();
    let poses: Vec<Pose<Site, Rover>> = net
        .truth_poses
        .iter()
        .enumerate()
        .map(|(c, p)| {
            if c == 0 {
                return *p;
            }
            let dr = UnitQuaternion::from_scaled_axis(0.01 * Vector3::from_fn(|_, _| n01.sample(&mut rng)));
            let dt = 0.1 * Vector3::from_fn(|_, _| n01.sample(&mut rng));
            Pose::from_isometry(Isometry3::from_parts(Translation3::from(p.translation() + dt), dr * p.rotation()))
        })
        .collect();
    let points = net.truth_points.iter().map(|x| x + 0.2 * Vector3::from_fn(|_, _| n01.sample(&mut rng))).collect();
    // Keep only points seen at least twice.
    network_problem(net.sensors.clone(), &poses, points, net.observations.clone()).unwrap()
}

fn pose_errors(cams: &[SVector<f64, 6>], truth: &[Pose<Site, Rover>]) -> (f64, f64) {
    let mut pos: f64 = 0.0;
    let mut rot: f64 = 0.0;
    for (c, t) in cams.iter().zip(truth) {
        let tv = pose_vector(t);
        pos = pos.max((c.fixed_rows::<3>(3) - tv.fixed_rows::<3>(3)).norm());
        let ra = Rotation3::new(c.fixed_rows::<3>(0).into_owned());
        let rb = Rotation3::new(tv.fixed_rows::<3>(0).into_owned());
        rot = rot.max((ra * rb.inverse()).angle());
    }
    (pos, rot)
}

/// The largest squared Mahalanobis distance of a block's 6-dof error against its covariance.
fn worst_mahalanobis(
    p: &NetworkProblem,
    cams: &[SVector<f64, 6>],
    truth: &[Pose<Site, Rover>],
    cv: &bundle::Covariance<6>,
) -> f64 {
    let mut worst: f64 = 0.0;
    for c in 0..cams.len() {
        if p.camera_fixed[c] {
            continue;
        }
        let e = bundle::CameraBlock::local(&p.model, &cams[c], &pose_vector(&truth[c]));
        let d2 = (e.transpose() * cv.cameras[c].try_inverse().unwrap() * e)[(0, 0)];
        worst = worst.max(d2);
    }
    worst
}

/// χ²₆ at 99.9 %.
const CHI2_6_999: f64 = 22.458;

fn tight() -> SolverConfig {
    SolverConfig { function_tolerance: 1e-10, ..SolverConfig::default() }
}

fn two_sites() -> Vec<Vector3<f64>> {
    vec![Vector3::zeros(), Vector3::new(8.0, 3.0, 0.0)]
}

#[test]
fn perturbed_rover_network_recovers_truth() {
    let net = network(1, &two_sites(), 8, 150);
    let mut p = perturbed(&net, 1);
    p.camera_fixed[0] = true;
    let (pos0, rot0) = pose_errors(&p.cameras, &net.truth_poses);
    let sol = solve(&p, &tight()).unwrap();
    let (pos, rot) = pose_errors(&sol.cameras, &net.truth_poses);
    eprintln!(
        "network: largest block error {pos:.4} m, {:.4} deg (start {pos0:.3} m, {:.3} deg); rms {:.3} -> {:.3} sigma",
        rot.to_degrees(),
        rot0.to_degrees(),
        sol.summary.rms_before,
        sol.summary.rms_after
    );
    // Tolerance: every block within 8 cm and 0.3° (the second site hangs on ground points 2.5–12 m
    // out, so its rotation is known to ~0.1°), and within the 99.9 % ellipsoid of its predicted
    // covariance (χ²₆ = 22.5; 15 blocks).
    assert!(pos < 0.08 && rot < 0.3f64.to_radians(), "pos {pos} m, rot {rot} rad (start {pos0}, {rot0})");
    let cv = covariance(&p, &sol, &[], &tight()).unwrap();
    let d2 = worst_mahalanobis(&p, &sol.cameras, &net.truth_poses, &cv);
    assert!(d2 < CHI2_6_999, "worst Mahalanobis² {d2}");
    let mut point_err: Vec<f64> = sol.points.iter().zip(&net.truth_points).map(|(a, b)| (a - b).norm()).collect();
    point_err.sort_by(f64::total_cmp);
    // Tolerance: 90 % of the tie points within 5 cm (ranges up to 12 m, 0.2 m stereo baseline).
    let p90 = point_err[point_err.len() * 9 / 10];
    assert!(p90 < 0.05, "90th percentile point error {p90} m");
    // The whitened residual RMS at the optimum is the noise (≈1 σ, slightly less for the fitted dof).
    let rms = sol.summary.rms_after;
    // Expected √(1 − unknowns/measurements) ≈ 0.8–0.95 here (many points seen by one pair).
    assert!((0.7..1.05).contains(&rms), "rms {rms} σ (before {})", sol.summary.rms_before);
    assert!(sol.summary.rms_before > 10.0 * rms);
    assert_eq!(sol.summary.linear_solver, LinearSolver::Dense);
}

#[test]
fn dense_and_sparse_reduced_systems_agree() {
    let net = network(2, &two_sites(), 6, 80);
    let mut p = perturbed(&net, 2);
    p.camera_fixed[0] = true;
    let dense = SolverConfig { linear_solver: LinearSolver::Dense, ..SolverConfig::default() };
    let sparse = SolverConfig { linear_solver: LinearSolver::Sparse, ..SolverConfig::default() };
    let a = solve(&p, &dense).unwrap();
    let b = solve(&p, &sparse).unwrap();
    assert_eq!(b.summary.linear_solver, LinearSolver::Sparse);
    // Same iterations, same optimum to rounding (1e-9 relative in cost, 1e-7 m in position).
    assert_eq!(a.summary.iterations, b.summary.iterations);
    assert!((a.summary.final_cost - b.summary.final_cost).abs() <= 1e-9 * a.summary.final_cost);
    for (x, y) in a.cameras.iter().zip(&b.cameras) {
        assert!((x - y).norm() < 1e-7);
    }
    let ca = covariance(&p, &a, &[3, 10], &dense).unwrap();
    let cb = covariance(&p, &b, &[3, 10], &sparse).unwrap();
    for (x, y) in ca.cameras.iter().zip(&cb.cameras) {
        assert!((x - y).norm() <= 1e-6 * x.norm().max(1e-12));
    }
    for ((_, x), (_, y)) in ca.points.iter().zip(&cb.points) {
        assert!((x - y).norm() <= 1e-6 * x.norm());
    }
    assert!(ca.cameras[0].norm() == 0.0, "the fixed block has no covariance");
}

#[test]
fn no_datum_is_a_clear_error_not_a_panic() {
    let net = network(3, &two_sites()[..1], 4, 60);
    let p = perturbed(&net, 3);
    match solve(&p, &SolverConfig::default()) {
        Err(BundleError::GaugeFreedom { control_points: 0 }) => {}
        other => panic!("expected GaugeFreedom, got {other:?}"),
    }
    // A free gauge is solved (held by the damping) but has no covariance.
    let free = SolverConfig { gauge: Gauge::Free, ..SolverConfig::default() };
    let sol = solve(&p, &free).unwrap();
    assert!(sol.summary.final_cost < sol.summary.initial_cost);
    assert!(matches!(covariance(&p, &sol, &[], &free), Err(BundleError::GaugeFreedom { .. })));
    // Two control points are not a datum either; three are.
    let mut q = p.clone();
    for j in 0..2 {
        q.point_priors
            .push(PointPrior::from_covariance(j, net.truth_points[j], &control_covariance([0.05; 3])).unwrap());
    }
    assert!(matches!(solve(&q, &SolverConfig::default()), Err(BundleError::GaugeFreedom { control_points: 2 })));
}

#[test]
fn pose_priors_and_control_points_hold_the_datum() {
    let net = network(4, &two_sites(), 6, 100);
    let mut p = perturbed(&net, 4);
    // Onboard poses for every block with 2 mrad / 5 cm σ (full 6×6, here diagonal) and three orbital
    // landmarks with 5 cm σ; nothing fixed.
    let cov =
        Matrix6::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[4e-6, 4e-6, 4e-6, 2.5e-3, 2.5e-3, 2.5e-3]));
    for (c, t) in net.truth_poses.iter().enumerate() {
        p.camera_priors.push(pose_prior(c, t, &cov).unwrap());
    }
    for j in [0, 150, 199] {
        p.point_priors
            .push(PointPrior::from_covariance(j, net.truth_points[j], &control_covariance([0.05; 3])).unwrap());
    }
    let sol = solve(&p, &tight()).unwrap();
    let (pos, rot) = pose_errors(&sol.cameras, &net.truth_poses);
    // Tolerance: the priors (centred on truth, 5 cm / 2 mrad) and 0.5 px images: within 8 cm and
    // 0.3°, and every block inside its predicted 99.9 % ellipsoid.
    assert!(pos < 0.08 && rot < 0.3f64.to_radians(), "pos {pos} rot {rot}");
    let cv = covariance(&p, &sol, &[5], &tight()).unwrap();
    let d2 = worst_mahalanobis(&p, &sol.cameras, &net.truth_poses, &cv);
    assert!(d2 < CHI2_6_999, "worst Mahalanobis² {d2}");
    for (c, m) in cv.cameras.iter().enumerate() {
        // The adjusted pose is better known than its prior (information only adds).
        for a in 0..6 {
            assert!(m[(a, a)] > 0.0 && m[(a, a)] <= cov[(a, a)] * (1.0 + 1e-9), "block {c} axis {a}");
        }
    }
}

#[test]
fn twenty_percent_outliers_are_rejected() {
    let net = network(5, &two_sites(), 8, 150);
    let mut p = perturbed(&net, 5);
    p.camera_fixed[0] = true;
    let mut rng = ChaCha8Rng::seed_from_u64(55);
    let mut is_outlier = vec![false; p.observations.len()];
    for (o, ob) in p.observations.iter_mut().enumerate() {
        if rng.random_bool(0.2) {
            let r = rng.random_range(10.0..80.0);
            let a = rng.random_range(0.0..2.0 * std::f64::consts::PI);
            ob.pixel[0] += r * a.cos();
            ob.pixel[1] += r * a.sin();
            is_outlier[o] = true;
        }
    }
    let cfg = SolverConfig {
        loss: Loss::Cauchy { scale_sigma: 2.0 },
        outlier_threshold_sigma: Some(4.0),
        max_iterations: 100,
        ..SolverConfig::default()
    };
    let sol = solve(&p, &cfg).unwrap();
    // Redundancy: an outlier on a point seen only a few times can be absorbed by the point (with
    // two observations one of the four components is redundant); count points seen ≥ 5 times.
    let mut seen = vec![0usize; p.points.len()];
    for o in &p.observations {
        seen[o.point] += 1;
    }
    let n_out = is_outlier.iter().filter(|x| **x).count();
    let caught = is_outlier.iter().zip(&sol.active).filter(|(o, a)| **o && !**a).count();
    let redundant: Vec<usize> =
        (0..p.observations.len()).filter(|&o| is_outlier[o] && seen[p.observations[o].point] >= 5).collect();
    let caught_redundant = redundant.iter().filter(|&&o| !sol.active[o]).count();
    let false_rejects = is_outlier.iter().zip(&sol.active).filter(|(o, a)| !**o && !**a).count();
    // Tolerance: outliers are ≥ 10 px = 20 σ off: ≥ 97 % on well-observed points and ≥ 90 % overall
    // are caught; a 4 σ cut on 2-D Gaussian residuals rejects e^{-8} ≈ 0.03 % of inliers, plus
    // inliers of points spoiled by an absorbed outlier (allow 4 %).
    assert!(
        caught_redundant as f64 >= 0.97 * redundant.len() as f64,
        "caught {caught_redundant} of {} on well-observed points",
        redundant.len()
    );
    assert!(caught as f64 >= 0.9 * n_out as f64, "caught {caught} of {n_out}");
    assert!(false_rejects as f64 <= 0.04 * (p.observations.len() - n_out) as f64, "{false_rejects} inliers rejected");
    let (pos, rot) = pose_errors(&sol.cameras, &net.truth_poses);
    // Same bound as the clean network.
    assert!(pos < 0.08 && rot < 0.3f64.to_radians(), "pos {pos} rot {rot}");
}

#[test]
fn predicted_95_percent_ellipsoids_hold_95_percent_of_errors() {
    // Over seeded noise draws, the position error of every free block (3 dof) against its predicted
    // 3×3 covariance: χ²₃(95 %) = 7.815.
    let mut inside = 0usize;
    let mut total = 0usize;
    for seed in 0..30u64 {
        let net = network(100 + seed, &two_sites()[..1], 8, 100);
        let mut p = perturbed(&net, seed);
        p.camera_fixed[0] = true;
        let cfg = SolverConfig { function_tolerance: 1e-10, ..SolverConfig::default() };
        let sol = solve(&p, &cfg).unwrap();
        let cv = covariance(&p, &sol, &[], &cfg).unwrap();
        for c in 1..p.cameras.len() {
            // The covariance is of the left-perturbation tangent; its translation part is the error
            // of exp(δ)·T in position after subtracting δθ × t (t of the truth).
            let e = bundle::CameraBlock::local(&p.model, &sol.cameras[c], &pose_vector(&net.truth_poses[c]));
            let s = cv.cameras[c];
            let m = s.try_inverse().unwrap();
            let d2 = (e.transpose() * m * e)[(0, 0)];
            // 6-dof test: χ²₆(95 %) = 12.592.
            inside += usize::from(d2 <= 12.592);
            total += 1;
        }
    }
    let share = inside as f64 / total as f64;
    eprintln!("inside the predicted 95 % ellipsoid: {inside} of {total} = {share:.3}");
    // Tolerance: 210 draws of a 95 % event: binomial σ ≈ 1.5 %; accept 89–99 %.
    assert!((0.89..=0.99).contains(&share), "share inside {share} of {total}");
}

#[test]
fn incremental_step_with_marginal_prior_matches_integrated() {
    let net = network(7, &two_sites(), 8, 120);
    let p = perturbed(&net, 7);
    let site0: Vec<usize> = (0..p.cameras.len()).filter(|&c| net.site_of[c] == 0).collect();
    let site1: Vec<usize> = (0..p.cameras.len()).filter(|&c| net.site_of[c] == 1).collect();
    // Step 1: site 0 alone, its first block the datum.
    let obs0: Vec<Observation> = p.observations.iter().filter(|o| net.site_of[o.camera] == 0).copied().collect();
    let poses0: Vec<Pose<Site, Rover>> = site0.iter().map(|&c| bundle::network::vector_pose(&p.cameras[c])).collect();
    let mut p0 = network_problem(net.sensors.clone(), &poses0, p.points.clone(), obs0).unwrap();
    p0.camera_fixed[0] = true;
    let s0 = solve(&p0, &SolverConfig::default()).unwrap();
    let c0 = covariance(&p0, &s0, &[], &SolverConfig::default()).unwrap();
    // Step 2: site 1's blocks with the last two of site 0 carried forward as priors (block 0 is
    // fixed: its zero covariance cannot be a prior, so keep it fixed instead).
    let keep = [site0.len() - 2, site0.len() - 1];
    let priors = carry_forward(&s0, &c0, &keep).unwrap();
    let mut cams: Vec<Pose<Site, Rover>> = keep.iter().map(|&k| bundle::network::vector_pose(&s0.cameras[k])).collect();
    cams.extend(site1.iter().map(|&c| bundle::network::vector_pose(&p.cameras[c])));
    let mut map = vec![usize::MAX; p.cameras.len()];
    map[site0[keep[0]]] = 0;
    map[site0[keep[1]]] = 1;
    for (k, &c) in site1.iter().enumerate() {
        map[c] = 2 + k;
    }
    let obs1: Vec<Observation> = p
        .observations
        .iter()
        .filter(|o| net.site_of[o.camera] == 1)
        .map(|o| Observation { camera: map[o.camera], ..*o })
        .collect();
    let mut p1 = network_problem(net.sensors.clone(), &cams, s0.points.clone(), obs1).unwrap();
    p1.camera_priors = priors;
    let s1 = solve(&p1, &SolverConfig::default()).unwrap();
    let truth1: Vec<Pose<Site, Rover>> = site1.iter().map(|&c| net.truth_poses[c]).collect();
    let (pos, rot) = pose_errors(&s1.cameras[2..], &truth1);
    // Integrated reference.
    let mut pi = p.clone();
    pi.camera_fixed[0] = true;
    let si = solve(&pi, &SolverConfig::default()).unwrap();
    let integ: Vec<SVector<f64, 6>> = site1.iter().map(|&c| si.cameras[c]).collect();
    let (pos_i, _) = pose_errors(&integ, &truth1);
    // Tolerance: the incremental site-1 blocks within 10 cm and 0.5° of truth, and within 5 cm of
    // the integrated solution's error level.
    assert!(pos < 0.1 && rot < 0.5f64.to_radians(), "incremental pos {pos} rot {rot}");
    assert!(pos < pos_i + 0.05, "incremental {pos} vs integrated {pos_i}");
}

/// A straight chain of `n` rover blocks 5 m apart along a curve, each turned a little, nothing
/// observed: only relative priors tie them.
fn chain_truth(n: usize) -> Vec<Pose<Site, Rover>> {
    (0..n)
        .map(|k| {
            let yaw = 0.2 * k as f64;
            let t = Vector3::new(5.0 * k as f64, (k * k) as f64 * 0.3, 0.1 * k as f64);
            Pose::from_isometry(Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_euler_angles(0.01 * k as f64, -0.02, yaw),
            ))
        })
        .collect()
}

#[test]
fn relative_priors_carry_a_correction_along_a_chain_with_growing_covariance() {
    let truth = chain_truth(6);
    let tv: Vec<SVector<f64, 6>> = truth.iter().map(pose_vector).collect();
    // Start every block off by 0.5 m and 3°, except the first (the datum, held by a prior).
    let start: Vec<Pose<Site, Rover>> = truth
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if k == 0 {
                return *p;
            }
            let dr = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.05);
            Pose::from_isometry(Isometry3::from_parts(
                Translation3::from(p.translation() + Vector3::new(0.5, -0.3, 0.2)),
                dr * p.rotation(),
            ))
        })
        .collect();
    let mut p = network_problem(sensors(), &start, Vec::new(), Vec::new()).unwrap();
    let tiny = Matrix6::from_diagonal(&SVector::<f64, 6>::from_element(1e-12));
    p.camera_priors.push(pose_prior(0, &truth[0], &tiny).unwrap());
    // Relative motion exact; its residual covariance: 1 mrad on every rotation axis, 2 cm on
    // every translation axis (in the `from` body frame).
    let (sr, st) = (1e-3f64, 0.02f64);
    let rel_cov = Matrix6::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[
        sr * sr,
        sr * sr,
        sr * sr,
        st * st,
        st * st,
        st * st,
    ]));
    for k in 0..truth.len() - 1 {
        let mean = bundle::network::relative_vector(&tv[k], &tv[k + 1]);
        p.relative_priors.push(bundle::RelativePrior::from_covariance(k, k + 1, mean, &rel_cov).unwrap());
    }
    let sol = solve(&p, &tight()).unwrap();
    let (pos, rot) = pose_errors(&sol.cameras, &truth);
    // Tolerance: exact motions, so the chain closes onto truth to the solver's tolerance (1e-6 m,
    // 1e-7 rad; the Jacobians are central differences).
    assert!(pos < 1e-6 && rot < 1e-7, "pos {pos} m, rot {rot} rad");
    assert!(sol.summary.final_cost < 1e-12, "cost {}", sol.summary.final_cost);
    // Covariance, derived independently. With block 0 exact, block k's rotation is R₀ composed
    // with k motions whose rotation errors are isotropic (σr² I in each `from` frame), so in the
    // left S tangent tr Σ_θθ = 3kσr² (a trace is invariant to the frame rotations).
    let cv = covariance(&p, &sol, &[], &tight()).unwrap();
    let rot_trace = |c: usize| cv.cameras[c].fixed_view::<3, 3>(0, 0).trace();
    for c in 1..truth.len() {
        // Rotations compose: k independent 1-mrad motions give tr Σ_θθ = 3 k σr².
        let want = 3.0 * c as f64 * sr * sr;
        assert!((rot_trace(c) - want).abs() < 1e-3 * want, "block {c}: {} vs {want}", rot_trace(c));
    }
    // Block 1: R₁ = Exp(R₀δθ_rel)·R₀R̄, t₁ = t₀ + R₀(t̄ + δt_rel). The left tangent moves t₁ by
    // δθ × t₁ + δt, so δt = R₀δt_rel − (R₀δθ_rel) × t₁ and tr Σ_tt = 3σt² + σr²·2|t₁|².
    let t1 = cv.cameras[1].fixed_view::<3, 3>(3, 3).trace();
    let want1 = 3.0 * st * st + sr * sr * 2.0 * truth[1].translation().norm_squared();
    assert!((t1 - want1).abs() < 1e-3 * want1, "block 1 translation trace {t1} vs {want1}");
    // Further blocks grow (information only from the chain).
    for c in 2..truth.len() {
        assert!(cv.cameras[c].trace() > cv.cameras[c - 1].trace());
    }
}

#[test]
fn relative_priors_on_a_camera_without_relative_motion_are_refused() {
    let text = "2 1 2\n0 0 10 5\n1 0 -8 4\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0\n0\n0\n1\n0\n-5\n100\n0\n0\n0.1\n0\n0\n";
    let mut p = bundle::bal::parse_bal(text, "t").unwrap();
    p.relative_priors.push(bundle::RelativePrior {
        from: 0,
        to: 1,
        mean: SVector::zeros(),
        sqrt_info: nalgebra::SMatrix::identity(),
    });
    assert!(matches!(p.validate(), Err(BundleError::Unsupported { what: "relative priors", index: 0 })));
    p.relative_priors[0].to = 5;
    assert!(matches!(p.validate(), Err(BundleError::BadIndex { what: "relative prior", index: 5, .. })));
}

#[test]
fn orbital_landmarks_on_an_adjustable_map_translation_fix_the_heading() {
    // A rover at the S origin (position known, heading off by 2°), landmarks 1.5–3 km away seen in
    // its camera; their map coordinates (east, north) carry a common unknown translation of
    // (−250, 160) m. The map frame is a block with axes east, north, up: t_s_map's rotation maps
    // (e, n, u) to S (north, east, down) and is held fixed; its translation is adjusted.
    let r_s_map = Rotation3::from_matrix_unchecked(Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0));
    let offset_en = Vector3::new(-250.0, 160.0, 0.0);
    let t_true = r_s_map * -offset_en; // map origin in S: x_S = R (m − offset)
    let rover_true: Pose<Site, Rover> = Pose::from_isometry(Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -1.5),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7),
    ));
    // One wide camera (a CAHV with a 170° field would be unphysical): several yaws of the mast
    // are blocks of one rigid body here, so use several sensors, each the forward camera turned.
    let r_body_cam = Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()]);
    let pp = Point2::new(IMAGE_PX / 2.0 - 0.5, IMAGE_PX / 2.0 - 0.5);
    let mut cams = Vec::new();
    for k in 0..8 {
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), k as f64 * std::f64::consts::FRAC_PI_4);
        let r = yaw.matrix() * r_body_cam;
        cams.push(CameraModel::from(Cahv::from_optical_frame(Vector3::zeros(), &r, 700.0, 700.0, pp).unwrap()));
    }
    let landmarks_s = [
        Vector3::new(2500.0, 300.0, -40.0),
        Vector3::new(-1200.0, 1800.0, -20.0),
        Vector3::new(-900.0, -2600.0, -60.0),
        Vector3::new(1500.0, -1400.0, -10.0),
    ];
    let mut obs = Vec::new();
    for (j, x) in landmarks_s.iter().enumerate() {
        let p_body = rover_true.inverse().transform_point(&(*x).into()).coords;
        let mut seen = false;
        for (s, m) in cams.iter().enumerate() {
            let Ok(px) = m.project(&p_body) else { continue };
            let ray = m.unproject(&px).unwrap();
            if ray.direction.dot(&(p_body - ray.origin)) <= 0.0 || px.x.abs() > 2000.0 || px.y.abs() > 2000.0 {
                continue;
            }
            if !(0.0..IMAGE_PX).contains(&px.x) || !(0.0..IMAGE_PX).contains(&px.y) {
                continue;
            }
            obs.push(Observation { camera: 0, point: j, sensor: s as u32, pixel: [px.x, px.y], sigma_px: 0.5 });
            seen = true;
        }
        assert!(seen, "landmark {j} is in no image");
        let m = r_s_map.inverse() * (x - t_true);
        obs.push(Observation {
            camera: 1,
            point: j,
            sensor: bundle::network::PLAN_SENSOR,
            pixel: [m.x, m.y],
            sigma_px: 5.0,
        });
    }
    // Start: rover heading 2° off, map translation at zero, landmarks at their map position
    // (un-translated) on the ground.
    let rover_start: Pose<Site, Rover> = Pose::from_isometry(Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -1.5),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.7 + 2f64.to_radians()),
    ));
    let map_start: Pose<Site, Rover> =
        Pose::from_isometry(Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from(r_s_map)));
    let points: Vec<Vector3<f64>> = landmarks_s.iter().map(|x| r_s_map * (r_s_map.inverse() * x + offset_en)).collect();
    let mut p = network_problem(cams, &[rover_start, map_start], points, obs).unwrap();
    // Rover: position known to 1 mm, tilt to 1 mrad, heading to 1 rad (loose). Map: rotation and
    // the (unobserved) vertical fixed, horizontal translation with a 500 m prior.
    let rc = Matrix6::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[1e-6, 1e-6, 1.0, 1e-6, 1e-6, 1e-6]));
    p.camera_priors.push(pose_prior(0, &rover_start, &rc).unwrap());
    let mc = Matrix6::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[1.0, 1.0, 1.0, 2.5e5, 2.5e5, 1.0]));
    p.camera_priors.push(pose_prior(1, &map_start, &mc).unwrap());
    p.param_fixed = vec![[false; 6], [true, true, true, false, false, true]];
    // Landmark heights are only seen by the rays: loose vertical control is not needed.
    let sol = solve(&p, &tight()).unwrap();
    let heading = |v: &SVector<f64, 6>| {
        let r = UnitQuaternion::from_scaled_axis(Vector3::new(v[0], v[1], v[2]));
        let x = r * Vector3::x();
        x.y.atan2(x.x)
    };
    let dh = (heading(&sol.cameras[0]) - 0.7).abs();
    // Tolerance: exact pixels and map coordinates: the heading to 1e-6 rad (the 2° start is
    // undone); the map translation to 5 cm (its 500 m prior, centred 300 m off, pulls by about
    // σ_map² / (n σ_prior²) · 300 m = 25 / (4 · 2.5e5) · 300 ≈ 1 cm).
    assert!(dh < 1e-6, "heading error {dh} rad");
    let dt = (sol.cameras[1].fixed_rows::<3>(3) - t_true).xy().norm();
    assert!(dt < 0.05, "map translation error {dt} m: {:?}", sol.cameras[1]);
    // The heading's σ, at σ 5 m on the map at 1.5–3 km, is of the order 5 m / 2.5 km = 2 mrad per
    // landmark: the marginal must be far below the 1-rad prior and above the pixel-only bound.
    let cv = covariance(&p, &sol, &[], &tight()).unwrap();
    let sh = cv.cameras[0][(2, 2)].sqrt();
    assert!((2e-4..4e-3).contains(&sh), "heading sigma {sh} rad");
}

/// A block parked where another stands (a drive of 0 m) and points seen only by the left camera
/// of each: their two rays coincide and nothing fixes their depth. The covariance leaves them out
/// (counted) and is then that of the network without them, instead of failing on a singular point
/// block.
#[test]
fn points_on_coincident_rays_are_left_out_of_the_covariance() {
    let mut net = network(11, &two_sites(), 4, 60);
    let (twin, parked) = (1, net.truth_poses.len());
    net.truth_poses.push(net.truth_poses[twin]);
    net.site_of.push(net.site_of[twin]);
    // The parked block sees what its twin sees.
    let seen: Vec<Observation> = net.observations.iter().filter(|o| o.camera == twin).copied().collect();
    net.observations.extend(seen.iter().map(|o| Observation { camera: parked, ..*o }));
    let base = net.observations.len();
    // Points 6 m ahead of the twin, seen by the left camera of it and of the parked block only.
    let pose = net.truth_poses[twin];
    for (k, (dy, dz)) in [(-1.0, 0.3), (0.0, 0.5), (1.2, 0.4)].into_iter().enumerate() {
        let x = pose.transform_point(&Vector3::new(6.0, dy, dz).into()).coords;
        let j = net.truth_points.len();
        net.truth_points.push(x);
        let px = net.sensors[0].project(&Vector3::new(6.0, dy, dz)).unwrap();
        for (c, e) in [(twin, 0.3), (parked, -0.2)] {
            let pixel = [px.x + e * SIGMA_PX, px.y - e * SIGMA_PX * (k as f64)];
            net.observations.push(Observation { camera: c, point: j, sensor: 0, pixel, sigma_px: SIGMA_PX });
        }
    }
    let mut p = perturbed(&net, 11);
    p.camera_fixed[0] = true;
    let mut sol = solve(&p, &tight()).unwrap();
    // Exactly coincident, as two images taken from one place are.
    sol.cameras[parked] = sol.cameras[twin];
    let cv = covariance(&p, &sol, &[], &tight()).unwrap();
    assert!(cv.points_left_out >= 3, "left out {}", cv.points_left_out);
    // The same network without those points.
    let mut q = p.clone();
    q.observations.truncate(base);
    let mut s2 = sol.clone();
    s2.active.truncate(base);
    let cv2 = covariance(&q, &s2, &[], &tight()).unwrap();
    for c in 0..p.cameras.len() {
        let (a, b) = (cv.cameras[c], cv2.cameras[c]);
        let scale = b.norm().max(1e-12);
        assert!((a - b).norm() <= 1e-6 * scale, "camera {c}: {a} against {b}");
    }
    assert!(cv.cameras[parked].diagonal().iter().all(|v| v.is_finite() && *v > 0.0));
}
