//! VO steps on front-Hazcam pairs rendered by the simulator along a short drive, scored against
//! the true motion.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stderr, missing_docs)]

use camera::mer::{Eye, MerCamera};
use camera::{CameraModel, GrayImage, ImageSize};
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::render::{Exposure, Illumination, RenderSettings, expose, render};
use sim::scene_cache::CachedScene;
use sim::world::{World, WorldConfig};
use vo_stereo::{MotionPrior, StereoPair, VoConfig, VoError, vo_step};

const SIZE: usize = 256;

/// The rover standing on the terrain at (n, e) with heading ψ: level with the ground's slope over
/// the wheelbase (pitch and roll from the terrain 0.6 m fore/aft and 0.5 m left/right).
fn rover_pose(world: &World, n: f64, e: f64, psi: f64) -> Isometry3<f64> {
    let h = |n: f64, e: f64| world.terrain_elevation_m(n, e);
    let (s, c) = psi.sin_cos();
    let (fx, fy) = (c, s);
    let (rx, ry) = (-s, c);
    let pitch = ((h(n + 0.6 * fx, e + 0.6 * fy) - h(n - 0.6 * fx, e - 0.6 * fy)) / 1.2).atan();
    let roll = ((h(n - 0.5 * rx, e - 0.5 * ry) - h(n + 0.5 * rx, e + 0.5 * ry)) / 1.0).atan();
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
        * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), pitch)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), roll);
    Isometry3::from_parts(Translation3::new(n, e, -h(n, e)), q)
}

struct Frame {
    left: GrayImage,
    right: GrayImage,
}

fn render_pair(world: &World, pose: &Isometry3<f64>, models: &[CameraModel; 2], seed: u64) -> Frame {
    let scene = CachedScene::new(world, pose.translation.vector.x, pose.translation.vector.y);
    // Sun 50° up in the south-east.
    let (az, el) = (135f64.to_radians(), 50f64.to_radians());
    let sun = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
    let light = Illumination::mars(sun, 1.5, 0.6);
    let settings = RenderSettings {
        rays_per_pixel_side: 1,
        max_range_m: 300.0,
        shadow_range_m: 30.0,
        adaptive_contrast: None,
        adaptive_edges: false,
        prefilter: true,
    };
    let exposure = Exposure::mer(1.5, 20.0);
    let mut out = Vec::new();
    for (k, m) in models.iter().enumerate() {
        let radiance = render(&scene, &m.transformed(pose), ImageSize::new(SIZE, SIZE), &light, &settings);
        let mut rng = ChaCha8Rng::seed_from_u64(seed * 2 + k as u64);
        out.push(expose(&radiance, &exposure, &mut rng));
    }
    let right = out.pop().unwrap();
    let left = out.pop().unwrap();
    Frame { left, right }
}

fn small_world(texture: f64, sand: f64, seed: u64) -> World {
    let mut cfg = WorldConfig { extent_north_m: 120.0, extent_east_m: 120.0, ..WorldConfig::default() };
    cfg.surface.texture_contrast = texture;
    cfg.surface.sand_texture_contrast = texture;
    cfg.sand.area_fraction = sand;
    cfg.hills.count = 0;
    World::generate(&cfg, seed).unwrap()
}

/// The odometry prior: the true motion with 10 % more distance, 2° of heading error, and a
/// covariance of 10 % of the distance (plus 1 cm) and 3° per axis.
fn prior_from(truth: &Isometry3<f64>) -> MotionPrior {
    let d = truth.translation.vector.norm();
    let t = truth.translation.vector * 1.1;
    let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2f64.to_radians()) * truth.rotation;
    let sr = 3f64.to_radians();
    let st = 0.1 * d + 0.01;
    let covariance =
        Matrix6::from_diagonal(&nalgebra::Vector6::new(sr * sr, sr * sr, sr * sr, st * st, st * st, st * st));
    MotionPrior { t_prev_next: Isometry3::from_parts(Translation3::from(t), q), covariance }
}

fn models() -> [CameraModel; 2] {
    let spec = MerCamera::FrontHazcam.spec().unwrap().resized(SIZE, SIZE).unwrap();
    [spec.body_model(Eye::Left).unwrap(), spec.body_model(Eye::Right).unwrap()]
}

/// Three steps of a drive on Gusev-like ground: 0.6 m forward on a gentle arc (4° per step). Each
/// step gives a motion within 4σ of its covariance per axis and within 3 cm and 0.5° of truth (at
/// 256² the Hazcam pixel is 8 mrad: a point 2 m away is located to ~5 cm in range; some 100 points
/// bring the motion to ~1 cm).
#[test]
fn steps_along_a_rendered_drive_match_the_true_motion() {
    let world = small_world(0.15, 0.0, 21);
    let models = models();
    let mut poses = Vec::new();
    let (mut n, mut e, mut psi) = (5.0, 3.0, 0.4_f64);
    for _ in 0..4 {
        poses.push(rover_pose(&world, n, e, psi));
        n += 0.6 * psi.cos();
        e += 0.6 * psi.sin();
        psi += 4f64.to_radians();
    }
    let frames: Vec<Frame> = poses.iter().enumerate().map(|(k, p)| render_pair(&world, p, &models, k as u64)).collect();
    let cfg = VoConfig::for_image_size(SIZE);
    for k in 0..3 {
        let truth = poses[k].inverse() * poses[k + 1];
        let prev = StereoPair {
            left: &frames[k].left,
            right: &frames[k].right,
            left_model: &models[0],
            right_model: &models[1],
        };
        let next = StereoPair {
            left: &frames[k + 1].left,
            right: &frames[k + 1].right,
            left_model: &models[0],
            right_model: &models[1],
        };
        let step = vo_step(&prev, &next, &prior_from(&truth), &cfg).unwrap();
        let m = &step.motion;
        let dt = m.t_prev_next.translation.vector - truth.translation.vector;
        let dr = (m.t_prev_next.rotation * truth.rotation.inverse()).scaled_axis();
        eprintln!(
            "step {k}: {} features, {} stereo, {} tracked, {} inliers, χ²/dof {:.2}; error {:.1} {:.1} {:.1} cm, {:.3}°; σ {:.1} cm",
            step.features,
            step.stereo_points,
            step.tracked,
            m.inliers,
            m.chi2_per_dof,
            dt.x * 100.0,
            dt.y * 100.0,
            dt.z * 100.0,
            dr.norm().to_degrees(),
            m.covariance[(3, 3)].sqrt() * 100.0
        );
        assert!(dt.norm() < 0.03, "step {k}: translation error {dt:?}");
        assert!(dr.norm() < 0.5f64.to_radians(), "step {k}: rotation error {dr:?}");
        for a in 0..3 {
            assert!(dr[a].abs() < 4.0 * m.covariance[(a, a)].sqrt(), "step {k}: rotation {a} beyond 4σ");
            assert!(dt[a].abs() < 4.0 * m.covariance[(a + 3, a + 3)].sqrt(), "step {k}: translation {a} beyond 4σ");
        }
    }
}

/// Texture-poor sand (Meridiani-like, 0.5 % albedo contrast): a step either fails by name or
/// gives a motion within 4σ of its covariance — never a wrong motion with a small covariance.
#[test]
fn texture_poor_sand_fails_safely_or_succeeds_within_its_covariance() {
    let world = small_world(0.005, 1.0, 5);
    let models = models();
    let a = rover_pose(&world, 4.0, 4.0, 0.3);
    let b = rover_pose(&world, 4.0 + 0.7 * 0.3f64.cos(), 4.0 + 0.7 * 0.3f64.sin(), 0.3);
    let fa = render_pair(&world, &a, &models, 1);
    let fb = render_pair(&world, &b, &models, 2);
    let truth = a.inverse() * b;
    let prev = StereoPair { left: &fa.left, right: &fa.right, left_model: &models[0], right_model: &models[1] };
    let next = StereoPair { left: &fb.left, right: &fb.right, left_model: &models[0], right_model: &models[1] };
    match vo_step(&prev, &next, &prior_from(&truth), &VoConfig::for_image_size(SIZE)) {
        Ok(step) => {
            let m = &step.motion;
            let dt = m.t_prev_next.translation.vector - truth.translation.vector;
            let dr = (m.t_prev_next.rotation * truth.rotation.inverse()).scaled_axis();
            eprintln!("sand: succeeded with {} inliers, error {dt:?}, {dr:?}", m.inliers);
            for k in 0..3 {
                assert!(dr[k].abs() < 4.0 * m.covariance[(k, k)].sqrt());
                assert!(dt[k].abs() < 4.0 * m.covariance[(k + 3, k + 3)].sqrt());
            }
        }
        Err(e) => {
            eprintln!("sand: failed safely: {e}");
            assert!(matches!(
                e,
                VoError::TooFewFeatures { .. }
                    | VoError::TooFewInliers { .. }
                    | VoError::PoorGeometry { .. }
                    | VoError::InconsistentWithOdometry { .. }
            ));
        }
    }
}
