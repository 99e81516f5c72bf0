//! `roverloc import` and `roverloc camera …` on the real products in /work/shared/data/mission/
//! (skipped with a note when absent). Expected figures are computed here from the label's own
//! numbers, not copied from the program's output.
#![allow(clippy::print_stderr)]

use std::path::{Path, PathBuf};

use super::roverloc;

const MISSION: &str = "/work/shared/data/mission";
const MSL: &str = "NRB_701384494RAD_F0933408NCAM00200M1";
const M2020: &str = "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01";

fn real(name: &str) -> Option<PathBuf> {
    let p = Path::new(MISSION).join(name);
    if p.is_file() {
        Some(p)
    } else {
        eprintln!("note: {} is absent; test skipped", p.display());
        None
    }
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roverloc-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn rows(out: &std::process::Output) -> Vec<Vec<f64>> {
    String::from_utf8(out.stdout.clone()).unwrap().lines().map(super::numbers).collect()
}

/// A vector keyword of the label text, e.g. `MODEL_COMPONENT_3 = (622.104,1100.34,388.488)`.
fn label_vector(text: &str, keyword: &str) -> [f64; 3] {
    let at = text.find(&format!("{keyword} ")).unwrap();
    let open = at + text[at..].find('(').unwrap();
    let close = open + text[open..].find(')').unwrap();
    let v: Vec<f64> = text[open + 1..close].split(',').map(|x| x.trim().parse().unwrap()).collect();
    [v[0], v[1], v[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross_norm(a: [f64; 3], b: [f64; 3]) -> f64 {
    let c = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    dot(c, c).sqrt()
}

#[test]
fn camera_info_gives_the_labels_figures() {
    let Some(lbl) = real(&format!("{MSL}.LBL")) else { return };
    let text = std::fs::read_to_string(&lbl).unwrap();
    let j = json(&roverloc(&["camera", "info", lbl.to_str().unwrap()], ""));
    // hc = A·H, vc = A·V, hs = |A×H|, vs = |A×V| from the label's components (A as printed, as
    // JPL's cmod uses it).
    let a = label_vector(&text, "MODEL_COMPONENT_2");
    let (h, v) = (label_vector(&text, "MODEL_COMPONENT_3"), label_vector(&text, "MODEL_COMPONENT_4"));
    let want = [("hc", dot(a, h)), ("vc", dot(a, v)), ("hs", cross_norm(a, h)), ("vs", cross_norm(a, v))];
    for (k, w) in want {
        let got = j["cahv"][k].as_f64().unwrap();
        assert!((got - w).abs() < 1e-9, "{k}: {got} vs {w}");
    }
    assert_eq!(j["focal_h_px"], j["cahv"]["hs"]);
    assert_eq!(j["principal_point_px"][1], j["cahv"]["vc"]);
    assert_eq!((j["model_type"].as_str(), j["frame"].as_str()), (Some("CAHVOR"), Some("ROVER_NAV_FRAME")));
    assert_eq!((j["width"].as_u64(), j["height"].as_u64()), (Some(1024), Some(1024)));
    assert!(j["pixel_convention"].as_str().unwrap().contains("centre of the first pixel"));
    // The label's own AZIMUTH_FOV / ELEVATION_FOV (45.5162°, 45.5287°).
    let fov = &j["fov_deg"];
    assert!(
        (fov[0].as_f64().unwrap() - 45.5162).abs() < 0.01 && (fov[1].as_f64().unwrap() - 45.5287).abs() < 0.01,
        "{fov}"
    );

    // The M2020 JSON: a full-resolution tile; the principal point is that of the sensor, outside it.
    let Some(js) = real(&format!("{M2020}-metadata.json")) else { return };
    let j = json(&roverloc(&["camera", "info", js.to_str().unwrap()], ""));
    assert_eq!(j["model_type"], "CAHVORE");
    assert_eq!(j["cahvore_type"]["kind"], "fisheye");
    assert!(j["principal_point_px"][0].as_f64().unwrap() > 1288.0, "{j}");
    assert!(j["notes"].as_array().unwrap().is_empty());
    // Scale 1 from (1, 1): the sensor and delivered grids coincide, and the numbers fit the Navcam.
    assert_eq!(j["model_grid"]["grid"], "same", "{j}");
    assert!(j["model_grid"]["summary"].as_str().unwrap().contains("2984 px"), "{j}");
}

/// `unproject` then `project` of the point 7 m along each ray over the whole image (every 32nd
/// pixel, the last ones and the outer pixel edges), through the binary: < 1e-6 px on both real
/// models.
#[test]
fn project_unproject_round_trip_through_the_command_line() {
    for (name, (w, h)) in [(format!("{MSL}.LBL"), (1024, 1024)), (format!("{M2020}-metadata.json"), (1288, 968))] {
        let Some(file) = real(&name) else { return };
        let f = file.to_str().unwrap();
        let axis = |n: usize| -> Vec<f64> {
            (0..n).step_by(32).map(|v| v as f64).chain([n as f64 - 1.0, -0.5, n as f64 - 0.5]).collect()
        };
        let pixels: Vec<(f64, f64)> =
            axis(h).into_iter().flat_map(|y| axis(w).into_iter().map(move |x| (x, y))).collect();
        let input: String = pixels.iter().map(|(x, y)| format!("{x} {y}\n")).collect();
        let out = roverloc(&["camera", "unproject", "--model", f], &input);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let rays = rows(&out);
        assert_eq!(rays.len(), pixels.len());
        let points: String = rays
            .iter()
            .map(|r| format!("{} {} {}\n", r[0] + 7.0 * r[3], r[1] + 7.0 * r[4], r[2] + 7.0 * r[5]))
            .collect();
        let back = rows(&roverloc(&["camera", "project", "--model", f], &points));
        let worst = pixels.iter().zip(&back).map(|((x, y), b)| (b[0] - x).hypot(b[1] - y)).fold(0.0f64, f64::max);
        eprintln!("{name}: round trip over {} pixels, max {worst:.2e} px", pixels.len());
        assert!(worst < 1e-6, "{name}: {worst} px");
    }
}

/// The sample/line origin: the label's INSTRUMENT_AZIMUTH/ELEVATION (rover frame) is the ray
/// through the image centre, which is (511.5, 511.5) when (0, 0) is the centre of the first
/// pixel.
#[test]
fn unproject_follows_the_jpl_pixel_origin() {
    let Some(lbl) = real(&format!("{MSL}.LBL")) else { return };
    let out = roverloc(&["camera", "unproject", "--model", lbl.to_str().unwrap()], "511.5 511.5\n512.5 512.5\n");
    let r = rows(&out);
    let az_el = |d: &[f64]| (d[4].atan2(d[3]).to_degrees().rem_euclid(360.0), (-d[5]).asin().to_degrees());
    let miss = |d: &[f64]| {
        let (az, el) = az_el(d);
        (az - 345.782).hypot(el + 50.0873)
    };
    assert!(miss(&r[0]) < 0.005, "{:?}", az_el(&r[0]));
    assert!(miss(&r[1]) > 0.03, "{:?}", az_el(&r[1]));
}

#[test]
fn bad_lines_are_named_and_fail_the_run() {
    let Some(lbl) = real(&format!("{MSL}.LBL")) else { return };
    let out = roverloc(&["camera", "project", "--model", lbl.to_str().unwrap()], "5 0 1\n1 2\n-5 0 0\n5 NaN 1\n");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 2") && err.contains("line 3") && err.contains("line 4"), "{err}");
    assert_eq!(rows(&out).len(), 1);
    let out = roverloc(&["camera", "info", "/nonexistent/X.LBL"], "");
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("X.LBL"));
}

/// `camera linearize`: the PNG of the same size and depth, and a linear model whose axis is the
/// source's ray through the image centre and whose principal point is the centre.
#[test]
fn linearize_writes_the_image_and_its_linear_model() {
    for (name, (w, h), depth) in
        [(format!("{MSL}.LBL"), (1024, 1024), 16), (format!("{M2020}-metadata.json"), (1288, 968), 8)]
    {
        let Some(file) = real(&name) else { return };
        let dir = temp("linearize");
        let png = dir.join("linear.png");
        let j = json(&roverloc(&["camera", "linearize", file.to_str().unwrap(), "--out", png.to_str().unwrap()], ""));
        assert_eq!(j["model_type"], "CAHV");
        let (hc, vc) = (j["cahv"]["hc"].as_f64().unwrap(), j["cahv"]["vc"].as_f64().unwrap());
        assert!((hc - (w as f64 - 1.0) / 2.0).abs() < 1e-9 && (vc - (h as f64 - 1.0) / 2.0).abs() < 1e-9);
        assert!((j["cahv"]["theta_deg"].as_f64().unwrap() - 90.0).abs() < 1e-9);
        let c = format!("{} {}\n", (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let ray = rows(&roverloc(&["camera", "unproject", "--model", file.to_str().unwrap()], &c))[0].clone();
        let a: Vec<f64> = j["a"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!((0..3).all(|k| (a[k] - ray[3 + k]).abs() < 1e-9), "{a:?} vs {ray:?}");
        let bytes = std::fs::read(&png).unwrap();
        let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]) as usize;
        assert_eq!((be(16), be(20), bytes[24]), (w, h, depth), "{name}");
    }
}

#[test]
fn import_names_what_it_cannot_read_and_imports_the_rest() {
    let (Some(lbl), Some(js)) = (real(&format!("{MSL}.LBL")), real(&format!("{M2020}-metadata.json"))) else { return };
    let dir = temp("import");
    let broken = dir.join("BROKEN.LBL");
    std::os::unix::fs::symlink(lbl.with_extension("IMG"), dir.join(format!("{MSL}.IMG"))).unwrap();
    let text = std::fs::read_to_string(&lbl).unwrap();
    std::fs::write(&broken, text.replacen("MODEL_TYPE                      = CAHVOR", "MODEL_TYPE = PSPH", 1)).unwrap();
    let out_dir = dir.join("dataset");
    let out =
        roverloc(&["import", lbl.to_str().unwrap(), broken.to_str().unwrap(), "--out", out_dir.to_str().unwrap()], "");
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("BROKEN.LBL") && err.contains("MODEL_TYPE") && err.contains("imported 1 product"), "{err}");
    let manifest = std::fs::read_to_string(out_dir.join("dataset.ron")).unwrap();
    assert!(manifest.contains(MSL) && manifest.contains("151.271"), "the image and its telemetry pose");
    let out_dir = dir.join("m2020");
    let out = roverloc(&["import", js.to_str().unwrap(), "--out", out_dir.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
