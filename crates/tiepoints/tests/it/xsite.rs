//! Cross-site ties on the analytic plane: two places 4.5 m apart looking at each other's ground
//! (opposite directions), the second place's predicted pose off by 0.36 m and 1° of yaw, σ 0.4 m
//! and 1.7°. Every tie is scored against the exact projection of the plane point.

use camera::{CameraModel, GrayImage};
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use tiepoints::{NetworkConfig, NetworkImage, OrientationUncertainty, PlanConfig, TieKind, build_network, plan_pairs};

use crate::analytic::{Texture, camera_at, render, truth};

const SIZE: usize = 192;
const F: f64 = 230.0;

/// True models (S frame = rover frame of P; true poses are the identity), the images, and Q's
/// texture seed (the same world as P's, or another one).
fn scene(q_texture: u64) -> (Vec<CameraModel>, Vec<GrayImage>) {
    let dip = 40f64.to_radians();
    let models = vec![
        camera_at(Vector3::new(0.0, -0.1, -1.5), 0.0, dip, F, SIZE),
        camera_at(Vector3::new(0.0, 0.1, -1.5), 0.0, dip, F, SIZE),
        camera_at(Vector3::new(4.5, 0.1, -1.5), std::f64::consts::PI, dip, F, SIZE),
        camera_at(Vector3::new(4.5, -0.1, -1.5), std::f64::consts::PI, dip, F, SIZE),
    ];
    let tex_p = Texture::new(7, 8.0, 9000, (0.015, 0.08));
    let tex_q = Texture::new(q_texture, 8.0, 9000, (0.015, 0.08));
    let images = models
        .iter()
        .enumerate()
        .map(|(k, m)| render(if k < 2 { &tex_p } else { &tex_q }, m, SIZE, 0.002, 10 + k as u64))
        .collect();
    (models, images)
}

fn inputs<'a>(models: &[CameraModel], images: &'a [GrayImage]) -> Vec<NetworkImage<'a>> {
    let error = Isometry3::from_parts(
        Translation3::new(0.3, -0.2, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1f64.to_radians()),
    );
    (0..4)
        .map(|k| NetworkImage {
            id: format!("{}_{}", if k < 2 { "p" } else { "q" }, if k % 2 == 0 { "l" } else { "r" }),
            image: &images[k],
            model_rover: models[k],
            t_s_rover: if k < 2 { Isometry3::identity() } else { error },
            pose_sigma: if k < 2 {
                OrientationUncertainty { position_sigma_m: 0.01, attitude_sigma_rad: 0.001 }
            } else {
                OrientationUncertainty { position_sigma_m: 0.4, attitude_sigma_rad: 0.03 }
            },
            stereo_partner: Some(k ^ 1),
        })
        .collect()
}

#[test]
fn opposite_views_are_tied_through_one_relative_pose() {
    let (models, images) = scene(7);
    let net_images = inputs(&models, &images);
    let pairs = plan_pairs(&net_images, &PlanConfig::default());
    assert!(pairs.iter().any(|p| p.kind == TieKind::CrossSite), "{pairs:?}");
    let net = build_network(&net_images, &pairs, &NetworkConfig::default()).unwrap();
    let index = |id: &str| net_images.iter().position(|i| i.id == id).unwrap();
    let errors: Vec<f64> = net
        .ties
        .iter()
        .filter(|t| t.kind == TieKind::CrossSite)
        .map(|t| {
            let (a, b) = (index(&t.image_a), index(&t.image_b));
            let q = truth(&models[a], &models[b], &Point2::new(t.pixel_a[0], t.pixel_a[1])).unwrap();
            (q - Point2::new(t.pixel_b[0], t.pixel_b[1])).norm()
        })
        .collect();
    for p in net.pairs.iter().filter(|p| p.kind == TieKind::CrossSite) {
        eprintln!("{}–{}: {} of {}, {:?}", p.image_a, p.image_b, p.matches, p.candidates, p.rejected);
    }
    // Tolerances: ≥ 15 ties across the 180° view change (the search starts 30–40 px off; 25 of 29
    // seeds measured), none farther than 1 px from the exact projection (0.84 measured), RMS ≤
    // 0.4 px (0.30 measured: the plane map is exact, but the patch is rotated by 180° and
    // resampled anisotropically, which LSM's affine model follows only across its template).
    assert!(errors.len() >= 15, "{} cross-site ties: {errors:?}", errors.len());
    let worst = errors.iter().copied().fold(0.0, f64::max);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(worst <= 1.0 && rms <= 0.4, "worst {worst:.3} rms {rms:.3}");
}

#[test]
fn a_place_that_sees_other_ground_is_not_tied() {
    // Q looks at ground of another texture: its correlation peaks agree on no pose.
    let (models, images) = scene(8);
    let net_images = inputs(&models, &images);
    let pairs = plan_pairs(&net_images, &PlanConfig::default());
    let net = build_network(&net_images, &pairs, &NetworkConfig::default()).unwrap();
    let cross: Vec<_> = net.ties.iter().filter(|t| t.kind == TieKind::CrossSite).collect();
    assert!(cross.is_empty(), "{} wrong cross-site ties: {:?}", cross.len(), net.pairs);
    // The stereo pairs are still tied.
    assert!(net.ties.iter().filter(|t| t.kind == TieKind::IntraStereo).count() >= 40);
}
