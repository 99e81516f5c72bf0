//! Renders Navcam views of the `quick` world from the landing point (four azimuths at each of
//! three elevations) and prints the time per image and the mean radiance: a benchmark of the ray
//! caster. With `COMPARE_DIR`, the centre-ray range images are saved there on the first run and
//! compared with the saved ones on later runs (pixels that moved by more than the hit resolution,
//! and the largest move), to check that a change to the caster keeps the geometry.
//!
//! `cargo run --release -p sim --example render_bench [SIZE] [RAYS_PER_PIXEL_SIDE] [COMPARE_DIR]`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use std::path::PathBuf;
use std::time::Instant;

use camera::ImageSize;
use camera::mer::{Eye, MastHead, MerCamera};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use sim::Ground;
use sim::render::{Illumination, RenderSettings, render};
use sim::scenario::{Scenario, derive_seed, seeds};
use sim::scene_cache::CachedScene;
use sim::world::World;

fn compare(path: &PathBuf, range: &[f32]) {
    let Ok(old) = std::fs::read(path) else {
        std::fs::write(path, range.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>()).unwrap();
        return;
    };
    let old: Vec<f32> = old.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    let (mut moved, mut worst) = (0usize, 0.0f32);
    for (a, b) in old.iter().zip(range) {
        if a.is_finite() && b.is_finite() {
            // The caster's resolution: 0.1 mm or 2·10⁻⁵ of the range.
            if (a - b).abs() > 1e-4f32.max(2e-5 * a) {
                moved += 1;
            }
            worst = worst.max((a - b).abs() / a.max(1.0));
        } else if a.is_finite() != b.is_finite() {
            moved += 1;
        }
    }
    println!("  {}: {moved} pixels beyond the hit resolution, largest move {worst:.2e} of the range", path.display());
}

fn main() {
    let mut args = std::env::args().skip(1);
    let size: usize = args.next().map_or(256, |s| s.parse().expect("SIZE"));
    let rays: u32 = args.next().map_or(1, |s| s.parse().expect("RAYS_PER_PIXEL_SIDE"));
    let compare_dir = args.next().map(PathBuf::from);
    let s = Scenario::load("quick").unwrap();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    let mast = MastHead::mer().unwrap();
    let light = Illumination::mars(Vector3::new(0.4, 0.2, -0.9).normalize(), 1.45, 0.6);
    let settings = RenderSettings {
        rays_per_pixel_side: rays,
        max_range_m: 4000.0,
        shadow_range_m: 200.0,
        adaptive_contrast: None,
        adaptive_edges: false,
        prefilter: true,
    };
    let t0 = Instant::now();
    let scene = CachedScene::new(&world, 0.0, 0.0);
    println!("scene cache: {:.2} s", t0.elapsed().as_secs_f64());
    let t_s_rover =
        Isometry3::from_parts(Translation3::new(0.0, 0.0, -world.elevation_m(0.0, 0.0)), UnitQuaternion::identity());
    let spec = MerCamera::Navcam.spec().unwrap().resized(size, size).unwrap();
    for el_deg in [-22.0f64, -45.0, 0.0] {
        let (mut total, mut sum, mut n) = (0.0, 0.0f64, 0usize);
        for az_deg in [0.0f64, 90.0, 180.0, 270.0] {
            let model = mast
                .model_for(&spec, Eye::Left, az_deg.to_radians(), el_deg.to_radians())
                .unwrap()
                .transformed(&t_s_rover);
            let t = Instant::now();
            let img = render(&scene, &model, ImageSize::new(size, size), &light, &settings);
            total += t.elapsed().as_secs_f64();
            sum += img.radiance.iter().map(|&r| f64::from(r)).sum::<f64>();
            n += img.radiance.len();
            if let (Some(dir), Some(range)) = (&compare_dir, &img.centre_range_m) {
                compare(&dir.join(format!("range_{size}_{el_deg}_{az_deg}.f32")), range);
            }
        }
        println!("navcam {el_deg}°: {:.3} s per {size}² image, mean radiance {:.6}", total / 4.0, sum / n as f64);
    }
}
