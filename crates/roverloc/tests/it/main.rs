//! End-to-end tests of the `roverloc` binary.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::Write;
use std::process::{Command, Output, Stdio};

mod ba;
mod import_camera;

pub(crate) fn roverloc(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_roverloc"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the roverloc binary starts");
    child.stdin.take().expect("stdin").write_all(stdin.as_bytes()).expect("write stdin");
    child.wait_with_output().expect("roverloc finishes")
}

fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace().map(|f| f.parse().expect("a number")).collect()
}

#[test]
fn convert_between_all_three_systems() {
    // A point 1 km above the IAU ellipsoid at 45°N (geodetic), 30°W: its xyz from the closed form
    // N = a/sqrt(1 − e² sin²φ), x = (N + h) cos φ cos λ, … written out here independently.
    let (a, b) = (3_396_190.0f64, 3_376_200.0f64);
    let e2 = 1.0 - (b / a).powi(2);
    let (phi, lam, h) = (45f64.to_radians(), (-30f64).to_radians(), 1000.0);
    let n = a / (1.0 - e2 * phi.sin().powi(2)).sqrt();
    let xyz = [(n + h) * phi.cos() * lam.cos(), (n + h) * phi.cos() * lam.sin(), (n * (1.0 - e2) + h) * phi.sin()];
    let out = roverloc(&["frames", "convert", "--from", "ographic", "--to", "xyz"], "45, 30, 1000\n");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let got = numbers(String::from_utf8_lossy(&out.stdout).trim());
    for k in 0..3 {
        assert!((got[k] - xyz[k]).abs() < 1e-6, "{got:?} vs {xyz:?}");
    }
    let line = format!("{} {} {}\n", xyz[0], xyz[1], xyz[2]);
    let out = roverloc(&["frames", "convert", "--from", "xyz", "--to", "ographic"], &line);
    let back = numbers(String::from_utf8_lossy(&out.stdout).trim());
    assert!(
        (back[0] - 45.0).abs() < 1e-9 && (back[1] - 30.0).abs() < 1e-9 && (back[2] - 1000.0).abs() < 1e-6,
        "{back:?}"
    );
    let out = roverloc(&["frames", "convert", "--from", "xyz", "--to", "ocentric"], &line);
    let oc = numbers(String::from_utf8_lossy(&out.stdout).trim());
    let r = (xyz[0].powi(2) + xyz[1].powi(2) + xyz[2].powi(2)).sqrt();
    assert!((oc[2] - r).abs() < 1e-6 && (oc[1] - 330.0).abs() < 1e-9, "{oc:?}");
}

#[test]
fn bad_lines_are_reported_with_their_numbers_and_fail_the_run() {
    let out = roverloc(
        &["frames", "convert", "--from", "ocentric", "--to", "xyz"],
        "0 0 3396190\n0 0\n91 0 1\n0 0 nan\n0 90 1\n",
    );
    assert!(!out.status.success());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 2, "{stdout}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    for n in [2, 3, 4] {
        assert!(stderr.contains(&format!("line {n}:")), "{stderr}");
    }
    assert!(!stderr.contains("line 1:") && !stderr.contains("line 5:"), "{stderr}");
}

#[test]
fn unknown_frame_names_are_errors() {
    let out = roverloc(&["frames", "convert", "--from", "geodetic", "--to", "xyz"], "");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("geodetic"));
}

#[test]
fn rotation_json_has_the_named_fields_and_a_proper_rotation() {
    let out = roverloc(&["frames", "rotation", "--utc", "2004-01-04T04:35:00"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let t = v["tdb_seconds_past_j2000"].as_f64().expect("tdb");
    assert!((t - 126_462_964.184_003).abs() < 1e-5);
    let m: Vec<Vec<f64>> = serde_json::from_value(v["icrf_to_mbf"].clone()).expect("matrix");
    // Row 3 of M is the pole direction in ICRF: (cos δ cos α, cos δ sin α, sin δ) of the paper's model.
    let tc = t / 86_400.0 / 36_525.0;
    let (ra, dec) = ((317.68143 - 0.1061 * tc).to_radians(), (52.88650 - 0.0609 * tc).to_radians());
    let pole = [dec.cos() * ra.cos(), dec.cos() * ra.sin(), dec.sin()];
    for k in 0..3 {
        assert!((m[2][k] - pole[k]).abs() < 1e-12, "{m:?}");
    }
    let bad = roverloc(&["frames", "rotation", "--utc", "2004-02-30T00:00:00"], "");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("2004-02-30"));
}

#[test]
fn local_frames_from_the_command_line() {
    let out = roverloc(&["frames", "local", "--origin-xyz", "3396190,0,0", "--to", "lsc"], "3396200 10 20\n");
    let v = numbers(String::from_utf8_lossy(&out.stdout).trim());
    assert!((v[0] - 10.0).abs() < 1e-9 && (v[1] - 20.0).abs() < 1e-9 && (v[2] - 10.0).abs() < 1e-9, "{v:?}");
    let out = roverloc(&["frames", "local", "--origin-ocentric", "0,0,3396190", "--to", "s"], "3396200 10 20\n");
    let v = numbers(String::from_utf8_lossy(&out.stdout).trim());
    assert!((v[0] - 20.0).abs() < 1e-9 && (v[1] - 10.0).abs() < 1e-9 && (v[2] + 10.0).abs() < 1e-9, "{v:?}");
    let out =
        roverloc(&["frames", "local", "--origin-ocentric", "0,0,3396190", "--to", "s", "--inverse"], "20 10 -10\n");
    let v = numbers(String::from_utf8_lossy(&out.stdout).trim());
    assert!((v[0] - 3_396_200.0).abs() < 1e-6 && (v[1] - 10.0).abs() < 1e-6 && (v[2] - 20.0).abs() < 1e-6, "{v:?}");
}

#[test]
fn sun_at_the_spirit_landing_matches_de421() {
    // The epoch of Mars24 worked example B (2004-01-03T13:46:31 UTC) at 184.702°W. Truth: JPL DE421
    // with the li2004 rotation (mars-frames/tests/reference/sun_de421.txt, line
    // gusev-2004-01-03T134631 li2004): Ls 327.322557°, sub-solar longitude 355.295737°E, so
    // LTST = 12 h + (175.298 − 355.295737)/15 = 0.000151 h; LMST is Mars24's mean time, 0.85190 h.
    // Tolerances 1e-4° and 2e-5 h (the fixture is printed to 1e-6°; Mars24's own Ls, 327.32416°,
    // is 0.0016° off and would fail).
    let out = roverloc(&["frames", "sun", "--utc", "2004-01-03T13:46:31", "--lat", "-14.640", "--lon", "175.298"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    for key in
        ["ls_deg", "subsolar_lat_deg", "subsolar_lon_deg", "lmst_hours", "ltst_hours", "azimuth_deg", "elevation_deg"]
    {
        assert!(v[key].is_f64(), "missing {key}");
    }
    assert!((v["ls_deg"].as_f64().unwrap() - 327.322557).abs() < 1e-4);
    assert!((v["subsolar_lon_deg"].as_f64().unwrap() - 355.295737).abs() < 1e-4);
    assert!((v["subsolar_lat_ographic_deg"].as_f64().unwrap() + 13.286355).abs() < 1e-4);
    assert!((v["lmst_hours"].as_f64().unwrap() - 0.85190).abs() < 2e-5);
    assert!((v["ltst_hours"].as_f64().unwrap() - 0.000151).abs() < 2e-5);
    // Local true midnight: the sun is far below the horizon, roughly due north or south.
    assert!(v["elevation_deg"].as_f64().unwrap() < -60.0);
}

#[test]
fn help_explains_each_command() {
    let out = roverloc(&["frames", "convert", "--help"], "");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && text.contains("ographic") && text.contains("Example"));
    let out = roverloc(&["--help"], "");
    assert!(String::from_utf8_lossy(&out.stdout).contains("frames"));
}

#[test]
fn simulate_then_run_writes_the_report_contract() {
    // A cut-down quick scenario written to a file: the CLI takes names or paths.
    let dir = std::env::temp_dir().join(format!("roverloc-cli-sim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = sim::Scenario::load("quick").unwrap();
    s.scene.imaging.image_size_px = 40;
    s.scene.imaging.navcam_panorama.azimuth_span_deg = 50.0;
    s.scene.orbital.extent_m = 30.0;
    s.scene.orbital.context_gsd_extent_m = None;
    s.scene.imaging.landing_extra_tiers_deg.clear();
    s.scene.traverse.truncate(1);
    s.scene.traverse[0].legs.truncate(1);
    // A sun sighting first, as quick's legs begin: the onboard heading needs it.
    s.scene.traverse[0].legs[0].commands =
        vec![sim::rover::DriveCommand::SunSighting, sim::rover::DriveCommand::GoTo { north_m: 3.0, east_m: 2.0 }];
    // Quick's first leg takes VO pairs: small ones here.
    if let Some(vo) = s.scene.imaging.visual_odometry.as_mut() {
        vo.image_size_px = Some(64);
    }
    let quick = ron::to_string(&s).unwrap();
    let scenario = dir.join("tiny.ron");
    std::fs::write(&scenario, quick).unwrap();
    let ds = dir.join("dataset");
    let out = roverloc(&["simulate", scenario.to_str().unwrap(), "--out", ds.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.join("run");
    let out = roverloc(&["run", ds.to_str().unwrap(), "--out", run.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["scenario"], "quick");
    let length = report["traverse_length_m"].as_f64().unwrap();
    assert!(length > 3.0 && length < 6.0, "{length}");
    assert!(report["localization"].is_object() && report["timings_s"]["load"].is_f64());
    let d = &report["dataset"];
    assert_eq!(d["sites"], 2);
    assert!(d["has_truth"].as_bool().unwrap() && d["images_per_camera"]["navcam_left"].as_u64().unwrap() >= 2);
    assert!(d["slip"].as_array().is_some_and(|s| !s.is_empty()));
    // The radio section (the scenario keeps quick's radio plan): sol-1 fixes scored against truth.
    let fixes = report["radio"]["fixes"].as_array().unwrap();
    let get = |m: &str| {
        fixes.iter().find(|f| f["method"] == m && f["sol"] == 1).unwrap_or_else(|| panic!("{m}: {}", report["radio"]))
    };
    // Tolerances: about 3σ of the predicted σ (xband+range ≈ 35 m, two UHF passes ≈ 40 m).
    for (m, tol) in [("xband_doppler_range", 120.0), ("uhf_doppler", 150.0), ("combined", 120.0)] {
        let f = get(m);
        let e = f["error_m"].as_f64().unwrap();
        assert!(e < tol && f["sigma_m"].as_f64().unwrap() > 0.0, "{m}: {f}");
        assert!(f["error_neu_m"].as_array().unwrap().len() == 3 && f["sigma_neu_m"].as_array().unwrap().len() == 3);
        assert!(!f["passes"].as_array().unwrap().is_empty());
    }
    // One X-band Doppler pass: spin-axis distance and longitude ≈ 1 m in the model's frame; accept 3 m.
    let c = get("xband_doppler")["error_model_frame_cylindrical_m"].as_array().unwrap().clone();
    assert!(c[0].as_f64().unwrap().abs() < 3.0 && c[1].as_f64().unwrap().abs() < 3.0, "{c:?}");
    // `roverloc radio` gives the fixes without truth.
    let out = roverloc(&["radio", ds.to_str().unwrap(), "--json"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = r["fixes"].as_array().unwrap().iter().find(|f| f["method"] == "xband_doppler_range").unwrap();
    assert!(f.get("error_m").is_none() && f["sigma_m"].as_f64().unwrap() > 0.0, "{f}");
    let text = roverloc(&["radio", ds.to_str().unwrap()], "");
    assert!(String::from_utf8_lossy(&text.stdout).contains("uhf_doppler"));
    // The default maps both sites; `--map-sites 1` the landing site alone; a bad value is named.
    let mapped = |r: &serde_json::Value| r["mapping"]["sites_mapped"].as_array().map(Vec::len);
    assert_eq!(mapped(&report), Some(2), "{}", report["mapping"]);
    let run1 = dir.join("run1");
    let out = roverloc(&["run", ds.to_str().unwrap(), "--out", run1.to_str().unwrap(), "--map-sites", "1"], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r1: serde_json::Value = serde_json::from_slice(&std::fs::read(run1.join("report.json")).unwrap()).unwrap();
    assert_eq!(r1["mapping"]["sites_mapped"], serde_json::json!([0]), "{}", r1["mapping"]);
    let bad = roverloc(&["run", ds.to_str().unwrap(), "--out", run1.to_str().unwrap(), "--map-sites", "some"], "");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("\"some\""));
    // A missing dataset is named.
    let bad = roverloc(&["run", dir.join("nope").to_str().unwrap(), "--out", run.to_str().unwrap()], "");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("nope"));
    damaged_datasets_are_run_as_far_as_they_go(&dir, &ds);
    std::fs::remove_dir_all(dir).unwrap();
}

/// Copies a dataset directory.
fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// Runs `roverloc run` on a damaged copy of the dataset and returns its report.
fn run_damaged(
    dir: &std::path::Path,
    ds: &std::path::Path,
    name: &str,
    damage: impl FnOnce(&std::path::Path),
) -> serde_json::Value {
    let copy = dir.join(name);
    copy_dir(ds, &copy);
    damage(&copy);
    let run = dir.join(format!("{name}-run"));
    let out = roverloc(&["run", copy.to_str().unwrap(), "--out", run.to_str().unwrap()], "");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "{name}: {stderr}");
    assert!(run.join("report.html").is_file() && !run.join("report.json.tmp").exists(), "{name}");
    serde_json::from_slice(&std::fs::read(run.join("report.json")).unwrap()).unwrap()
}

fn stage<'a>(report: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    report["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap_or_else(|| panic!("{name}: {}", report["stages"]))
}

/// Issue 14: a corrupted image, a missing telemetry file, a sol with no overlapping images — the
/// run says what it left out or skipped and still produces what it can.
fn damaged_datasets_are_run_as_far_as_they_go(dir: &std::path::Path, ds: &std::path::Path) {
    let manifest = dataset::Dataset::load(ds).unwrap().manifest;
    let victim = manifest.images.iter().find(|i| i.camera == "navcam_right").unwrap().clone();

    // A truncated Navcam image and no sun sightings: the image is left out; without a heading
    // the onboard estimate fails and says why; radio and VO still run.
    let report = run_damaged(dir, ds, "damaged", |root| {
        let bytes = std::fs::read(root.join(&victim.file)).unwrap();
        std::fs::write(root.join(&victim.file), &bytes[..bytes.len() / 3]).unwrap();
        std::fs::remove_file(root.join("telemetry/sun.csv")).unwrap();
    });
    let left_out = report["dataset"]["left_out"].as_array().unwrap();
    let files: Vec<&str> = left_out.iter().map(|p| p["file"].as_str().unwrap()).collect();
    assert!(files.contains(&victim.file.as_str()) && files.contains(&"telemetry/sun.csv"), "{files:?}");
    assert!(stage(&report, "load")["reason"].as_str().unwrap().contains(&victim.file));
    let onboard = stage(&report, "onboard");
    assert_eq!(onboard["status"], "failed", "{onboard}");
    assert!(onboard["reason"].as_str().unwrap().contains("sun sighting"), "{onboard}");
    assert_eq!(stage(&report, "bundle")["status"], "skipped");
    assert_eq!(stage(&report, "radio")["status"], "ran");
    assert!(report["radio"]["fixes"].as_array().is_some_and(|f| !f.is_empty()));
    assert!(report["localization"].get("onboard").is_none());

    // The first sol (the landing panorama) keeps a single image, which overlaps nothing: every
    // stage still runs on the rest, and the stations are still scored.
    let lonely_sol = manifest.images.iter().map(|i| i.sol).min().unwrap();
    let report = run_damaged(dir, ds, "lonely", |root| {
        let mut m = manifest.clone();
        let keep = m.images.iter().find(|i| i.sol == lonely_sol && i.camera == "navcam_left").unwrap().id.clone();
        m.images.retain(|i| i.sol != lonely_sol || i.id == keep);
        for i in &mut m.images {
            if i.id == keep {
                i.stereo_partner = None;
            }
        }
        std::fs::write(root.join("dataset.ron"), dataset::write::manifest_to_ron(&m).unwrap()).unwrap();
    });
    assert!(report["dataset"].get("left_out").is_none(), "{}", report["dataset"]);
    for name in ["onboard", "bundle", "radio"] {
        assert_eq!(stage(&report, name)["status"], "ran", "{}", report["stages"]);
    }
    assert!(report["localization"]["onboard"]["stations"].as_array().is_some_and(|s| s.len() == 2));
    assert!(report["localization"]["ba_integrated"]["stations"].as_array().is_some_and(|s| !s.is_empty()));
}
