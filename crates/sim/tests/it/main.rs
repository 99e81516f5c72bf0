//! Integration tests of the simulator: scenario errors, determinism, the rendered geometry against
//! the camera model, and the dataset it writes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use camera::mer::{Eye, MastHead, MerCamera};
use camera::{CameraModel, ImageSize};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sim::render::{Illumination, RayScene, RenderSettings, SurfaceHit, render};
use sim::scenario::{Scenario, ScenarioError, derive_seed, seeds};
use sim::scene_cache::CachedScene;
use sim::world::World;
use sim::{Ground, simulate};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roverloc-sim-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The quick scenario cut down to seconds: tiny images, a quarter panorama, one short leg.
fn tiny() -> Scenario {
    let mut s = Scenario::load("quick").unwrap();
    s.scene.imaging.image_size_px = 48;
    s.scene.imaging.navcam_panorama.azimuth_span_deg = 60.0;
    s.scene.imaging.hazcam_spacing_m = Some(3.0);
    s.scene.traverse.truncate(1);
    s.scene.traverse[0].legs.truncate(1);
    s.scene.traverse[0].legs[0].commands = vec![
        sim::rover::DriveCommand::SunSighting,
        sim::rover::DriveCommand::GoTo { north_m: 4.0, east_m: 3.0 },
        sim::rover::DriveCommand::AutoNav { north_m: 8.0, east_m: 5.0 },
    ];
    s.scene.orbital.extent_m = 40.0;
    s.scene.orbital.gsd_m = 0.5;
    s.scene.orbital.context_gsd_extent_m = Some([50.0, 7000.0]);
    s.scene.imaging.landing_extra_tiers_deg.clear();
    // VO pairs every 2 m along the leg (quick's first leg asks for VO), at 48² too.
    s.scene.imaging.visual_odometry = Some(sim::scenario::VoImagingConfig {
        spacing_m: 2.0,
        min_tilt_deg: None,
        in_sand: false,
        image_size_px: None,
        max_turn_deg: None,
    });
    s.validate("tiny").unwrap();
    s
}

fn files(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn the_same_seed_gives_the_same_bytes_and_another_seed_another_site() {
    let dir = temp_dir("determinism");
    let s = tiny();
    let a = dir.join("a");
    let b = dir.join("b");
    let c = dir.join("c");
    let summary = simulate(&s, &a, &mut |_| {}).unwrap();
    simulate(&s, &b, &mut |_| {}).unwrap();
    simulate(&s.clone().with_seed(s.seed + 1), &c, &mut |_| {}).unwrap();
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    assert!(fa.len() > 10, "{} files", fa.len());
    assert_eq!(fa.len(), fb.len());
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs of the same seed");
    }
    let differing = fa.iter().zip(&fc).filter(|((_, x), (_, y))| x != y).count();
    assert!(differing > fa.len() / 2, "only {differing} of {} files changed with the seed", fa.len());
    // The dataset validates and carries what was planned.
    let ds = dataset::Dataset::load(&a).unwrap();
    assert_eq!(ds.manifest.images.len(), summary.images_per_camera.values().sum::<usize>());
    assert_eq!(ds.manifest.sites.len(), 2);
    assert!(!ds.imu.is_empty() && !ds.encoders.is_empty());
    let truth = ds.load_truth().unwrap().unwrap();
    assert_eq!(truth.image_poses.len(), ds.manifest.images.len());
    check_vo_imaging_and_range_truth(&s, &ds, &truth);
    check_calibration_error_and_datum(&ds, &truth);
    // The rover arrived near its AutoNav goal: within the goal tolerance plus 5 % of the path for
    // slip and odometry error, with no drive halted.
    let summary = truth.summary.unwrap();
    let end = summary.sites[1].t_s_site.position_m;
    let tolerance = sim::rover::AutoNavConfig::default().goal_tolerance_m + 0.05 * summary.sites[1].distance_m;
    assert!((end[0] - 8.0).hypot(end[1] - 5.0) < tolerance, "{end:?}");
    assert!(summary.halts.is_empty(), "{:?}", summary.halts);
    std::fs::remove_dir_all(dir).unwrap();
}

/// VO pairs lie `spacing` apart along the VO leg (within a sample's travel), the true camera
/// models are those of the true pose, and the true range images put every ground pixel on the
/// terrain: the point `origin + range · direction` of the true model's ray lies within 1 cm of the
/// ground's height for at least 95 % of the pixels that see ground (rock faces and sub-pixel edges
/// are the rest).
fn check_vo_imaging_and_range_truth(s: &Scenario, ds: &dataset::Dataset, truth: &dataset::Truth) {
    let spacing = s.scene.imaging.visual_odometry.as_ref().unwrap().spacing_m;
    let vo: Vec<_> = ds
        .manifest
        .images
        .iter()
        .filter(|i| i.camera == "front_hazcam_left" && i.purpose == dataset::manifest::ImagePurpose::VisualOdometry)
        .collect();
    assert!(vo.len() >= 3, "{} VO pairs", vo.len());
    let pose = |id: &str| truth.image_poses.iter().find(|p| p.image == id).unwrap().t_s_rover.to_isometry();
    for w in vo.windows(2) {
        let d = (pose(&w[1].id).translation.vector - pose(&w[0].id).translation.vector).norm();
        assert!(d > 0.7 * spacing && d < spacing + 0.1, "{} → {}: {d} m", w[0].id, w[1].id);
    }
    assert_eq!(truth.camera_models.len(), ds.manifest.images.len());
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    let (mut ground, mut on) = (0usize, 0usize);
    for img in &vo {
        let m = truth.camera_model(&img.id).unwrap();
        let expected = m.model_rover.transformed(&pose(&img.id));
        assert!((expected.centre() - m.model_s.centre()).norm() < 1e-9);
        let range = truth.range_image(&img.id).unwrap().unwrap();
        for j in (0..range.height).step_by(3) {
            for i in (0..range.width).step_by(3) {
                let Some(r) = range.at(i as f64, j as f64) else { continue };
                let ray = m.model_s.unproject(&nalgebra::Point2::new(i as f64, j as f64)).unwrap();
                let p = ray.at(r);
                ground += 1;
                on += usize::from((-p.z - world.elevation_m(p.x, p.y)).abs() < 0.01);
            }
        }
    }
    assert!(ground > 100 && on as f64 > 0.95 * ground as f64, "{on} of {ground} range pixels on the ground");
}

/// The recorded Hazcam models (body-fixed, no pointing error) differ from the true ones by one
/// calibration error per camera: the same pixel offset in every image of a camera, another in its
/// partner; and the rover starts on the ground under the S origin (the lander rests on the surface).
fn check_calibration_error_and_datum(ds: &dataset::Dataset, truth: &dataset::Truth) {
    let site0 = truth.summary.as_ref().unwrap().sites.iter().find(|s| s.id == 0).unwrap();
    let z = site0.t_s_site.position_m[2];
    assert!(z.abs() < 0.05, "the rover starts {z} m below the S origin");
    let p = Vector3::new(3.0, 0.4, 0.5);
    let offset = |camera: &str| -> Vec<nalgebra::Vector2<f64>> {
        ds.manifest
            .images
            .iter()
            .filter(|i| i.camera == camera)
            .map(|i| {
                let t = truth.camera_model(&i.id).unwrap().model_rover;
                i.model_rover.project(&p).unwrap().coords - t.project(&p).unwrap().coords
            })
            .collect()
    };
    let (left, right) = (offset("front_hazcam_left"), offset("front_hazcam_right"));
    assert!(left.len() >= 2 && right.len() == left.len());
    for d in left.iter().chain(&right) {
        // 48² images: the stated 1-σ errors are hundredths of a pixel here; 0.5 px is far out.
        assert!(d.norm() > 1e-7 && d.norm() < 0.5, "calibration offset {d}");
    }
    assert!(left.iter().all(|d| (d - left[0]).norm() < 1e-9), "one draw per camera: {left:?}");
    assert!(right.iter().all(|d| (d - right[0]).norm() < 1e-9), "one draw per camera: {right:?}");
    assert!((left[0] - right[0]).norm() > 1e-9, "each eye has its own error");
}

#[test]
fn bad_scenario_files_name_the_field() {
    let quick = sim::scenario::BUILT_IN[0].1;
    let cases = [
        (quick.replace("seed: 20040104,", ""), "seed"),
        (quick.replace("image_size_px: 256", "image_size_pix: 256"), "image_size_pix"),
        (quick.replace("image_size_px: 256", "image_size_px: 8"), "scene.imaging.image_size_px"),
        (quick.replace("world: (),", "world: (rocks: (k_fraction: 0.9)),"), "rocks.k_fraction"),
        (quick.replace("overlap_fraction: 0.12", "overlap_fraction: 0.01"), "overlap_fraction"),
        (quick.replace("\"2004-01-04T04:35:00Z\"", "\"2004-02-30T04:35:00Z\""), "landing_utc"),
        (quick.replace("read_noise_dn: 1.5", "read_noise_dn: -1.0"), "noise.camera.read_noise_dn"),
    ];
    for (text, field) in cases {
        let e = Scenario::from_ron_str(&text, "bad.ron").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(field) && msg.contains("bad.ron"), "expected {field:?} in {msg:?}");
    }
    assert!(matches!(Scenario::load("no-such-scenario"), Err(ScenarioError::Unknown { .. })));
    for (name, _) in sim::scenario::BUILT_IN {
        Scenario::load(name).unwrap();
    }
}

/// `gusev-1km-telemetry.ron` is gusev-1km with small images: apart from its name, image sizes and
/// orbital GSD it must be the same scenario, so that its telemetry figures stay gusev-1km's.
#[test]
fn the_telemetry_fixture_is_gusev_1km_with_small_images() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/scenarios/gusev-1km-telemetry.ron");
    let mut t = Scenario::load(path).unwrap();
    let g = Scenario::load("gusev-1km").unwrap();
    assert_eq!(t.name, "gusev-1km-telemetry");
    assert!(t.scene.imaging.image_size_px < g.scene.imaging.image_size_px);
    t.name.clone_from(&g.name);
    t.scene.imaging.image_size_px = g.scene.imaging.image_size_px;
    if let (Some(tv), Some(gv)) = (t.scene.imaging.visual_odometry.as_mut(), g.scene.imaging.visual_odometry.as_ref()) {
        tv.image_size_px = gv.image_size_px;
    }
    t.scene.orbital.gsd_m = g.scene.orbital.gsd_m;
    assert_eq!(t, g);
}

/// The cached scene with a bright disc painted round one point.
struct Marked<'a> {
    inner: &'a CachedScene<'a>,
    at: Vector3<f64>,
    radius_m: f64,
}

impl Marked<'_> {
    fn mark(&self, hit: Option<SurfaceHit>) -> Option<SurfaceHit> {
        hit.map(|mut h| {
            if (h.point - self.at).norm() < self.radius_m {
                h.albedo = 1.0;
            }
            h
        })
    }
}

impl RayScene for Marked<'_> {
    fn cast_ray(&self, o: &Vector3<f64>, d: &Vector3<f64>, max: f64) -> Option<SurfaceHit> {
        self.mark(self.inner.cast_ray(o, d, max))
    }
    fn cast_ray_seen(&self, o: &Vector3<f64>, d: &Vector3<f64>, max: f64, spread: f64) -> Option<SurfaceHit> {
        self.mark(self.inner.cast_ray_seen(o, d, max, spread))
    }
    fn occluded(&self, p: &Vector3<f64>, d: &Vector3<f64>, max: f64) -> bool {
        self.inner.occluded(p, d, max)
    }
}

/// Quick's world with a rover standing on it at the lander, its Navcam at `size`², its mast and a
/// mid-morning light: the scene of the render tests.
struct LanderView {
    world: World,
    navcam: camera::mer::MerCameraSpec,
    mast: MastHead,
    t_s_rover: Isometry3<f64>,
    light: Illumination,
}

fn lander_view(size: usize) -> LanderView {
    let s = Scenario::load("quick").unwrap();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    let navcam = MerCamera::Navcam.spec().unwrap().resized(size, size).unwrap();
    let t_s_rover =
        Isometry3::from_parts(Translation3::new(0.0, 0.0, -world.elevation_m(0.0, 0.0)), UnitQuaternion::identity());
    let light = Illumination::mars(Vector3::new(0.4, 0.2, -0.9).normalize(), 1.45, 0.6);
    LanderView { world, navcam, mast: MastHead::mer().unwrap(), t_s_rover, light }
}

#[test]
fn a_point_on_a_rock_appears_where_the_camera_model_projects_it() {
    let size = 256;
    let LanderView { world, navcam, mast, t_s_rover, light } = lander_view(size);
    let scene = CachedScene::new(&world, 0.0, 0.0);
    let settings = RenderSettings {
        rays_per_pixel_side: 3,
        max_range_m: 500.0,
        shadow_range_m: 50.0,
        adaptive_contrast: None,
        adaptive_edges: false,
        prefilter: true,
    };
    let bounds = ImageSize::new(size, size);
    // Points on rocks facing the camera, well inside the image and visible from it. The point
    // is computed from the rock's truth (its ellipsoid and facets): along the direction of the
    // camera from the rock's centre, in the ellipsoid's unit-sphere coordinates, the surface is
    // the sphere or the first facet plane met.
    let mut checked = 0;
    'views: for az_deg in [0.0f64, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0] {
        let model: CameraModel = mast
            .model_for(&navcam, Eye::Left, az_deg.to_radians(), (-30f64).to_radians())
            .unwrap()
            .transformed(&t_s_rover);
        let centre = model.centre();
        for rock in world.rocks().iter().filter(|r| r.diameter_m > 0.15) {
            let to_unit = |v: Vector3<f64>| (rock.r_world_rock.transpose() * v).component_div(&rock.semi_axes_m);
            let Some(u) = to_unit(centre - rock.center).try_normalize(0.0) else { continue };
            let (mut lambda, mut active) = (1.0f64, None);
            for (k, f) in rock.facets.iter().enumerate() {
                let rate = f.normal.dot(&u);
                if rate > 0.0 && f.offset / rate < lambda {
                    (lambda, active) = (f.offset / rate, Some(k));
                }
            }
            let q = u * lambda;
            let point = rock.center + rock.r_world_rock * rock.semi_axes_m.component_mul(&q);
            if -point.z < world.terrain_elevation_m(point.x, point.y) + 0.02 {
                continue; // buried
            }
            // The marker below must lie on that one face (a facet or the smooth envelope): a disc
            // across an edge would be shaded unevenly and bias its centroid. World distance to the
            // other facet planes, and to the envelope (conservatively, by the smallest semi-axis).
            let range_guess = (point - centre).norm();
            let margin = 1.2 * 1.5 * 0.0031 * range_guess;
            let to_plane = |f: &sim::world::Facet| {
                let n_world = rock.r_world_rock * f.normal.component_div(&rock.semi_axes_m);
                (f.offset - f.normal.dot(&q)) / n_world.norm()
            };
            let clear_of_facets =
                rock.facets.iter().enumerate().filter(|(k, _)| Some(*k) != active).all(|(_, f)| to_plane(f) > margin);
            let clear_of_envelope = active.is_none() || (1.0 - q.norm()) * rock.semi_axes_m.min() > margin;
            if !(clear_of_facets && clear_of_envelope) {
                continue;
            }
            let Ok(px) = model.project(&point) else { continue };
            if !(px.x > 20.0
                && px.y > 20.0
                && px.x < size as f64 - 20.0
                && px.y < size as f64 - 20.0
                && bounds.contains(&px))
            {
                continue;
            }
            let to = point - centre;
            let range = to.norm();
            let Some(hit) = scene.cast_ray(&centre, &(to / range), range + 1.0) else { continue };
            if (hit.point - point).norm() > 2e-3 {
                continue; // hidden behind something
            }
            // A disc three pixels across round that point.
            let ifov = 0.0031;
            let radius_m = 1.5 * ifov * range;
            let plain = render(&scene, &model, bounds, &light, &settings);
            let marked = render(&Marked { inner: &scene, at: point, radius_m }, &model, bounds, &light, &settings);
            let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
            for j in 0..size {
                for i in 0..size {
                    let w = f64::from(marked.radiance[j * size + i] - plain.radiance[j * size + i]);
                    if w > 0.0 {
                        sx += w * i as f64;
                        sy += w * j as f64;
                        sw += w;
                    }
                }
            }
            assert!(sw > 0.0, "marker on the rock at {point:?} not seen");
            let (x, y) = (sx / sw, sy / sw);
            // Rays sample each pixel on a 3×3 grid; the disc's image is a few pixels wide, so the
            // centroid of its samples lands within a fraction of a pixel of the projection.
            assert!(
                (x - px.x).abs() < 0.25 && (y - px.y).abs() < 0.25,
                "rock point projects to {px}, seen at ({x:.3}, {y:.3})"
            );
            checked += 1;
            if checked == 3 {
                break 'views;
            }
            continue 'views; // one rock per view
        }
    }
    assert!(checked >= 2, "only {checked} rock points were checked");
}

#[test]
fn a_render_with_its_centre_rays_gives_the_true_range_image() {
    // The range image the simulator writes comes from the render's own centre rays when it casts
    // them (one ray per pixel, or adaptive anti-aliasing's first pass): it must be the range image
    // of exact rays through the pixel centres (`range_image`, no footprint), value for value.
    let size = 64;
    let LanderView { world, navcam, mast, t_s_rover, light } = lander_view(size);
    let scene = CachedScene::new(&world, 0.0, 0.0);
    let model: CameraModel =
        mast.model_for(&navcam, Eye::Left, 0.5, (-10f64).to_radians()).unwrap().transformed(&t_s_rover);
    let bounds = ImageSize::new(size, size);
    let exact = sim::render::range_image(&scene, &model, bounds, 3000.0);
    let one = RenderSettings {
        rays_per_pixel_side: 1,
        max_range_m: 3000.0,
        shadow_range_m: 50.0,
        adaptive_contrast: None,
        adaptive_edges: false,
        prefilter: true,
    };
    let adaptive = RenderSettings { rays_per_pixel_side: 2, adaptive_contrast: Some(0.15), ..one };
    let (mut sky, mut ground) = (0, 0);
    for settings in [one, adaptive] {
        let img = render(&scene, &model, bounds, &light, &settings);
        let range = img.centre_range_image().expect("centre rays were cast");
        assert_eq!(range.range_m.len(), exact.range_m.len());
        for (k, (a, b)) in range.range_m.iter().zip(&exact.range_m).enumerate() {
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "pixel {k}: {a} against {b}");
            sky += usize::from(b.is_nan());
            ground += usize::from(b.is_finite());
        }
    }
    // The view holds both ground and sky (−10° elevation with the horizon in it).
    assert!(sky > 0 && ground > 0, "sky {sky}, ground {ground}");
    // Four rays per pixel everywhere do not include the centre: no range from that render.
    let four = RenderSettings { rays_per_pixel_side: 2, ..one };
    assert!(render(&scene, &model, bounds, &light, &four).centre_range_m.is_none());
}

/// How far `p` lies inside rock `r` (positive inside, negative outside), metres: the largest
/// of the rock's constraints (its ellipsoid and its facets), from the rock's truth, scaled by its
/// smallest semi-axis.
fn depth_in_rock(r: &sim::world::Rock, p: &Vector3<f64>) -> f64 {
    let q = (r.r_world_rock.transpose() * (p - r.center)).component_div(&r.semi_axes_m);
    let worst = r.facets.iter().map(|f| f.normal.dot(&q) - f.offset).fold(q.norm() - 1.0, f64::max);
    -worst * r.semi_axes_m.min()
}

#[test]
fn the_cached_scene_hits_the_exact_surface() {
    let s = Scenario::load("quick").unwrap();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    // A cache built here, and one moved here from 6 m away (keeping its coarse grids).
    for scene in [CachedScene::new(&world, 0.0, 0.0), CachedScene::new(&world, 4.0, -4.5).moved_to(0.0, 0.0)] {
        hits_are_on_the_exact_surface(&world, &scene);
    }
}

fn hits_are_on_the_exact_surface(world: &World, scene: &CachedScene<'_>) {
    let origin = Vector3::new(0.0, 0.0, -world.terrain_elevation_m(0.0, 0.0) - 1.5);
    let (mut hits, mut rock_hits, mut grazing) = (0, 0, 0);
    for k in 0..600 {
        let az = k as f64 * 0.0105;
        let el = -0.05 - (k % 40) as f64 * 0.02;
        let d = Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), -el.sin());
        let Some(h) = scene.cast_ray(&origin, &d, 3000.0) else { continue };
        assert!((origin + d * h.distance_m - h.point).norm() < 1e-9);
        // The rocks the ray passes near, from their truth.
        let near: Vec<&sim::world::Rock> = world
            .rocks()
            .iter()
            .filter(|r| {
                let v = r.center - origin;
                let t = v.dot(&d).clamp(0.0, h.distance_m);
                (origin + d * t - r.center).norm() <= r.semi_axes_m.max() + 1e-6
            })
            .collect();
        // The hit is on the surface: on the bare terrain or on a rock's face (the 3-D shape, not a
        // height field), to its stated resolution along the ray (0.1 mm or 2·10⁻⁵ of the range):
        // the ray crosses the surface within that of the hit.
        let delta = 1e-4 + 2e-5 * h.distance_m;
        let (before, after) = (origin + d * (h.distance_m - delta), origin + d * (h.distance_m + delta));
        let clear = |p: &Vector3<f64>| -p.z - world.terrain_elevation_m(p.x, p.y);
        let on_terrain = clear(&before) > 0.0 && clear(&after) <= 0.0;
        let on_rock = near.iter().any(|r| depth_in_rock(r, &before) < 0.0 && depth_in_rock(r, &after) >= 0.0);
        assert!(on_terrain || on_rock, "hit off every surface: {h:?}");
        rock_hits += usize::from(on_rock && !on_terrain);
        // Nothing between the camera and the hit: every point before it is above the terrain and
        // outside every rock.
        for f in [0.1, 0.25, 0.5, 0.75, 0.9, 0.97, 0.99] {
            let p = origin + d * (h.distance_m * f);
            assert!(-p.z > world.terrain_elevation_m(p.x, p.y) - 1e-4, "ray dips below ground before its hit at {f}");
            assert!(
                near.iter().all(|r| depth_in_rock(r, &p) < 1e-4),
                "ray passes through a rock before its hit at {f}"
            );
        }
        // The same hit as the world's own exact caster (another terrain march, the same rocks),
        // or, where a grazing ray clips a bump the other caster stepped over, the ray between the
        // two hits never deeper inside the surface than 1 mm or a quarter of a Navcam pixel
        // (0.77 mrad) seen from the camera: a miss the image cannot show.
        let exact = world.cast_ray(origin, d, 3000.0).unwrap();
        if (exact.distance_m - h.distance_m).abs() > 1e-3 + 1e-4 * h.distance_m {
            let (t0, t1) = (exact.distance_m.min(h.distance_m), exact.distance_m.max(h.distance_m));
            let deepest = (0..=100)
                .map(|k| {
                    let p = origin + d * (t0 + (t1 - t0) * f64::from(k) / 100.0);
                    let below = world.terrain_elevation_m(p.x, p.y) + p.z;
                    near.iter().map(|r| depth_in_rock(r, &p)).fold(below, f64::max)
                })
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(
                deepest < 1e-3f64.max(0.25 * 0.77e-3 * t0),
                "cached {} m against exact {} m: the ray between them goes {deepest} m inside",
                h.distance_m,
                exact.distance_m
            );
            grazing += 1;
        }
        hits += 1;
    }
    assert!(hits > 550, "{hits}");
    assert!(rock_hits > 10, "only {rock_hits} rays met a rock: the test does not exercise them");
    assert!(grazing < hits / 50, "{grazing} of {hits} hits differ from the exact caster's");
}

#[test]
fn a_pancam_partial_panorama_is_an_option() {
    let dir = temp_dir("pancam");
    let mut s = tiny();
    s.scene.traverse.clear();
    s.scene.imaging.hazcam_spacing_m = None;
    s.scene.imaging.pancam_panorama = Some(sim::scenario::PanoramaConfig {
        elevations_deg: vec![-10.0],
        overlap_fraction: 0.15,
        azimuth_span_deg: 40.0,
    });
    let summary = simulate(&s, &dir.join("ds"), &mut |_| {}).unwrap();
    // 16.3° Pancam frames at 15 % overlap: ceil(40 / (16.3 · 0.85)) = 3 pairs over 40°.
    assert_eq!(summary.images_per_camera.get("pancam_left"), Some(&3), "{:?}", summary.images_per_camera);
    assert_eq!(summary.images_per_camera.get("pancam_right"), Some(&3));
    let ds = dataset::Dataset::load(&dir.join("ds")).unwrap();
    assert!(ds.manifest.cameras.iter().any(|c| c.id == "pancam_left"));
    std::fs::remove_dir_all(dir).unwrap();
}
