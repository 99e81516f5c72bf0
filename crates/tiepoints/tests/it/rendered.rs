//! Rendered scenes of the simulator (the `quick` world): three Navcam stereo pairs — from place A,
//! from B 7 m ahead looking back at A across the same ground (opposite direction), and from C
//! 2.5 m behind A looking the same way. The estimator gets the true camera models in the rover
//! frame (the dataset's carry the mast-pointing error; scoring needs the truth) and, for B and C, a
//! predicted pose that is off by 0.29 m and 1.5° with a stated σ of 0.2 m and 1.1°. Every accepted tie is scored by ray-casting the first image's pixel into
//! the world through the true model and projecting into the second through its true model.

use std::sync::OnceLock;

use camera::mer::{Eye, MastHead, MerCamera};
use camera::{CameraModel, GrayImage, ImageSize};
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Ground;
use sim::render::{Exposure, Illumination, RayScene, RenderSettings, expose, render};
use sim::scenario::{Scenario, derive_seed, seeds};
use sim::scene_cache::CachedScene;
use sim::world::World;
use tiepoints::{
    Network, NetworkConfig, NetworkImage, OrientationUncertainty, PlanConfig, TieKind, TruthOfTie, build_network,
    plan_pairs, score_ties,
};

pub const SIZE: usize = 256;

pub struct Scene {
    pub images: Vec<GrayImage>,
    /// True models in the S frame.
    pub truth_s: Vec<CameraModel>,
    pub model_rover: Vec<CameraModel>,
    pub t_s_rover_true: Vec<Isometry3<f64>>,
    /// The world seen from each place (image index / 2).
    pub caches: Vec<CachedScene<'static>>,
}

fn world() -> &'static World {
    static WORLD: OnceLock<World> = OnceLock::new();
    WORLD.get_or_init(|| {
        let s = Scenario::load("quick").unwrap();
        World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap()
    })
}

fn pose(world: &World, north: f64, east: f64, yaw_deg: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(north, east, -world.elevation_m(north, east)),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians()),
    )
}

/// Renders the four images (once per test binary).
pub fn scene() -> &'static Scene {
    static SCENE: OnceLock<Scene> = OnceLock::new();
    SCENE.get_or_init(|| {
        let world = world();
        let navcam = MerCamera::Navcam.spec().unwrap().resized(SIZE, SIZE).unwrap();
        let mast = MastHead::mer().unwrap();
        let light = Illumination::mars(Vector3::new(0.3, 0.5, -0.8).normalize(), 1.45, 0.6);
        let settings = RenderSettings {
            rays_per_pixel_side: 2,
            max_range_m: 300.0,
            shadow_range_m: 30.0,
            adaptive_contrast: None,
            adaptive_edges: false,
            prefilter: true,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let places = [pose(world, 0.0, 0.0, 0.0), pose(world, 7.0, 0.5, 180.0), pose(world, -2.5, 0.4, 5.0)];
        let (mut images, mut truth_s, mut model_rover, mut t_true) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut caches = Vec::new();
        for t_s_rover in places {
            let p = t_s_rover.translation.vector;
            let scene = CachedScene::new(world, p.x, p.y);
            for eye in [Eye::Left, Eye::Right] {
                let m = mast.model_for(&navcam, eye, 0.0, (-28f64).to_radians()).unwrap();
                let m_s = m.transformed(&t_s_rover);
                let radiance = render(&scene, &m_s, ImageSize::new(SIZE, SIZE), &light, &settings);
                images.push(expose(&radiance, &Exposure::mer(1.5, 50.0), &mut rng));
                truth_s.push(m_s);
                model_rover.push(m);
                t_true.push(t_s_rover);
            }
            caches.push(scene);
        }
        Scene { images, truth_s, model_rover, t_s_rover_true: t_true, caches }
    })
}

/// The estimator's inputs: the second place's pose is off by (0.25, −0.15) m and 1.5° of yaw.
pub fn inputs(scene: &Scene) -> Vec<NetworkImage<'_>> {
    let error = Isometry3::from_parts(
        Translation3::new(0.25, -0.15, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.5f64.to_radians()),
    );
    (0..6)
        .map(|i| {
            let second = i >= 2;
            let t = scene.t_s_rover_true[i];
            NetworkImage {
                id: format!("{}_{}", ["a", "b", "c"][i / 2], if i % 2 == 0 { "l" } else { "r" }),
                image: &scene.images[i],
                model_rover: scene.model_rover[i],
                t_s_rover: if second {
                    Isometry3::from_parts(error.translation * t.translation, error.rotation * t.rotation)
                } else {
                    t
                },
                pose_sigma: if second {
                    OrientationUncertainty { position_sigma_m: 0.2, attitude_sigma_rad: 0.02 }
                } else {
                    OrientationUncertainty { position_sigma_m: 0.02, attitude_sigma_rad: 0.002 }
                },
                stereo_partner: Some(i ^ 1),
            }
        })
        .collect()
}

/// The truth of a tie: A's pixel ray-cast into the world through A's true model, projected into
/// B's true model; hidden when B's own ray toward the point meets something 1 cm nearer.
pub fn truth_of(scene: &Scene, ids: &[String], tie: &tiepoints::Tie) -> TruthOfTie {
    let (Some(a), Some(b)) = (ids.iter().position(|i| *i == tie.image_a), ids.iter().position(|i| *i == tie.image_b))
    else {
        return TruthOfTie::Unknown;
    };
    let cache = &scene.caches[a / 2];
    let Ok(ray) = scene.truth_s[a].unproject(&Point2::new(tie.pixel_a[0], tie.pixel_a[1])) else {
        return TruthOfTie::Unknown;
    };
    let Some(hit) = cache.cast_ray(&ray.origin, &ray.direction, 300.0) else { return TruthOfTie::Unknown };
    let cb = scene.truth_s[b].centre();
    let to = hit.point - cb;
    let range = to.norm();
    if let Some(h) = scene.caches[b / 2].cast_ray(&cb, &(to / range), range + 1.0)
        && h.distance_m < range - 0.01
    {
        return TruthOfTie::Hidden;
    }
    match scene.truth_s[b].project(&hit.point) {
        Ok(q) => TruthOfTie::At([q.x, q.y]),
        Err(_) => TruthOfTie::Unknown,
    }
}

pub fn network(scene: &Scene) -> (Network, Vec<String>) {
    let images = inputs(scene);
    let pairs = plan_pairs(&images, &PlanConfig::default());
    let ids = images.iter().map(|i| i.id.clone()).collect();
    (build_network(&images, &pairs, &NetworkConfig::default()).unwrap(), ids)
}

#[test]
fn rendered_intra_stereo_and_cross_site_ties_against_truth() {
    let scene = scene();
    let (net, ids) = network(scene);
    let scores = score_ties(&net.ties, |t| truth_of(scene, &ids, t));
    for p in &net.pairs {
        eprintln!(
            "{} {}–{}: {} candidates, {} matches, {:?}, σ {:?}",
            p.kind.name(),
            p.image_a,
            p.image_b,
            p.candidates,
            p.matches,
            p.rejected,
            p.sigma_px_median
        );
    }
    for (k, s) in &scores {
        eprintln!("{k}: {s:?}");
    }
    // The plan: three intra-stereo pairs and the cross-site pairs between the left images.
    let kinds: Vec<TieKind> = net.pairs.iter().map(|p| p.kind).collect();
    assert_eq!(kinds.iter().filter(|k| **k == TieKind::IntraStereo).count(), 3, "{kinds:?}");
    assert!(kinds.iter().filter(|k| **k == TieKind::CrossSite).count() >= 2, "{kinds:?}");
    let intra = &scores["intra_stereo"];
    // Tolerances: ≥ 225 intra-stereo ties over three pairs (of 300 candidates), ≤ 6 % outliers (4.3 %
    // measured: ties on rock edges, where A's pixel and B's see different surfaces), RMS of the
    // inliers ≤ 0.3 px (0.22 measured).
    assert!(intra.ties >= 225, "{intra:?}");
    assert!(intra.outlier_rate.unwrap() <= 0.06, "{intra:?}");
    assert!(intra.error_px_rms.unwrap() <= 0.3, "{intra:?}");
    // Cross-site, found without help from poses 0.29 m and 1.5° off: A–C (same direction, 2.5 m
    // apart) gives ≥ 10 ties (28 measured) with ≤ 12 % outliers (3 of 28 measured, > 2 px or hidden
    // in C: rock silhouettes, as in the intra-stereo ties, which a relative-pose check cannot see);
    // A–B (opposite directions) gives none in this scene — no consistent pose among its peaks.
    let cross = &scores["cross_site"];
    assert!(cross.ties >= 10, "{cross:?}");
    assert!(cross.outlier_rate.is_some_and(|r| r <= 0.12), "{cross:?}");
    // The network's tracks: every observation's image is known; each track has ≥ 2 observations.
    assert!(net.points > 0 && net.observations.iter().all(|o| ids.contains(&o.image)));
    assert!(net.observations.len() >= 2 * net.points);
    let json = serde_json::to_string(&net.observations).unwrap();
    assert!(json.contains("sigma_px") && json.contains("sample"));
}
