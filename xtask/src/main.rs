//! `cargo xtask`: developer and validation workflows of roverloc.
//!
//! - `cargo xtask validate [--scenario NAME|PATH]…` checks every target that exists and exits
//!   non-zero when one is missed: the reference systems (`mars-frames` against published values:
//!   the Mars24 worked examples, the IAU 2015 pole, UTC→TDB; the exactness of the coordinate
//!   conversions; report in `target/validate/frames/report.json`), then each scenario (default:
//!   `quick`) simulated into `target/validate/NAME/dataset/` and run into
//!   `target/validate/NAME/run/` (`report.json`, `report.html`). The targets ([`targets`]) are read
//!   from `report.json` as JSON: a stage that has not written its section is `pending`, not a
//!   failure. `--seed N` simulates another site of the same kind (into `NAME-seedN/`). A dataset
//!   whose `dataset.stamp` (scenario bytes, seed, version, simulator sources) matches is reused.
//! - `cargo xtask targets REPORT.json` prints the same table for a report `roverloc run` wrote on
//!   any dataset, and exits non-zero on a miss.
#![allow(clippy::print_stdout, clippy::print_stderr)]

mod targets;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use mars_frames::reference::{ReferenceCheck, reference_checks};
use mars_frames::shape::{Ellipsoid, Planetographic};
use serde::Serialize;

const USAGE: &str = "usage: cargo xtask validate [--scenario NAME|PATH]... [--seed N] | cargo xtask targets REPORT.json | cargo xtask images [--compare]\n\n\
validate   check every target that exists and exit non-zero on a miss: the Mars reference systems,\n\
           then each scenario (default: quick) simulated into target/validate/NAME/dataset and run\n\
           into target/validate/NAME/run (report.json)\n\
targets    the table of targets of a report.json that `roverloc run` wrote (any dataset, simulated or\n\
           imported), exiting non-zero on a miss\n\
images     render a Navcam, a front Hazcam and the orbital image of gusev-1km into docs/images/ and time them\n\
           (--compare: also render every pixel supersampled and report the adaptive anti-aliasing error)";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("validate") => validate(&args[1..]),
        Some("targets") => match args.get(1) {
            Some(path) => report_targets(Path::new(path)),
            None => {
                eprintln!("{USAGE}");
                return ExitCode::from(2);
            }
        },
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
    let mut seed = None;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--scenario" => match it.next() {
                Some(name) => scenarios.push(name.clone()),
                None => bail!("--scenario needs a name or a path\n{USAGE}"),
            },
            "--seed" => match it.next().map(|s| s.parse::<u64>()) {
                Some(Ok(n)) => seed = Some(n),
                _ => bail!("--seed needs an unsigned integer\n{USAGE}"),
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
        all_ok &= validate_scenario(name, seed)?;
    }
    println!("\n{}", if all_ok { "all targets met" } else { "TARGETS MISSED" });
    Ok(all_ok)
}

/// FNV-1a, 64 bits: a change detector for the stamp, not a cryptographic hash.
fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for b in bytes {
        *h ^= u64::from(*b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// Hashes every file under `dir` (sorted paths, each path then its bytes).
fn hash_tree(h: &mut u64, dir: &Path) -> Result<()> {
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).with_context(|| format!("reading {}", d.display()))? {
            let p = e?.path();
            if p.is_dir() { stack.push(p) } else { files.push(p) }
        }
    }
    files.sort();
    for f in files {
        fnv1a(h, f.strip_prefix(dir).unwrap_or(&f).to_string_lossy().as_bytes());
        fnv1a(h, &std::fs::read(&f).with_context(|| format!("reading {}", f.display()))?);
    }
    Ok(())
}

/// What a simulated dataset was made from: the scenario file's bytes, the seed, the crate version
/// and the sources of the simulator and of the crates it builds on. The sources are hashed as they
/// are on disk when xtask runs: `cargo xtask` rebuilds the binary from those same sources first,
/// so the hash names exactly the simulator that would run, and — unlike the crate version alone,
/// which nobody bumps during development — it changes with every edit of the simulator.
fn stamp(scenario_text: &[u8], seed: u64) -> Result<String> {
    let mut scen = 0xcbf2_9ce4_8422_2325u64;
    fnv1a(&mut scen, scenario_text);
    let mut src = 0xcbf2_9ce4_8422_2325u64;
    for krate in ["sim", "dataset", "camera", "mars-frames"] {
        hash_tree(&mut src, &workspace_root().join("crates").join(krate).join("src"))?;
    }
    Ok(format!(
        "scenario_fnv1a {scen:016x}\nseed {seed}\nsim_version {}\nsim_sources_fnv1a {src:016x}\n",
        env!("CARGO_PKG_VERSION")
    ))
}

/// Simulates a scenario (or reuses the dataset simulated from the same stamp), runs the pipeline
/// on it, prints its table of targets and stage timings.
fn validate_scenario(name: &str, seed: Option<u64>) -> Result<bool> {
    // The scenario simulated is the file stamped (a built-in name is its fixture in this
    // workspace, not the copy compiled into the binary, which an edit leaves behind).
    let builtin = workspace_root().join("fixtures/scenarios").join(format!("{name}.ron"));
    let text_path = if Path::new(name).is_file() || !builtin.is_file() { PathBuf::from(name) } else { builtin };
    let (mut scenario, text) = if text_path.is_file() {
        let text = std::fs::read(&text_path).with_context(|| format!("reading {}", text_path.display()))?;
        let parsed = sim::Scenario::from_ron_str(&String::from_utf8_lossy(&text), &text_path.display().to_string())
            .with_context(|| format!("scenario {}", text_path.display()))?;
        (parsed, text)
    } else {
        // Not a file and no fixture of that name: the built-in list names what exists.
        sim::Scenario::load(name).with_context(|| format!("scenario {name:?}"))?;
        bail!("scenario {name:?}: no file {} to simulate and stamp", text_path.display());
    };
    if let Some(s) = seed {
        scenario = scenario.with_seed(s);
    }
    let dir_name = seed.map_or_else(|| scenario.name.clone(), |s| format!("{}-seed{s}", scenario.name));
    let root = workspace_root().join("target/validate").join(dir_name);
    let dataset_dir = root.join("dataset");
    let run_dir = root.join("run");
    let stamp_path = root.join("dataset.stamp");
    let want = stamp(&text, scenario.seed)?;
    let have = std::fs::read_to_string(&stamp_path).ok();
    let t0 = std::time::Instant::now();
    let sim_line = if have.as_deref() == Some(want.as_str()) && dataset_dir.join("dataset.ron").is_file() {
        println!(
            "\nscenario {} (seed {}): reusing {} (same scenario file, seed and simulator sources: {})",
            scenario.name,
            scenario.seed,
            dataset_dir.display(),
            stamp_path.display()
        );
        "reused".to_string()
    } else {
        println!("\nscenario {} (seed {}): simulating into {}", scenario.name, scenario.seed, dataset_dir.display());
        let _ = std::fs::remove_file(&stamp_path);
        if dataset_dir.exists() {
            std::fs::remove_dir_all(&dataset_dir).with_context(|| format!("removing {}", dataset_dir.display()))?;
        }
        let mut last = (String::new(), 0usize);
        let summary = sim::simulate(&scenario, &dataset_dir, &mut |p: sim::Progress| {
            let step = (p.total / 10).max(1);
            if p.stage != last.0 || p.done >= last.1 + step || p.done == p.total {
                eprintln!("  {:>8} {}/{}", p.stage, p.done, p.total);
                last = (p.stage.to_string(), p.done);
            }
        })
        .with_context(|| format!("simulating {name:?}"))?;
        let tmp = root.join("dataset.stamp.tmp");
        std::fs::write(&tmp, &want).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &stamp_path).with_context(|| format!("writing {}", stamp_path.display()))?;
        let images: usize = summary.images_per_camera.values().sum();
        format!(
            "{:.1} s ({images} images, {} sites)",
            summary.timings_s.get("total_s").copied().unwrap_or_default(),
            summary.sites
        )
    };
    let sim_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    roverloc::pipeline::run(&dataset_dir, &run_dir).with_context(|| format!("running {name:?}"))?;
    let run_s = t1.elapsed().as_secs_f64();
    let report_path = run_dir.join("report.json");
    let report: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&report_path).with_context(|| format!("reading {}", report_path.display()))?,
    )
    .with_context(|| format!("parsing {}", report_path.display()))?;

    println!("{:<78} {:>22}", "simulation", if sim_line == "reused" { "reused".to_string() } else { sim_line });
    println!(
        "{:<78} {:>22}",
        "traverse length",
        report["traverse_length_m"].as_f64().map_or("—".into(), |x| format!("{x:.1} m"))
    );
    for s in report.pointer("/dataset/slip").and_then(serde_json::Value::as_array).into_iter().flatten() {
        println!(
            "{:<78} {:>22}",
            format!(
                "slip on {} ({:.1} m)",
                s["soil"].as_str().unwrap_or("?"),
                s["distance_m"].as_f64().unwrap_or(f64::NAN)
            ),
            format!(
                "mean {:.1} %, max {:.1} %",
                s["mean_slip_pct"].as_f64().unwrap_or(f64::NAN),
                s["max_slip_pct"].as_f64().unwrap_or(f64::NAN)
            )
        );
    }
    let ok = print_targets(&report);
    println!("{:<78} {:>22}", "stage", "wall time");
    for s in report.get("stages").and_then(serde_json::Value::as_array).into_iter().flatten() {
        let status = s["status"].as_str().unwrap_or("?");
        let reason = s.get("reason").and_then(serde_json::Value::as_str).map(|r| format!(": {r}")).unwrap_or_default();
        println!(
            "{:<78} {:>22}  {status}{reason}",
            format!("  {}", s["name"].as_str().unwrap_or("?")),
            format!("{:.2} s", s["seconds"].as_f64().unwrap_or(f64::NAN))
        );
    }
    for (k, v) in report.get("timings_s").and_then(serde_json::Value::as_object).into_iter().flatten() {
        println!("{:<78} {:>22}", format!("  timings_s.{k}"), format!("{:.2} s", v.as_f64().unwrap_or(f64::NAN)));
    }
    println!("{:<78} {:>22}", "  simulation (or reuse) + pipeline", format!("{sim_s:.1} s + {run_s:.1} s"));
    println!("report: {} (and report.html)", report_path.display());
    Ok(ok)
}

/// Prints the table of targets of a report; whether none was missed.
fn print_targets(report: &serde_json::Value) -> bool {
    println!("{:<78} {:>22}  result", "target", "measured");
    let mut ok = true;
    for r in &targets::evaluate(report) {
        ok &= r.status != targets::Status::Missed;
        let note = if r.note.is_empty() { String::new() } else { format!(" ({})", r.note) };
        println!("{:<78} {:>22}  {}{note}", r.name, r.value, r.status.word());
    }
    ok
}

/// `cargo xtask targets REPORT.json`: the table of targets of a report already written.
fn report_targets(path: &Path) -> Result<bool> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let report: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not a JSON report", path.display()))?;
    println!("report: {}", path.display());
    Ok(print_targets(&report))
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
