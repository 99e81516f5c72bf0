//! The DTM of one site of a simulated traverse, scored against the simulator's truth terrain.
//!
//! Renders a Navcam panorama (one or two tiers) at the landing site of a scenario through the true
//! camera models (which isolates mapping's own error), builds the multi-resolution DTM, scores it by
//! range band, and writes the products. Usage:
//!
//! ```text
//! cargo run --release -p mapping --example site_dtm -- [--scenario quick] [--size 256]
//!     [--azimuths 10] [--tiers -25,-45] [--out target/site-dtm]
//! ```
#![allow(clippy::print_stdout, clippy::print_stderr, clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::time::Instant;

use camera::mer::{Eye, MastHead, MerCamera};
use camera::{CameraModel, ImageSize};
use mapping::dtm::score_dtm;
use mapping::mosaic::MosaicConfig;
use mapping::ortho::register_patch;
use mapping::report::MappingReport;
use mapping::site::{SiteConfig, map_site, write_site};
use mapping::stereo::StereoPair;
use mapping::writers::Raster;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Ground;
use sim::render::{Exposure, Illumination, RenderSettings, expose, render};
use sim::scenario::{Scenario, derive_seed, seeds};
use sim::scene_cache::CachedScene;
use sim::world::World;

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter().position(|a| a == name).and_then(|k| args.get(k + 1).cloned())
}

fn main() -> anyhow::Result<()> {
    let scenario = arg("--scenario").unwrap_or_else(|| "quick".into());
    let size: usize = arg("--size").map_or(256, |s| s.parse().unwrap());
    let azimuths: usize = arg("--azimuths").map_or(10, |s| s.parse().unwrap());
    let tiers: Vec<f64> =
        arg("--tiers").map_or(vec![-25.0, -45.0], |s| s.split(',').map(|t| t.parse().unwrap()).collect());
    let out = PathBuf::from(arg("--out").unwrap_or_else(|| "target/site-dtm".into()));
    std::fs::create_dir_all(&out)?;

    let s = Scenario::load(&scenario)?;
    let t0 = Instant::now();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD))?;
    let scene = CachedScene::new(&world, 0.0, 0.0);
    let world_s = t0.elapsed().as_secs_f64();
    let navcam = MerCamera::Navcam.spec()?.resized(size, size)?;
    let mast = MastHead::mer()?;
    let t_s_rover =
        Isometry3::from_parts(Translation3::new(0.0, 0.0, -world.elevation_m(0.0, 0.0)), UnitQuaternion::identity());
    let (el, az) = (50f64.to_radians(), 120f64.to_radians());
    let light = Illumination::mars(Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin()), 1.45, 0.6);
    let settings = RenderSettings {
        rays_per_pixel_side: 2,
        max_range_m: 500.0,
        shadow_range_m: 50.0,
        adaptive_contrast: Some(0.1),
        adaptive_edges: true,
        prefilter: true,
    };
    let exposure = Exposure::mer(1.5, 20.0);
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let bounds = ImageSize::new(size, size);
    let t1 = Instant::now();
    let mut pairs = Vec::new();
    for &tier in &tiers {
        for k in 0..azimuths {
            let a = (360.0 * k as f64 / azimuths as f64).to_radians();
            let model = |eye| -> anyhow::Result<CameraModel> {
                Ok(mast.model_for(&navcam, eye, a, tier.to_radians())?.transformed(&t_s_rover))
            };
            let (lm, rm) = (model(Eye::Left)?, model(Eye::Right)?);
            let li = expose(&render(&scene, &lm, bounds, &light, &settings), &exposure, &mut rng);
            let ri = expose(&render(&scene, &rm, bounds, &light, &settings), &exposure, &mut rng);
            pairs.push(StereoPair {
                name: format!("navcam az {:.0} el {tier:.0}", a.to_degrees()),
                left: Some(li),
                right: Some(ri),
                left_model: lm,
                right_model: rm,
                rectified: false,
            });
        }
    }
    let render_s = t1.elapsed().as_secs_f64();

    let centre = (t_s_rover.translation.x, t_s_rover.translation.y);
    let pivot = t_s_rover * nalgebra::Point3::from(Vector3::from(mast.pivot_rover_m));
    let pixel_rad = 1.0 / navcam.focal_px();
    let config = SiteConfig {
        mosaic: Some(MosaicConfig {
            pixel_rad,
            el_max_rad: (tiers.iter().copied().fold(f64::MIN, f64::max) + 22.0).to_radians(),
            el_min_rad: (tiers.iter().copied().fold(f64::MAX, f64::min) - 22.0).to_radians(),
            ..MosaicConfig::default()
        }),
        ..SiteConfig::default()
    };
    let maps = map_site(&pairs, centre, &pivot.coords, "S frame (site 0)", &config)?;
    let st = maps.stats;
    let score = score_dtm(&maps.dtm, 1.0, |n, e| world.elevation_m(n, e));
    println!(
        "scenario {scenario}, {size}² Navcam, {} pairs, {} points; world {world_s:.1} s, render {render_s:.1} s, \
         match+triangulate {:.1} s, TIN+grids {:.1} s (DTM build {:.1} s), ortho {:.1} s, mosaic {:.1} s",
        st.pairs,
        st.points,
        st.match_s,
        st.grid_s,
        st.match_s + st.grid_s,
        st.ortho_s,
        st.mosaic_s
    );
    println!("| band | RMSE m | cells with data | coverage |");
    println!("|---|---|---|---|");
    for b in &score.bands {
        println!(
            "| {}–{} m | {:.4} | {} | {:.1} % |",
            b.from_m,
            b.to_m,
            b.rmse_m,
            b.cells,
            100.0 * b.cells as f64 / b.cells_total.max(1) as f64
        );
    }
    println!("all: RMSE {:.4} m, coverage {:.1} %", score.rmse_m, 100.0 * score.coverage);
    // The orthophoto against the simulator's own orthoimage of the same ground and light.
    let ortho_offset = ortho_offset_m(&world, &scene, &light, &maps.ortho);
    let seam = maps.mosaic.as_ref().and_then(|m| m.seam_rms_px());
    if let Some(m) = &maps.mosaic {
        for s in &m.seams {
            println!(
                "seam {:?}: overlap {} px, shift ({:.3}, {:.3}) px",
                s.views, s.overlap_px, s.shift_px.0, s.shift_px.1
            );
        }
    }
    let mut report =
        MappingReport { sites: 1, ortho_offset_m: ortho_offset, mosaic_seam_px: seam, ..MappingReport::default() }
            .with_dtm_score(&score);
    report.dtm_build_s = Some(st.match_s + st.grid_s);
    println!("{}", serde_json::to_string(&report)?);
    write_site(&maps, &out)?;
    Ok(())
}

/// Median offset, metres, of the orthophoto against the simulator's orthoimage at the rocks seen
/// within 5 m (patches of 0.5 m round each rock registered by NCC), `None` without any.
fn ortho_offset_m(world: &World, scene: &CachedScene<'_>, light: &Illumination, ortho: &Raster) -> Option<f64> {
    let g = &ortho.grid;
    let extent = g.cols as f64 * g.cell_m;
    let truth = sim::orbital::render_orthoimage(world, scene, extent, g.cell_m, light);
    // The truth image's first pixel centre must be the ortho's first cell centre.
    let (n0, e0) = g.cell_centre(0, 0);
    if (truth.true_north_first_m - n0).abs() > 1e-6
        || (truth.true_east_first_m - e0).abs() > 1e-6
        || truth.image.width() != g.cols
    {
        eprintln!("ortho grid and truth grid differ; no offset measured");
        return None;
    }
    let mut offsets = Vec::new();
    for rock in world.rocks().iter().filter(|r| r.diameter_m > 0.15) {
        let (n, e) = (rock.center.x, rock.center.y);
        if n.hypot(e) > 5.0 || n.hypot(e) < 1.5 {
            continue;
        }
        let Some((c, r)) = g.cell_of(n, e) else { continue };
        let half = (0.5 / g.cell_m).round() as usize;
        if let Some((dx, dy, ncc)) = register_patch(&truth.image, ortho, c, r, half, 5)
            && ncc > 0.6
        {
            offsets.push(dx.hypot(dy) * g.cell_m);
        }
    }
    println!("ortho: {} rocks registered", offsets.len());
    if offsets.is_empty() {
        return None;
    }
    offsets.sort_by(f64::total_cmp);
    Some(offsets[offsets.len() / 2])
}
