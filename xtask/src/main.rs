//! `cargo xtask`: developer and validation workflows of roverloc.
//!
//! - `cargo xtask validate [--scenario NAME|PATH]…` checks every target that exists and exits
//!   non-zero when one is missed: the reference systems (`mars-frames` against published values:
//!   the Mars24 worked examples, the IAU 2015 pole, UTC→TDB; the exactness of the coordinate
//!   conversions; report in `target/validate/frames/report.json`), then each scenario (default:
//!   `quick`) simulated into `target/validate/NAME/dataset/` and run into
//!   `target/validate/NAME/run/` (`report.json`). Localization targets (1 % of distance) are
//!   listed as pending until a localization stage exists.
#![allow(clippy::print_stdout, clippy::print_stderr)]

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use mars_frames::reference::{ReferenceCheck, reference_checks};
use mars_frames::shape::{Ellipsoid, Planetographic};
use serde::Serialize;

const USAGE: &str = "usage: cargo xtask validate [--scenario NAME|PATH]... | cargo xtask images [--compare]\n\n\
validate   check every target that exists and exit non-zero on a miss: the Mars reference systems,\n\
           then each scenario (default: quick) simulated into target/validate/NAME/dataset and run\n\
           into target/validate/NAME/run (report.json)\n\
images     render a Navcam, a front Hazcam and the orbital image of gusev-1km into docs/images/ and time them\n\
           (--compare: also render every pixel supersampled and report the adaptive anti-aliasing error)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("validate") => validate(&args[1..]),
        Some("images") => images(args.iter().any(|a| a == "--compare")).map(|()| true),
        Some("-h" | "--help" | "help") => {
            println!("{USAGE}");
            Ok(true)
        }
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("xtask: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

#[derive(Serialize)]
struct FramesReport {
    reference: Vec<ReferenceCheck>,
    round_trip: RoundTrip,
    passed: bool,
}

#[derive(Serialize)]
struct RoundTrip {
    points: usize,
    max_error_m: f64,
    q99_error_m: f64,
    tolerance_m: f64,
}

/// Planetographic → xyz → planetographic over a deterministic sweep: all latitudes (poles
/// included), longitudes across the seam, heights −10…+30 km; error as the xyz distance.
fn round_trip_sweep() -> RoundTrip {
    let e = Ellipsoid::mars_iau();
    let mut errors = Vec::new();
    for i in 0..=180 {
        for j in 0..=72 {
            for k in 0..=8 {
                let lat = -90.0 + f64::from(i);
                let lon = f64::from(j) * 5.0 - 1e-9 * f64::from(j % 2);
                let h = -10_000.0 + f64::from(k) * 5_000.0;
                let Ok(g) = Planetographic::from_degrees(lat, lon, h) else { continue };
                let p = e.to_xyz(&g);
                let err = e
                    .to_planetographic(&p)
                    .map_or(f64::INFINITY, |b| (e.to_xyz(&b) - p).norm() + (b.height_m - h).abs());
                errors.push(err);
            }
        }
    }
    errors.sort_by(f64::total_cmp);
    let q99 = errors.get(errors.len() * 99 / 100).copied().unwrap_or(f64::INFINITY);
    RoundTrip {
        points: errors.len(),
        max_error_m: errors.last().copied().unwrap_or(f64::INFINITY),
        q99_error_m: q99,
        tolerance_m: 1e-3,
    }
}

fn validate(args: &[String]) -> Result<bool> {
    let mut scenarios = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--scenario" => match it.next() {
                Some(name) => scenarios.push(name.clone()),
                None => bail!("--scenario needs a name or a path\n{USAGE}"),
            },
            other => bail!("unexpected argument {other:?}\n{USAGE}"),
        }
    }
    if scenarios.is_empty() {
        scenarios.push("quick".to_string());
    }
    let frames_ok = validate_frames()?;
    let mut all_ok = frames_ok;
    for name in &scenarios {
        all_ok &= validate_scenario(name)?;
    }
    println!("\n{}", if all_ok { "all targets met" } else { "TARGETS MISSED" });
    Ok(all_ok)
}

/// Simulates a scenario, runs the pipeline on it, prints its table.
fn validate_scenario(name: &str) -> Result<bool> {
    let scenario = sim::Scenario::load(name).with_context(|| format!("scenario {name:?}"))?;
    let root = workspace_root().join("target/validate").join(&scenario.name);
    let dataset_dir = root.join("dataset");
    let run_dir = root.join("run");
    println!("\nscenario {} (seed {}): simulating into {}", scenario.name, scenario.seed, dataset_dir.display());
    let mut last = (String::new(), 0usize);
    let summary = sim::simulate(&scenario, &dataset_dir, &mut |p: sim::Progress| {
        let step = (p.total / 10).max(1);
        if p.stage != last.0 || p.done >= last.1 + step || p.done == p.total {
            eprintln!("  {:>8} {}/{}", p.stage, p.done, p.total);
            last = (p.stage.to_string(), p.done);
        }
    })
    .with_context(|| format!("simulating {name:?}"))?;
    let report = roverloc::pipeline::run(&dataset_dir, &run_dir).with_context(|| format!("running {name:?}"))?;
    let images: usize = summary.images_per_camera.values().sum();
    println!(
        "{:<58} {:>18}",
        "simulated",
        format!("{:.1} s", summary.timings_s.get("total_s").copied().unwrap_or_default())
    );
    println!("{:<58} {:>18}", "images", images);
    println!("{:<58} {:>18}", "sites", summary.sites);
    println!("{:<58} {:>18}", "traverse length", format!("{:.1} m", report.traverse_length_m));
    for s in &report.dataset.slip {
        println!(
            "{:<58} {:>18}",
            format!("slip on {} ({:.1} m)", s.soil, s.distance_m),
            format!("mean {:.1} %, max {:.1} %", s.mean_slip_pct, s.max_slip_pct)
        );
    }
    let mut ok = true;
    if report.localization.is_empty() {
        println!(
            "{:<58} {:>18}  pending (no localization stage yet)",
            "localization: max error ≤ 1 % of distance", "—"
        );
    }
    for (solution, score) in &report.localization {
        let pct = score.max_error_pct_of_distance;
        let met = pct.is_some_and(|p| p <= 1.0);
        ok &= met || solution == "onboard";
        println!(
            "{:<58} {:>18}  {}",
            format!("{solution}: max error / distance (target ≤ 1 %)"),
            pct.map_or("—".to_string(), |p| format!("{p:.3} %")),
            if met {
                "ok"
            } else if solution == "onboard" {
                "(baseline)"
            } else {
                "MISSED"
            }
        );
    }
    println!("report: {}", run_dir.join("report.json").display());
    Ok(ok)
}

/// Stretches an image to 8 bits between its 0.5 % and 99.5 % quantiles and writes it.
fn write_browse(image: &camera::GrayImage, path: &Path) -> Result<()> {
    let mut v: Vec<f32> = image.data().to_vec();
    v.sort_by(f32::total_cmp);
    let lo = v[v.len() / 200];
    let hi = v[v.len() - 1 - v.len() / 200].max(lo + 1e-9);
    let out = camera::GrayImage::from_fn(image.width(), image.height(), |i, j| {
        ((image.data()[j * image.width() + i] - lo) / (hi - lo)).clamp(0.0, 1.0)
    });
    out.write_png_u8(path).with_context(|| format!("writing {}", path.display()))
}

/// `cargo xtask images`: full-size views of the gusev-1km site for docs/images/, timed.
fn images(compare: bool) -> Result<()> {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    use sim::Ground;
    let scenario = sim::Scenario::load("gusev-1km")?;
    let world = sim::world::World::generate(
        &scenario.scene.world,
        sim::scenario::derive_seed(scenario.seed, sim::scenario::seeds::WORLD),
    )?;
    let out_dir = workspace_root().join("docs/images");
    std::fs::create_dir_all(&out_dir)?;
    let epoch = mars_frames::time::parse_utc(&scenario.scene.site.landing_utc)?;
    let lander = mars_frames::local::LocalFrame::at_planetocentric(&mars_frames::shape::Planetocentric::from_degrees(
        scenario.scene.site.lander_lat_deg,
        scenario.scene.site.lander_lon_east_deg,
        3_396_000.0,
    )?)?;
    let solar =
        mars_frames::solar::MarsSolarTime::at(epoch + mars_frames::Epoch::from_tdb_seconds(1800.0).to_tdb_duration());
    let sun = mars_frames::solar::sun_at(&solar, &lander);
    println!(
        "sun at the site: azimuth {:.1}°, elevation {:.1}°, LTST {:.2} h",
        sun.azimuth_deg,
        sun.elevation_deg,
        solar.ltst_hours(scenario.scene.site.lander_lon_east_deg)
    );
    let light = sim::render::Illumination::mars(
        sun.direction_s,
        solar.heliocentric_distance_au,
        sim::simulate::DUST_OPTICAL_DEPTH,
    );
    let size = 1024;
    let mast = camera::mer::MastHead::mer()?;
    let navcam = camera::mer::MerCamera::Navcam.spec()?;
    let hazcam = camera::mer::MerCamera::FrontHazcam.spec()?;
    // The rover at the lander, facing the nearest hill.
    let hill = world.hills().iter().min_by(|a, b| a.north_m.hypot(a.east_m).total_cmp(&b.north_m.hypot(b.east_m)));
    let heading = hill.map_or(0.0, |h| h.east_m.atan2(h.north_m));
    let t_s_rover = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, -world.elevation_m(0.0, 0.0)),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading),
    );
    let t0 = std::time::Instant::now();
    let scene = sim::scene_cache::CachedScene::new(&world, 0.0, 0.0);
    let cache_s = t0.elapsed().as_secs_f64();
    // The scenario's own anti-aliasing.
    let imaging = &scenario.scene.imaging;
    let settings = sim::render::RenderSettings {
        rays_per_pixel_side: imaging.rays_per_pixel_side,
        max_range_m: 6000.0,
        shadow_range_m: 200.0,
        adaptive_contrast: imaging.adaptive_contrast,
        adaptive_edges: imaging.adaptive_edges,
        prefilter: true,
    };
    let n = imaging.rays_per_pixel_side;
    if compare {
        return compare_antialiasing(&scene, &mast, &t_s_rover, &light, &settings);
    }
    let exposure = sim::render::Exposure::mer(1.5, 20.0);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(7);
    for (name, model) in [
        ("gusev-navcam-left.png", mast.model_for(&navcam, camera::mer::Eye::Left, 0.0, (-12f64).to_radians())?),
        ("gusev-front-hazcam-left.png", hazcam.body_model(camera::mer::Eye::Left)?),
    ] {
        let model_s = model.transformed(&t_s_rover);
        let t = std::time::Instant::now();
        let radiance = sim::render::render(&scene, &model_s, camera::ImageSize::new(size, size), &light, &settings);
        let seconds = t.elapsed().as_secs_f64();
        let image = sim::render::expose(&radiance, &exposure, &mut rng);
        write_browse(&image, &out_dir.join(name))?;
        println!(
            "{name}: {size}×{size}, {n}×{n} rays per pixel ({:.1} % of pixels supersampled) with cast shadows, rendered in {seconds:.1} s (2 cores; cache {cache_s:.1} s)",
            100.0 * radiance.supersampled_fraction
        );
    }
    let t = std::time::Instant::now();
    let ortho = sim::orbital::render_orthoimage(&world, &scene, 2000.0, 1.0, &light);
    println!(
        "gusev-orbital.png: {0}×{0} at 1 m/pixel, rendered in {1:.1} s",
        ortho.image.width(),
        t.elapsed().as_secs_f64()
    );
    // Linear, as the dataset keeps it (twice the median is full scale): a percentile stretch
    // would turn its metre-scale texture into grain.
    ortho.image.write_png_u8(&out_dir.join("gusev-orbital.png"))?;
    Ok(())
}

/// The anti-aliasing methods against a 4 × 4-ray point-sampled reference (the pixel's box
/// integral), on 256² Navcam and front Hazcam views of the gusev-1km site.
fn compare_antialiasing(
    scene: &sim::scene_cache::CachedScene<'_>,
    mast: &camera::mer::MastHead,
    t_s_rover: &nalgebra::Isometry3<f64>,
    light: &sim::render::Illumination,
    base: &sim::render::RenderSettings,
) -> Result<()> {
    use sim::render::{RenderSettings, render};
    // 256² by default; XTASK_COMPARE_SIZE for another size.
    let size: usize = std::env::var("XTASK_COMPARE_SIZE").ok().and_then(|v| v.parse().ok()).unwrap_or(256);
    let navcam = camera::mer::MerCamera::Navcam.spec()?.resized(size, size)?;
    let hazcam = camera::mer::MerCamera::FrontHazcam.spec()?.resized(size, size)?;
    let views = [
        ("Navcam", mast.model_for(&navcam, camera::mer::Eye::Left, 0.0, (-12f64).to_radians())?),
        ("front Hazcam", hazcam.body_model(camera::mer::Eye::Left)?),
    ];
    let methods: Vec<(String, RenderSettings)> = {
        let s = |n: u32, adaptive: Option<f64>, edges: bool, prefilter: bool| RenderSettings {
            rays_per_pixel_side: n,
            adaptive_contrast: adaptive,
            adaptive_edges: edges,
            prefilter,
            ..*base
        };
        let mut m = vec![
            ("1 ray, point sample".to_string(), s(1, None, false, false)),
            ("1 ray, prefiltered".to_string(), s(1, None, false, true)),
            ("2×2 rays, point samples".to_string(), s(2, None, false, false)),
            ("2×2 rays, prefiltered".to_string(), s(2, None, false, true)),
        ];
        for c in [0.04, 0.08, 0.15] {
            m.push((format!("adaptive {c} (2×2), prefiltered"), s(2, Some(c), false, true)));
        }
        m.push(("edges (2×2), prefiltered".to_string(), s(2, None, true, true)));
        m.push(("edges + adaptive 0.3 (2×2), prefiltered".to_string(), s(2, Some(0.3), true, true)));
        m
    };
    println!(
        "anti-aliasing against 4×4 point samples per pixel, {size}² views, DN at 3000 DN for the 99th percentile:"
    );
    println!("{:<14} {:<36} {:>10} {:>9} {:>9} {:>8}", "view", "method", "rays/px", "RMS DN", "p99 |DN|", "wall s");
    for (view, model) in &views {
        let model_s = model.transformed(t_s_rover);
        let image_size = camera::ImageSize::new(size, size);
        let reference = render(
            scene,
            &model_s,
            image_size,
            light,
            &RenderSettings {
                rays_per_pixel_side: 4,
                adaptive_contrast: None,
                adaptive_edges: false,
                prefilter: false,
                ..*base
            },
        );
        let mut sorted = reference.radiance.clone();
        sorted.sort_by(f32::total_cmp);
        let gain = 3000.0 / f64::from(sorted[sorted.len() * 99 / 100]).max(1e-12);
        for (name, settings) in &methods {
            let t = std::time::Instant::now();
            let img = render(scene, &model_s, image_size, light, settings);
            let secs = t.elapsed().as_secs_f64();
            let mut d: Vec<f64> = reference
                .radiance
                .iter()
                .zip(&img.radiance)
                .map(|(a, b)| ((f64::from(*a) - f64::from(*b)) * gain).abs())
                .collect();
            let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
            d.sort_by(f64::total_cmp);
            let n = f64::from(settings.rays_per_pixel_side.pow(2));
            let adaptive = settings.adaptive_contrast.is_some() || settings.adaptive_edges;
            let rays = if adaptive { 1.0 + n * img.supersampled_fraction } else { n };
            println!("{view:<14} {name:<36} {rays:>10.2} {rms:>9.2} {:>9.1} {secs:>8.2}", d[d.len() * 99 / 100]);
        }
    }
    Ok(())
}

/// The reference systems against published values.
fn validate_frames() -> Result<bool> {
    let reference = reference_checks();
    let round_trip = round_trip_sweep();
    println!(
        "{:<58} {:>18} {:>18} {:>10} {:>9}  result",
        "frames: reference value", "expected", "computed", "error", "tolerance"
    );
    for c in &reference {
        println!(
            "{:<58} {:>18.6} {:>18.6} {:>10.2e} {:>9.1e}  {}",
            c.name,
            c.expected,
            c.computed,
            c.error(),
            c.tolerance,
            if c.passed() { "ok" } else { "MISSED" }
        );
    }
    let rt_ok = round_trip.max_error_m <= round_trip.tolerance_m;
    println!(
        "{:<58} {:>18} {:>18.3e} {:>10} {:>9.1e}  {}",
        format!("frames: ographic↔xyz round trip, {} points (max)", round_trip.points),
        "0",
        round_trip.max_error_m,
        "",
        round_trip.tolerance_m,
        if rt_ok { "ok" } else { "MISSED" }
    );
    let passed = rt_ok && reference.iter().all(ReferenceCheck::passed);
    let report = FramesReport { reference, round_trip, passed };
    let dir = workspace_root().join("target/validate/frames");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("report.json");
    let tmp = dir.join("report.json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(&report)?).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &path).with_context(|| format!("renaming to {}", path.display()))?;
    println!("report: {}", path.display());
    Ok(passed)
}
