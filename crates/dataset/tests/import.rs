//! The importer on the real products in /work/shared/data/mission/ (skipped when absent):
//! labels, decoding, models, round trips, malformed labels, and a fuzzed parser.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stderr)]

use std::path::{Path, PathBuf};

use camera::{CahvoreType, CameraModel, ImageSize};
use dataset::Dataset;
use dataset::import::pvl::parse_label;
use dataset::import::{
    ImportConfig, ImportError, Pixels, Product, import_products, read_m2020_json, read_pds3, read_pds3_with,
    read_vicar, stereo_pairs,
};
use dataset::manifest::{Eye, Instrument};
use nalgebra::{Point2, Vector3};
use proptest::prelude::*;

/// `<workspace root>/../shared/data/mission` (CI clones the repository beside `shared/`).
const MISSION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/mission");
const MSL: &str = "NRB_701384494RAD_F0933408NCAM00200M1";
const M2020: &str = "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01";

fn data() -> Option<PathBuf> {
    let d = PathBuf::from(MISSION);
    if d.join(format!("{MSL}.LBL")).is_file() && d.join(format!("{M2020}-metadata.json")).is_file() {
        Some(d)
    } else {
        eprintln!("note: {MISSION} is absent; test skipped");
        None
    }
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roverloc-import-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A detached label `text` beside a link to the real IMG, read back.
fn read_modified_label(dir: &Path, text: &str) -> Result<Product, ImportError> {
    let img = dir.join(format!("{MSL}.IMG"));
    if !img.exists() {
        std::os::unix::fs::symlink(Path::new(MISSION).join(format!("{MSL}.IMG")), &img).unwrap();
    }
    let lbl = dir.join(format!("{MSL}.LBL"));
    std::fs::write(&lbl, text).unwrap();
    read_pds3(&lbl)
}

fn label_text(d: &Path) -> String {
    String::from_utf8(std::fs::read(d.join(format!("{MSL}.LBL"))).unwrap()).unwrap()
}

#[test]
fn msl_label_detached_and_attached() {
    let Some(d) = data() else { return };
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    assert_eq!(p.id, MSL);
    assert_eq!(p.mission, "MSL");
    assert_eq!((p.instrument, p.eye), (Instrument::Navcam, Eye::Right));
    assert_eq!((p.sol, p.site, p.drive), (3423, 93, 3408));
    assert_eq!(p.sclk.as_deref(), Some("701384494.811"));
    assert_eq!(p.start_utc, "2022-03-24T09:51:32.577");
    assert_eq!(p.model_frame, "ROVER_NAV_FRAME");
    let pose = p.telemetry_pose.unwrap();
    assert_eq!(pose.position_m, [151.271, -156.017, 22.3253]);
    // Scalar first, as printed (normalised: the printed norm is 1 to 5e-8).
    let q = [0.253056, -0.103284, -0.00171674, 0.961921];
    for (got, want) in pose.quaternion_wxyz.iter().zip(q) {
        assert!((got - want).abs() < 1e-7);
    }
    assert_eq!(p.site_pose.map(|(parent, s)| (parent, s.position_m)), Some((92, [-207.975, -42.4856, -23.0905])));
    let CameraModel::Cahvor(m) = &p.model_rover else { panic!("{:?}", p.model_rover) };
    assert_eq!(m.c, Vector3::new(0.953081, 0.73726, -1.83989));
    assert_eq!(m.h, Vector3::new(622.104, 1100.34, 388.488));
    assert_eq!(m.r, Vector3::new(1.33978e-05, 0.00183708, -0.0057961));
    assert!((m.a - Vector3::new(0.618021, -0.158337, 0.77004)).norm() < 1e-5);
    assert_eq!((p.raster.width, p.raster.height, p.raster.bits), (1024, 1024, 16));

    // The samples, MSB 16-bit at record 25 (byte 24·2048), read independently.
    let bytes = std::fs::read(d.join(format!("{MSL}.IMG"))).unwrap();
    let at = |i: usize, j: usize| {
        let k = 24 * 2048 + 2 * (j * 1024 + i);
        f32::from(i16::from_be_bytes([bytes[k], bytes[k + 1]]))
    };
    for (i, j) in [(0, 0), (1023, 0), (0, 1023), (1023, 1023), (511, 300), (17, 900)] {
        assert_eq!(p.raster.data[j * 1024 + i], at(i, j), "pixel ({i}, {j})");
    }
    let max = p.raster.data.iter().copied().fold(0.0f32, f32::max);
    assert!(max > 100.0, "an image, not zeros (max {max})");

    // The attached label gives the same product.
    let attached = read_pds3(&d.join(format!("{MSL}.IMG"))).unwrap();
    assert!(attached.raster.data == p.raster.data, "the attached label reads other samples");
    // The attached label states SAMPLE_BIT_MASK (15 significant bits); the detached copy does not.
    assert_eq!(attached.raster.bits, 15);
    assert_eq!(attached.model_rover, p.model_rover);
    assert_eq!(attached.telemetry_pose, p.telemetry_pose);
}

#[test]
fn msl_vicar_header_reads_the_same_image() {
    let Some(d) = data() else { return };
    // ^IMAGE_HEADER is at record 16: from there the IMG is a VICAR file (LBLSIZE=18432).
    let bytes = std::fs::read(d.join(format!("{MSL}.IMG"))).unwrap();
    let dir = temp_dir("vicar");
    let vic = dir.join(format!("{MSL}.VIC"));
    std::fs::write(&vic, &bytes[15 * 2048..]).unwrap();
    let v = read_vicar(&vic).unwrap();
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    assert_eq!((v.raster.width, v.raster.height), (1024, 1024));
    assert_eq!(v.raster.data, p.raster.data);
    assert_eq!(v.model_rover, p.model_rover);
    assert_eq!((v.sol, v.site, v.drive), (p.sol, p.site, p.drive));
    assert_eq!(v.telemetry_pose, p.telemetry_pose);
}

/// The real M2020 product: `subframe_rect = [1, 1, 1288, 968]`, `scale_factor = 1` and a
/// 1288 × 968 PNG — a full-resolution tile in the upper-left corner of the sensor, whose model
/// is the component list unchanged. Checked independently by the service's `camera_vector` (the
/// image's pointing): it is the carried model's ray through the image centre, and 39° away from
/// the principal ray that a 4× downsampled full frame would put there.
#[test]
fn m2020_json_cahvore_and_its_image() {
    let Some(d) = data() else { return };
    let path = d.join(format!("{M2020}-metadata.json"));
    let p = read_m2020_json(&path).unwrap();
    assert_eq!(p.id, "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J");
    assert_eq!((p.instrument, p.eye, p.sol, p.site, p.drive), (Instrument::Navcam, Eye::Left, 670, 32, 604));
    assert_eq!((p.raster.width, p.raster.height, p.raster.bits), (1288, 968, 8));
    assert_eq!(p.telemetry_pose, None);
    assert!(p.notes.is_empty(), "{:?}", p.notes);
    let CameraModel::Cahvore(m) = &p.model_rover else { panic!("{:?}", p.model_rover) };
    assert_eq!(m.kind, CahvoreType::Fisheye);
    assert_eq!(m.c, Vector3::new(0.950849, 0.349753, -1.89429));
    // Scale 1 at (1, 1): A, H and V as listed (A kept as printed, as JPL's cmod uses it).
    assert_eq!((m.h, m.v), (Vector3::new(2041.2, 3032.24, 1457.62), Vector3::new(-71.0941, 9.0217, 3538.0)));
    assert_eq!(m.a, Vector3::new(0.824195, 0.0290508, 0.565575));
    assert_eq!(p.model_grid.map(|g| g.grid), Some(dataset::import::ModelGrid::Same));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let cv: Vec<f64> = json["camera_vector"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let cv = Vector3::new(cv[0], cv[1], cv[2]).normalize();
    // The service's vector is the ray of the model's linear part (CAHV) through the centre.
    let linear = |m: &CameraModel| CameraModel::Cahv(m.linear_part().unwrap());
    let centre = Point2::new(643.5, 483.5);
    let off_deg = cv.angle(&linear(&p.model_rover).unproject(&centre).unwrap().direction).to_degrees();
    let fisheye_deg = cv.angle(&p.model_rover.unproject(&centre).unwrap().direction).to_degrees();
    eprintln!("M2020: camera_vector vs the centre ray: {off_deg:.4}° (linear part), {fisheye_deg:.2}° (fisheye model)");
    assert!(off_deg < 0.05, "{off_deg}°");
    // What the previous importer did (4× downsampling inferred from the principal point) puts
    // another ray at the centre: the test tells the two apart.
    let downsampled = dataset::import::subframe_model(&p.model_rover, [1.0, 1.0], 4.0).unwrap();
    let wrong = linear(&downsampled).unproject(&centre).unwrap().direction;
    assert!(cv.angle(&wrong).to_degrees() > 30.0);
}

/// A synthetic full-resolution CAHVORE (fisheye) model of a 5152 × 3872 sensor, as the service
/// lists it, and metadata for an image cut from it.
const FULL_MODEL: &str = "(0.95,0.35,-1.89);(0.824195,0.0290508,0.565575);(2041.2,3032.24,1457.62);(-71.0941,9.0217,3538);(0.824089,0.0304646,0.565654);(0.000001736,0.0501396,-0.0171254);(-0.000000008,0.00000001,-0.000000029);2;0.0";

/// Writes `NAME-metadata.json` with `rect`, `scale` (and `dimension` when given) beside an
/// 8-bit PNG of `size`, in a fresh directory; returns the JSON's path.
fn constructed_m2020(name: &str, rect: [f64; 4], scale: f64, size: (usize, usize), dimension: Option<&str>) -> PathBuf {
    let dir = temp_dir(name);
    let id = "NLF_0100_0700000000_000ECM_N0010002NCAM00000_01_095J";
    let img = camera::GrayImage::from_fn(size.0, size.1, |i, j| ((i + 3 * j) % 200) as f32 / 255.0);
    img.write_png_u8(&dir.join(format!("{id}01.png"))).unwrap();
    let mut j = serde_json::json!({
        "sol": 100, "imageid": id, "date_taken_utc": "2021-06-01T12:00:00.000",
        "subframe_rect": rect, "scale_factor": scale, "instrument": "NAVCAM_LEFT",
        "mast_az": 10.0, "mast_el": -20.0, "site": 1, "drive": 2,
        "camera_model_type": "CAHVORE", "camera_model_component_list": FULL_MODEL,
    });
    if let Some(d) = dimension {
        j["dimension"] = serde_json::Value::String(d.to_owned());
    }
    let path = dir.join(format!("{id}01-metadata.json"));
    std::fs::write(&path, j.to_string()).unwrap();
    path
}

/// Points seen over the whole sensor (3 to 9 m away, within ~40° of the axis).
fn scene_points(full: &CameraModel) -> Vec<Vector3<f64>> {
    let mut pts = Vec::new();
    for &(x, y) in &[(100.0, 80.0), (2594.0, 1942.0), (5000.0, 3800.0), (1300.0, 3000.0), (4100.0, 500.0)] {
        let ray = full.unproject(&Point2::new(x, y)).unwrap();
        for t in [3.0, 9.0] {
            pts.push(ray.at(t));
        }
    }
    pts
}

/// Each case of `subframe_rect`/`scale_factor`: the carried model puts every point at
/// `p' = (p − (x0 − 1) − (s − 1)/2)/s` (and the same for lines), where `p` is where the
/// full-resolution model puts it. The `(s − 1)/2` follows from the JPL convention (coordinates
/// of pixel centres, 0 at the centre of the first pixel): an s × s binned pixel `i` averages the
/// sensor pixels `x0 − 1 + s·i … x0 − 1 + s·i + s − 1`, whose centre is at
/// `x0 − 1 + s·i + (s − 1)/2`. The expected values are computed from the full model only.
#[test]
fn m2020_full_frame_subframe_and_downsampled() {
    let full = dataset::import::parse_component_list("CAHVORE", FULL_MODEL, "t").unwrap();
    for (name, rect, s, size) in [
        ("m20-full", [1.0, 1.0, 5152.0, 3872.0], 1.0, (5152, 3872)),
        ("m20-tile", [1.0, 1.0, 1288.0, 968.0], 1.0, (1288, 968)),
        ("m20-sub", [1281.0, 969.0, 1288.0, 968.0], 1.0, (1288, 968)),
        ("m20-half", [1.0, 1.0, 5152.0, 3872.0], 2.0, (2576, 1936)),
        ("m20-quarter", [1.0, 1.0, 5152.0, 3872.0], 4.0, (1288, 968)),
        ("m20-sub-half", [2561.0, 1921.0, 2576.0, 1936.0], 2.0, (1288, 968)),
        // As the service gives a 2× downsampled Navcam tile: [2545, 1905, 2576, 1936], 1288 × 968.
        ("m20-service-half", [2545.0, 1905.0, 2576.0, 1936.0], 2.0, (1288, 968)),
        ("m20-eighth-odd", [1.0, 1.0, 5150.0, 3870.0], 8.0, (643, 483)),
    ] {
        let path = constructed_m2020(name, rect, s, size, Some(&format!("({},{})", size.0, size.1)));
        let p = read_m2020_json(&path).unwrap();
        assert_eq!((p.raster.width, p.raster.height), size, "{name}");
        assert!(p.notes.is_empty(), "{name}: {:?}", p.notes);
        for x in scene_points(&full) {
            let q = full.project(&x).unwrap();
            let want = Point2::new(
                (q.x - (rect[0] - 1.0) - (s - 1.0) / 2.0) / s,
                (q.y - (rect[1] - 1.0) - (s - 1.0) / 2.0) / s,
            );
            let got = p.model_rover.project(&x).unwrap();
            assert!((got - want).norm() < 1e-9, "{name}: {got} vs {want}");
        }
        // The pixel-centre convention itself: the centre of binned pixel (i, j) sees what the
        // full-resolution model sees at sensor (x0 − 1 + s·i + (s − 1)/2, …).
        for (i, j) in [(0.0, 0.0), (10.0, 7.0), (size.0 as f64 - 1.0, size.1 as f64 - 1.0)] {
            let sensor = Point2::new(rect[0] - 1.0 + s * i + (s - 1.0) / 2.0, rect[1] - 1.0 + s * j + (s - 1.0) / 2.0);
            let x = full.unproject(&sensor).unwrap().at(5.0);
            let got = p.model_rover.project(&x).unwrap();
            assert!((got - Point2::new(i, j)).norm() < 1e-6, "{name}: pixel ({i}, {j}) → {got}");
        }
    }
}

/// JPL's cmod_cahvore_3d_to_2d (Gennery 2006), written out with `A` and `O` as given: Newton on
/// the incidence angle from `atan(λ/ζ)`, then `p'' = (λ/χ)·O + (1 + μ)·λ⃗`, `x = p''·H / p''·A`.
fn jpl_cahvore(m: &camera::Cahvore, p: &Vector3<f64>) -> Point2<f64> {
    let (o, r, e, l) = (m.o, m.r, m.e, m.kind.linearity());
    let pc = p - m.c;
    let zetap = pc.dot(&o);
    let lambdap3 = pc - zetap * o;
    let lambdap = lambdap3.norm();
    let chip = lambdap / zetap;
    let pp = if chip < 1e-8 {
        pc
    } else {
        let mut theta = chip.atan();
        for _ in 0..100 {
            let (st, ct) = theta.sin_cos();
            let (t2, t3, t4) = (theta * theta, theta * theta * theta, theta * theta * theta * theta);
            let poly = e[0] + e[1] * t2 + e[2] * t4;
            let upsilon =
                zetap * ct + lambdap * st - (1.0 - ct) * poly - (theta - st) * (2.0 * e[1] * theta + 4.0 * e[2] * t3);
            let dtheta = (zetap * st - lambdap * ct - (theta - st) * poly) / upsilon;
            theta -= dtheta;
            if dtheta.abs() < 1e-15 {
                break;
            }
        }
        let chi = if l < -1e-15 {
            (l * theta).sin() / l
        } else if l > 1e-15 {
            (l * theta).tan() / l
        } else {
            theta
        };
        let (chi2, chi4) = (chi * chi, chi * chi * chi * chi);
        let mu = r[0] + r[1] * chi2 + r[2] * chi4;
        (lambdap / chi) * o + (1.0 + mu) * lambdap3
    };
    Point2::new(pp.dot(&m.h) / pp.dot(&m.a), pp.dot(&m.v) / pp.dot(&m.a))
}

/// JPL's cmod_cahvor_3d_to_2d (Gennery 2001) with `A` and `O` as given.
fn jpl_cahvor(c: &[Vector3<f64>; 6], p: &Vector3<f64>) -> Point2<f64> {
    let [cc, a, h, v, o, r] = c;
    let pc = p - cc;
    let omega = pc.dot(o);
    let lambda = pc - omega * o;
    let tau = lambda.dot(&lambda) / (omega * omega);
    let mu = r[0] + r[1] * tau + r[2] * tau * tau;
    let pp = pc + mu * lambda;
    Point2::new(pp.dot(h) / pp.dot(a), pp.dot(v) / pp.dot(a))
}

/// Numbers of `(x,y,z)` text.
fn triple(text: &str) -> Vector3<f64> {
    let v: Vec<f64> =
        text.trim().trim_matches(|c| c == '(' || c == ')').split(',').map(|x| x.trim().parse().unwrap()).collect();
    Vector3::new(v[0], v[1], v[2])
}

/// Points over a `w × h` image through `model`, 1, 5 and 50 m along the rays.
fn field_points(model: &CameraModel, w: f64, h: f64) -> Vec<Vector3<f64>> {
    let mut pts = Vec::new();
    for i in 0..=8 {
        for j in 0..=8 {
            let px = Point2::new(i as f64 / 8.0 * (w - 1.0), j as f64 / 8.0 * (h - 1.0));
            let ray = model.unproject(&px).unwrap();
            pts.extend([1.0, 5.0, 50.0].map(|t| ray.at(t)));
        }
    }
    pts
}

/// Every imported real model projects as JPL's arithmetic (written out above, on the components
/// read here from the label and the JSON text) to 1e-3 px — with A as printed. Normalising A, as
/// the importer did, is off by up to 0.011 px and fails.
#[test]
fn real_models_project_as_jpl_cmod_does() {
    let Some(d) = data() else { return };
    // MSL: MODEL_COMPONENT_1..6 of the label, in ROVER_NAV_FRAME as the product's model.
    let text = label_text(&d);
    let comp = |k: usize| -> Vector3<f64> {
        let key = format!("MODEL_COMPONENT_{k} ");
        let line = text.lines().find(|l| l.trim_start().starts_with(&key)).unwrap();
        triple(line.split('=').nth(1).unwrap())
    };
    let label = [comp(1), comp(2), comp(3), comp(4), comp(5), comp(6)];
    let msl = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let CameraModel::Cahvor(mc) = msl.model_rover else { panic!() };
    let mut worst = (0.0f64, 0.0f64);
    for p in field_points(&msl.model_rover, 1024.0, 1024.0) {
        let want = jpl_cahvor(&label, &p);
        worst.0 = worst.0.max((msl.model_rover.project(&p).unwrap() - want).norm());
        let normalised = camera::Cahvor { a: mc.a.normalize(), ..mc };
        worst.1 = worst.1.max((normalised.project(&p).unwrap() - want).norm());
    }
    eprintln!("MSL Navcam CAHVOR vs JPL arithmetic: {:.2e} px (A normalised: {:.2e} px)", worst.0, worst.1);
    assert!(worst.0 < 1e-3 && worst.1 > 5e-3, "{worst:?}");
    // M2020: the component list of the JSON, over the whole 5120 × 3840 sensor.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join(format!("{M2020}-metadata.json"))).unwrap()).unwrap();
    let parts: Vec<&str> = json["camera_model_component_list"].as_str().unwrap().split(';').collect();
    let m = read_m2020_json(&d.join(format!("{M2020}-metadata.json"))).unwrap();
    let CameraModel::Cahvore(ours) = m.model_rover else { panic!() };
    let listed = camera::Cahvore {
        c: triple(parts[0]),
        a: triple(parts[1]),
        h: triple(parts[2]),
        v: triple(parts[3]),
        o: triple(parts[4]),
        r: triple(parts[5]),
        e: triple(parts[6]),
        kind: CahvoreType::Fisheye,
    };
    assert_eq!(parts[7].trim(), "2");
    let mut worst = (0.0f64, 0.0f64);
    for p in field_points(&m.model_rover, 5120.0, 3840.0) {
        let want = jpl_cahvore(&listed, &p);
        worst.0 = worst.0.max((m.model_rover.project(&p).unwrap() - want).norm());
        let normalised = camera::Cahvore { a: ours.a.normalize(), ..ours };
        worst.1 = worst.1.max((normalised.project(&p).unwrap() - want).norm());
    }
    eprintln!("M2020 Navcam CAHVORE vs JPL arithmetic: {:.2e} px (A normalised: {:.2e} px)", worst.0, worst.1);
    assert!(worst.0 < 1e-3 && worst.1 > 5e-3, "{worst:?}");
}

/// The real sol-670 model's component list with `H`, `V` carried to a subframe starting at sensor
/// pixel `first`, downsampled by `s` (what the service would list if it gave the model in the
/// delivered grid), printed at full precision.
fn delivered_list(full: &CameraModel, list: &str, first: [f64; 2], s: f64) -> String {
    let CameraModel::Cahvore(m) = dataset::import::subframe_model(full, first, s).unwrap() else { panic!() };
    let mut parts: Vec<String> = list.split(';').map(str::to_owned).collect();
    parts[2] = format!("({},{},{})", m.h.x, m.h.y, m.h.z);
    parts[3] = format!("({},{},{})", m.v.x, m.v.y, m.v.z);
    parts.join(";")
}

/// Metadata for a `size` PNG with `list` as the model.
fn constructed_with_list(
    name: &str,
    list: &str,
    instrument: &str,
    rect: [f64; 4],
    s: f64,
    size: (usize, usize),
) -> PathBuf {
    let path = constructed_m2020(name, rect, s, size, None);
    let mut j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    j["camera_model_component_list"] = serde_json::Value::String(list.to_owned());
    j["instrument"] = serde_json::Value::String(instrument.to_owned());
    std::fs::write(&path, j.to_string()).unwrap();
    path
}

/// The issue's product: scale_factor 2, subframe_rect [2545, 1, 2576, 1936] (the right half of the
/// sensor, 1288 × 968). Its model given in either grid — the real full-resolution model, or that
/// model carried to the image (scales ≈ 1479 px, principal point ≈ (25, 971)) — imports to a model
/// that puts every point where JPL's arithmetic on the full model, carried by
/// `p' = (p − (first − 1) − (s − 1)/2)/s`, puts it, to 1e-3 px. Carrying the delivered model
/// again (the previous importer) is off by over a thousand pixels. Numbers that fit neither grid,
/// or both, and cameras of unknown figures are errors.
#[test]
fn m2020_model_in_the_sensor_or_the_delivered_grid() {
    use dataset::import::ModelGrid;
    let Some(d) = data() else { return };
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join(format!("{M2020}-metadata.json"))).unwrap()).unwrap();
    let list = json["camera_model_component_list"].as_str().unwrap().to_owned();
    let full = dataset::import::parse_component_list("CAHVORE", &list, "t").unwrap();
    let CameraModel::Cahvore(full_m) = full else { panic!() };
    let (rect, s) = ([2545.0, 1.0, 2576.0, 1936.0], 2.0);
    let first = [rect[0], rect[1]];
    let delivered = delivered_list(&full, &list, first, s);
    let info = dataset::import::parse_component_list("CAHVORE", &delivered, "t").unwrap().cahv_info().unwrap();
    eprintln!(
        "delivered-grid model: scales {:.1}, {:.1} px, principal point ({:.1}, {:.1})",
        info.hs, info.vs, info.hc, info.vc
    );
    // Points over the right half of the sensor, from the full model.
    let mut pts = Vec::new();
    for i in 0..=6 {
        for j in 0..=6 {
            let px = Point2::new(2544.0 + i as f64 / 6.0 * 2575.0, j as f64 / 6.0 * 1935.0);
            let ray = full.unproject(&px).unwrap();
            pts.extend([1.5, 20.0].map(|t| ray.at(t)));
        }
    }
    let truth = |p: &Vector3<f64>| {
        let q = jpl_cahvore(&full_m, p);
        Point2::new((q.x - (first[0] - 1.0) - (s - 1.0) / 2.0) / s, (q.y - (first[1] - 1.0) - (s - 1.0) / 2.0) / s)
    };
    for (name, l, grid) in
        [("m20-right-sensor", &list, ModelGrid::Sensor), ("m20-right-delivered", &delivered, ModelGrid::Delivered)]
    {
        let path = constructed_with_list(name, l, "NAVCAM_LEFT", rect, s, (1288, 968));
        let p = read_m2020_json(&path).unwrap();
        let g = p.model_grid.unwrap();
        assert_eq!(g.grid, grid, "{name}: {}", g.describe());
        eprintln!("{name}: {}", g.describe());
        assert!(p.notes.is_empty(), "{name}: {:?}", p.notes);
        let mut worst = 0.0f64;
        let mut worst_again = 0.0f64;
        for x in &pts {
            worst = worst.max((p.model_rover.project(x).unwrap() - truth(x)).norm());
            if grid == ModelGrid::Delivered {
                // The previous importer carried every model by the rectangle and the scale.
                let again = dataset::import::subframe_model(&p.model_rover, first, s).unwrap();
                worst_again = worst_again.max((again.project(x).unwrap() - truth(x)).norm());
            }
        }
        eprintln!("{name}: {worst:.2e} px from JPL's arithmetic (carried again: {worst_again:.0} px)");
        assert!(worst < 1e-3, "{name}: {worst}");
        if grid == ModelGrid::Delivered {
            assert!(worst_again > 1000.0, "{worst_again}");
        }
    }
    // Numbers that fit neither: a model downsampled 4× in a product that says 2×; the delivered
    // model in a product that says it starts at the sensor's origin; a camera of unknown figures.
    // And both: a scale-1 subframe 32 px from the origin, whose two readings differ by 32 px.
    let quarter = delivered_list(&full, &list, first, 4.0);
    let shifted = delivered_list(&full, &list, [33.0, 1.0], 1.0);
    for (name, l, instrument, rect, s, size, what) in [
        ("m20-neither-scale", &quarter, "NAVCAM_LEFT", rect, 2.0, (1288, 968), "neither"),
        ("m20-neither-origin", &delivered, "NAVCAM_LEFT", [1.0, 1.0, 2576.0, 1936.0], 2.0, (1288, 968), "neither"),
        ("m20-unknown-camera", &delivered, "SHERLOC_WATSON", rect, 2.0, (1288, 968), "not a camera"),
        ("m20-both", &shifted, "NAVCAM_LEFT", [33.0, 1.0, 1288.0, 968.0], 1.0, (1288, 968), "both"),
    ] {
        let path = constructed_with_list(name, l, instrument, rect, s, size);
        match read_m2020_json(&path) {
            Err(e @ ImportError::ModelGridUnknown { .. }) => {
                let msg = e.to_string();
                eprintln!("{name}: {msg}");
                assert!(msg.contains(what) && msg.contains("camera_model_component_list"), "{name}: {msg}");
            }
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn m2020_sizes_that_disagree_are_named() {
    // A 4× downsampled full frame whose PNG is the full size, a rectangle in downsampled pixels
    // (what the previous importer guessed at), a non-integer and an excessive scale, a
    // `dimension` that is not the PNG's.
    for (name, rect, s, size, dim, keyword) in [
        ("m20-bad-size", [1.0, 1.0, 5152.0, 3872.0], 4.0, (5152, 3872), None, "subframe_rect"),
        ("m20-bad-rect", [1.0, 1.0, 1288.0, 968.0], 4.0, (1288, 968), None, "subframe_rect"),
        ("m20-bad-scale", [1.0, 1.0, 1288.0, 968.0], 1.5, (858, 645), None, "scale_factor"),
        ("m20-big-scale", [1.0, 1.0, 5152.0, 3872.0], 32.0, (161, 121), None, "scale_factor"),
        ("m20-bad-dim", [1.0, 1.0, 1288.0, 968.0], 1.0, (1288, 968), Some("(1280,960)"), "dimension"),
        ("m20-zero-rect", [0.0, 1.0, 1288.0, 968.0], 1.0, (1288, 968), None, "subframe_rect"),
        ("m20-frac-rect", [1.5, 1.0, 1288.0, 968.0], 1.0, (1288, 968), None, "subframe_rect"),
    ] {
        let path = constructed_m2020(name, rect, s, size, dim);
        match read_m2020_json(&path) {
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.contains(keyword) && msg.contains("-metadata.json"), "{name}: {msg}");
            }
            Ok(_) => panic!("{name}: read although {keyword} is wrong"),
        }
    }
}

/// Unproject every `step`-th pixel (borders included), take the point 7 m along the ray,
/// project it back: the largest error, pixels.
fn round_trip_max_px(model: &CameraModel, size: ImageSize, step: usize) -> f64 {
    let mut worst = 0.0f64;
    let xs: Vec<f64> = (0..size.width)
        .step_by(step)
        .chain([size.width - 1])
        .map(|v| v as f64)
        .chain([-0.5, size.width as f64 - 0.5])
        .collect();
    let ys: Vec<f64> = (0..size.height)
        .step_by(step)
        .chain([size.height - 1])
        .map(|v| v as f64)
        .chain([-0.5, size.height as f64 - 0.5])
        .collect();
    for &y in &ys {
        for &x in &xs {
            let px = Point2::new(x, y);
            let ray = model.unproject(&px).unwrap();
            let back = model.project(&ray.at(7.0)).unwrap();
            worst = worst.max((back - px).norm());
        }
    }
    worst
}

#[test]
fn round_trips_on_the_real_models() {
    let Some(d) = data() else { return };
    let msl = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let e = round_trip_max_px(&msl.model_rover, ImageSize::new(1024, 1024), 16);
    eprintln!("MSL Navcam CAHVOR: max round-trip error {e:.3e} px");
    assert!(e < 1e-6, "{e}");
    let m = read_m2020_json(&d.join(format!("{M2020}-metadata.json"))).unwrap();
    let e = round_trip_max_px(&m.model_rover, ImageSize::new(1288, 968), 16);
    eprintln!("M2020 Navcam CAHVORE (fisheye), the 1288 × 968 tile: max round-trip error {e:.3e} px");
    assert!(e < 1e-6, "{e}");
    // The tile's model is the full-resolution model (scale 1 at (1, 1)): over the whole
    // 5152 × 3872 sensor (4 × 4 tiles), to the corners of the fisheye field.
    let e = round_trip_max_px(&m.model_rover, ImageSize::new(5152, 3872), 64);
    let fov = m.model_rover.field_of_view(ImageSize::new(5152, 3872)).unwrap();
    eprintln!(
        "M2020 Navcam CAHVORE (fisheye), the whole sensor ({:.1}° × {:.1}°): max round-trip error {e:.3e} px",
        fov.horizontal_rad.to_degrees(),
        fov.vertical_rad.to_degrees()
    );
    assert!(e < 1e-6, "{e}");
    // The published Navcam field (Maki et al. 2020: 96° × 73°) is that of the whole sensor.
    assert!((fov.horizontal_rad.to_degrees() - 96.0).abs() < 2.0 && (fov.vertical_rad.to_degrees() - 73.0).abs() < 2.0);
}

#[test]
fn import_writes_a_dataset_and_reports_the_rest() {
    let Some(d) = data() else { return };
    let out = temp_dir("msl").join("dataset");
    let bad = temp_dir("msl-bad").join("broken.LBL");
    std::fs::write(&bad, "PDS_VERSION_ID = PDS3\nRECORD_BYTES = 2048\n^IMAGE = 3\n").unwrap();
    let files = vec![
        d.join(format!("{MSL}.LBL")),
        d.join(format!("{MSL}.IMG")),
        bad.clone(),
        d.join(format!("{M2020}-metadata.json")),
    ];
    let report = import_products(&files, &out, &ImportConfig::default()).unwrap();
    assert_eq!(report.imported, vec![MSL.to_owned()]);
    assert_eq!(report.failed.len(), 2, "{:?}", report.failed);
    let msg: Vec<String> = report.failed.iter().map(|(_, e)| e.to_string()).collect();
    assert!(msg[0].contains("broken.LBL") && msg[0].contains("END"), "{}", msg[0]);
    assert!(msg[1].contains("INSTRUMENT_HOST_ID") && msg[1].contains("M2020"), "{}", msg[1]);
    let ds = Dataset::load(&out).unwrap();
    let m = &ds.manifest;
    assert_eq!(m.mission, "MSL");
    assert_eq!(m.images.len(), 1);
    let img = &m.images[0];
    assert_eq!((img.sol, img.site, img.drive), (3423, 93, 3408));
    assert_eq!(img.telemetry_pose.unwrap().position_m, [151.271, -156.017, 22.3253]);
    assert_eq!(m.cameras[0].width, 1024);
    // The PNG keeps the DNs.
    let png = camera::GrayImage::read_png(&out.join(&img.file)).unwrap();
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    for k in [0, 1000, 524_287, 1_048_575] {
        assert_eq!((png.data()[k] * 65535.0).round(), p.raster.data[k].max(0.0));
    }

    let out2 = temp_dir("m2020").join("dataset");
    let r2 = import_products(&[d.join(format!("{M2020}-metadata.json"))], &out2, &ImportConfig::default()).unwrap();
    assert!(r2.failed.is_empty());
    let ds2 = Dataset::load(&out2).unwrap();
    assert_eq!(ds2.manifest.mission, "M2020");
    assert_eq!(ds2.manifest.images[0].mast_az_el_deg, Some([1.19218, -33.9935]));
}

#[test]
fn stereo_partners_from_product_ids() {
    let Some(d) = data() else { return };
    let right = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let mut left = right.clone();
    left.id = MSL.replacen("NRB", "NLB", 1);
    left.eye = Eye::Left;
    let mut other_time = left.clone();
    other_time.id = left.id.replace("701384494", "701384500");
    other_time.tdb_s += 6.0;
    let products = vec![other_time, right, left];
    assert_eq!(stereo_pairs(&products), vec![(2, 1)]);
}

/// The real label and samples rewritten as other PDS3 layouts: LSB integers at a byte pointer,
/// big-endian IEEE reals in a file named alone, 8-bit samples after an attached label with a
/// record pointer and line prefix bytes.
#[test]
fn other_sample_types_and_pointers_decode_the_same_pixels() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let dn: Vec<i16> = p.raster.data.iter().map(|&v| v as i16).collect();
    let pointer = format!("(\"{MSL}.IMG\"\r\n                                     ,25)");
    assert!(text.contains(&pointer));
    // The rewritten files are not of 2048-byte records: RECORD_TYPE says so.
    let fixed = "RECORD_TYPE                       = FIXED_LENGTH";
    assert!(text.contains(fixed));
    let with = |pointer_value: &str, sample_type: &str, bits: u32, extra: &str| {
        text.replacen(fixed, "RECORD_TYPE                       = UNDEFINED", 1)
            .replacen(&pointer, pointer_value, 1)
            .replacen(
                "SAMPLE_TYPE                     = MSB_INTEGER",
                &format!("SAMPLE_TYPE                     = {sample_type}{extra}"),
                1,
            )
            .replacen("SAMPLE_BITS                     = 16", &format!("SAMPLE_BITS                     = {bits}"), 1)
    };
    let dir = temp_dir("layouts");

    // LSB 16-bit integers at byte 1001 (1-based) of a data file.
    let mut bytes = vec![0u8; 1000];
    bytes.extend(dn.iter().flat_map(|v| v.to_le_bytes()));
    std::fs::write(dir.join("LSB.DAT"), &bytes).unwrap();
    std::fs::write(dir.join("lsb.lbl"), with("(\"LSB.DAT\", 1001 <BYTES>)", "LSB_INTEGER", 16, "")).unwrap();
    let q = read_pds3(&dir.join("lsb.lbl")).unwrap();
    assert!(q.raster.data == p.raster.data);

    // Big-endian 32-bit reals, the file named alone (offset 0).
    let reals: Vec<u8> = p.raster.data.iter().flat_map(|v| (v * 0.25).to_be_bytes()).collect();
    std::fs::write(dir.join("REAL.DAT"), &reals).unwrap();
    std::fs::write(dir.join("real.lbl"), with("\"REAL.DAT\"", "IEEE_REAL", 32, "")).unwrap();
    let q = read_pds3(&dir.join("real.lbl")).unwrap();
    assert!(q.raster.float && q.raster.data.iter().zip(&p.raster.data).all(|(a, b)| *a == b * 0.25));

    // 8-bit samples with 3 prefix bytes per line, after an attached label, at record 30.
    let label = with("30", "UNSIGNED_INTEGER", 8, "\r\n  LINE_PREFIX_BYTES               = 3");
    let mut attached = label.into_bytes();
    assert!(attached.len() < 29 * 2048);
    attached.resize(29 * 2048, b' ');
    let small: Vec<u8> = dn.iter().map(|&v| (v.max(0) / 16).min(255) as u8).collect();
    for line in small.chunks(1024) {
        attached.extend([7, 7, 7]);
        attached.extend(line);
    }
    std::fs::write(dir.join("EIGHT.IMG"), &attached).unwrap();
    let q = read_pds3(&dir.join("EIGHT.IMG")).unwrap();
    assert_eq!(q.raster.bits, 8);
    assert!(q.raster.data.iter().zip(&small).all(|(a, b)| *a == f32::from(*b)));

    // The 8-bit product beside the 16-bit one of the same camera and size, as another product:
    // two camera records, each of its depth, and a dataset that validates.
    let key = format!("PRODUCT_ID                        = \"{MSL}\"");
    let at = attached.windows(key.len()).position(|w| w == key.as_bytes()).unwrap();
    let mut renamed = attached.clone();
    let new_id = format!("PRODUCT_ID                        = \"{}8\"", &MSL[..MSL.len() - 1]);
    renamed[at..at + key.len()].copy_from_slice(new_id.as_bytes());
    std::fs::write(dir.join("EIGHT2.IMG"), &renamed).unwrap();
    let out = dir.join("dataset");
    let report =
        import_products(&[d.join(format!("{MSL}.LBL")), dir.join("EIGHT2.IMG")], &out, &ImportConfig::default())
            .unwrap();
    assert_eq!(report.imported.len(), 2, "{:?}", report.failed);
    let ds = Dataset::load(&out).unwrap();
    let mut bits: Vec<u8> = ds.manifest.cameras.iter().map(|c| c.bits).collect();
    bits.sort_unstable();
    assert_eq!(bits, vec![8, 16]);
}

/// A model given in SITE_FRAME (and LOCAL_LEVEL_FRAME) is carried back to the rover frame by the
/// label's rover pose.
#[test]
fn models_in_the_site_frame_come_back_to_the_rover_frame() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let t_site_rover = p.telemetry_pose.unwrap().to_isometry();
    let dir = temp_dir("site-frame");
    for (frame, t) in [
        ("SITE_FRAME", t_site_rover),
        (
            "LOCAL_LEVEL_FRAME",
            nalgebra::Isometry3::from_parts(nalgebra::Translation3::identity(), t_site_rover.rotation),
        ),
    ] {
        let CameraModel::Cahvor(m) = p.model_rover.transformed(&t) else { panic!() };
        let mut label = text.clone();
        for (k, v) in [m.c, m.a, m.h, m.v, m.o, m.r].iter().enumerate() {
            let key = format!("MODEL_COMPONENT_{}", k + 1);
            let start = label.find(&key).unwrap();
            let end = start + label[start..].find('\n').unwrap();
            label.replace_range(start..end, &format!("{key} = ({}, {}, {})\r", v.x, v.y, v.z));
        }
        let label = label.replacen(
            "REFERENCE_COORD_SYSTEM_NAME     = \"ROVER_NAV_FRAME\"",
            &format!("REFERENCE_COORD_SYSTEM_NAME     = \"{frame}\""),
            1,
        );
        let q = read_modified_label(&dir, &label).unwrap();
        assert_eq!(q.model_frame, frame);
        let x = Vector3::new(4.0, 1.0, 0.5);
        let e = (q.model_rover.project(&x).unwrap() - p.model_rover.project(&x).unwrap()).norm();
        assert!(e < 1e-6, "{frame}: {e} px");
        // A frame that no group of the label carries to the rover frame is refused, naming the
        // file, the keyword and the frame.
        let other = label.replacen(&format!("\"{frame}\""), "\"PMA_FRAME\"", 1);
        let msg = read_modified_label(&dir, &other).unwrap_err().to_string();
        assert!(
            msg.contains(&format!("{MSL}.LBL"))
                && msg.contains("GEOMETRIC_CAMERA_MODEL_PARMS.REFERENCE_COORD_SYSTEM_NAME")
                && msg.contains("PMA_FRAME"),
            "{msg}"
        );
    }
}

#[test]
fn a_label_without_its_data_gives_its_camera() {
    let Some(d) = data() else { return };
    let dir = temp_dir("alone");
    let lbl = dir.join(format!("{MSL}.LBL"));
    std::fs::write(&lbl, label_text(&d)).unwrap();
    let p = read_pds3_with(&lbl, Pixels::SizeOnly).unwrap();
    assert_eq!((p.raster.width, p.raster.height, p.raster.data.len()), (1024, 1024, 0));
    assert_eq!(p.model_rover, read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap().model_rover);
    expect_keyword(read_pds3(&lbl), "^IMAGE");
    match import_products(&[lbl], &dir.join("dataset"), &ImportConfig::default()) {
        Err(e @ ImportError::NothingImported { .. }) => assert!(e.to_string().contains("^IMAGE"), "{e}"),
        other => panic!("{other:?}"),
    }
}

/// The detached and the attached label of one product import it once; another product under the
/// same id (here another model) is named, not silently dropped.
#[test]
fn a_second_product_under_the_same_id_is_named() {
    let Some(d) = data() else { return };
    let dir = temp_dir("same-id");
    let other = label_text(&d).replacen("(622.104,1100.34,388.488)", "(622.104,1100.34,390.0)", 1);
    read_modified_label(&dir, &other).unwrap();
    let files = [d.join(format!("{MSL}.LBL")), d.join(format!("{MSL}.IMG")), dir.join(format!("{MSL}.LBL"))];
    let report = import_products(&files, &dir.join("dataset"), &ImportConfig::default()).unwrap();
    assert_eq!(report.imported.len(), 1);
    assert_eq!(report.failed.len(), 1, "{:?}", report.failed);
    let msg = report.failed[0].1.to_string();
    assert!(msg.contains("PRODUCT_ID") && msg.contains(&dir.display().to_string()), "{msg}");
}

#[test]
fn import_pairs_left_and_right() {
    let Some(d) = data() else { return };
    // A left image made from the right one's label: the same sequence and time, the other eye.
    let dir = temp_dir("pair");
    let text = label_text(&d);
    let left_id = MSL.replacen("NRB", "NLB", 1);
    let left = text
        .replace(
            &format!("PRODUCT_ID                        = \"{MSL}\""),
            &format!("PRODUCT_ID                        = \"{left_id}\""),
        )
        .replace("FRAME_ID                          = \"RIGHT\"", "FRAME_ID                          = \"LEFT\"")
        .replace("\"NAV_RIGHT_B\"", "\"NAV_LEFT_B\"");
    assert_ne!(left, text);
    read_modified_label(&dir, &left).unwrap();
    let left_label = dir.join(format!("{left_id}.LBL"));
    std::fs::rename(dir.join(format!("{MSL}.LBL")), &left_label).unwrap();
    let out = dir.join("dataset");
    let report = import_products(&[d.join(format!("{MSL}.LBL")), left_label], &out, &ImportConfig::default()).unwrap();
    assert_eq!(report.pairs, vec![(left_id.clone(), MSL.to_owned())]);
    let ds = Dataset::load(&out).unwrap();
    let by_id = |id: &str| ds.manifest.images.iter().find(|i| i.id == id).unwrap();
    assert_eq!(by_id(&left_id).stereo_partner.as_deref(), Some(MSL));
    assert_eq!(by_id(MSL).stereo_partner.as_deref(), Some(left_id.as_str()));
    assert_eq!(ds.manifest.cameras.len(), 2);
}

fn expect_keyword(r: Result<Product, ImportError>, keyword: &str) {
    match r {
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains(keyword), "{msg:?} does not name {keyword}");
        }
        Ok(p) => panic!("read {} although {keyword} is broken", p.id),
    }
}

#[test]
fn malformed_labels_name_the_keyword() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let dir = temp_dir("malformed");
    // Truncated: in the middle of the camera-model group.
    let cut = text.find("MODEL_COMPONENT_4").unwrap();
    expect_keyword(read_modified_label(&dir, &text[..cut]), "GEOMETRIC_CAMERA_MODEL_PARMS");
    // Truncated inside a vector.
    let cut = text.find("(0.953081").unwrap() + 4;
    expect_keyword(read_modified_label(&dir, &text[..cut]), "MODEL_COMPONENT_1");
    // Wrong pointer: past the end of the data, and to a missing file.
    let wrong = text.replacen(",25)", ",2000)", 1);
    expect_keyword(read_modified_label(&dir, &wrong), "^IMAGE");
    let wrong =
        text.replacen(&format!("\"{MSL}.IMG\"\r\n                                     ,25)"), "\"NOPE.IMG\", 25)", 1);
    assert_ne!(wrong, text);
    expect_keyword(read_modified_label(&dir, &wrong), "^IMAGE");
    // Missing model.
    let start = text.find("GROUP                             = GEOMETRIC_CAMERA_MODEL_PARMS").unwrap();
    let end = text.find("END_GROUP                         = GEOMETRIC_CAMERA_MODEL_PARMS").unwrap() + 66;
    let missing = format!("{}{}", &text[..start], &text[end..]);
    expect_keyword(read_modified_label(&dir, &missing), "GEOMETRIC_CAMERA_MODEL");
    // Unknown model type.
    let unknown =
        text.replacen("MODEL_TYPE                      = CAHVOR", "MODEL_TYPE                      = PSPH", 1);
    expect_keyword(read_modified_label(&dir, &unknown), "MODEL_TYPE");
    // A component that is missing, and one that is not a vector.
    let gone = text.replacen("MODEL_COMPONENT_6 ", "MODEL_COMPONENT_X ", 1);
    expect_keyword(read_modified_label(&dir, &gone), "MODEL_COMPONENT_6");
    let scalar = text.replacen("(622.104,1100.34,388.488)", "622.104", 1);
    expect_keyword(read_modified_label(&dir, &scalar), "MODEL_COMPONENT_3");
    // A bad quaternion and a bad sample type.
    let q = text.replacen("(0.253056,-0.103284,-0.00171674,0.961921)", "(2.0,0.0,0.0,0.0)", 1);
    expect_keyword(read_modified_label(&dir, &q), "ORIGIN_ROTATION_QUATERNION");
    let st = text.replacen("SAMPLE_BITS                     = 16", "SAMPLE_BITS                     = 12", 1);
    expect_keyword(read_modified_label(&dir, &st), "SAMPLE_TYPE");
    // A metadata JSON without its model.
    let json = std::fs::read_to_string(d.join(format!("{M2020}-metadata.json"))).unwrap();
    let jdir = temp_dir("malformed-json");
    std::os::unix::fs::symlink(d.join(format!("{M2020}.png")), jdir.join(format!("{M2020}.png"))).unwrap();
    let path = jdir.join(format!("{M2020}-metadata.json"));
    std::fs::write(&path, json.replace("camera_model_component_list", "no_model")).unwrap();
    expect_keyword(read_m2020_json(&path), "camera_model_component_list");
    std::fs::write(&path, json.replace("\"CAHVORE\"", "\"PSPH\"")).unwrap();
    expect_keyword(read_m2020_json(&path), "camera_model_type");
    std::fs::write(&path, json.replace("1288.0", "1000.0")).unwrap();
    expect_keyword(read_m2020_json(&path), "subframe_rect");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn parser_never_panics_on_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..2000)) {
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse_label(&text, "fuzz");
        let _ = dataset::import::pvl::parse_vicar(&text, "fuzz");
    }

    #[test]
    fn component_lists_never_panic(kind in "CAHV|CAHVOR|CAHVORE|X", list in "[-(),;0-9.e ]{0,120}") {
        let _ = dataset::import::parse_component_list(&kind, &list, "fuzz");
    }

    #[test]
    fn parser_never_panics_on_pvl_like_text(text in "[A-Z_=(){}<>,\"'/* \n0-9.:^-]{0,400}") {
        let _ = parse_label(&text, "fuzz");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]

    /// Mutated real metadata JSON read end to end: an error or a product, never a panic.
    #[test]
    fn mutated_real_json_never_panics(edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let Some(d) = data() else { return Ok(()) };
        let mut bytes = std::fs::read(d.join(format!("{M2020}-metadata.json"))).unwrap();
        for (at, b) in edits {
            let k = at.index(bytes.len());
            bytes[k] = b" 0123456789.,;()[]{}\"-e"[usize::from(b) % 21];
        }
        let dir = std::env::temp_dir().join(format!("roverloc-import-fuzz-json-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let png = dir.join(format!("{M2020}.png"));
        if !png.exists() {
            std::os::unix::fs::symlink(d.join(format!("{M2020}.png")), &png).unwrap();
        }
        let path = dir.join(format!("{M2020}-metadata.json"));
        std::fs::write(&path, &bytes).unwrap();
        let _ = read_m2020_json(&path);
    }

    /// Mutated real labels (bytes replaced, deleted, duplicated) read end to end: an error or a
    /// product, never a panic.
    #[test]
    fn mutated_real_labels_never_panic(edits in proptest::collection::vec((any::<prop::sample::Index>(), 0u8..3, any::<u8>()), 1..8)) {
        let Some(d) = data() else { return Ok(()) };
        let mut bytes = label_text(&d).into_bytes();
        for (at, kind, b) in edits {
            let k = at.index(bytes.len().max(1));
            match kind {
                0 => { if k < bytes.len() { bytes[k] = b } }
                1 => { if k < bytes.len() { bytes.remove(k); } }
                _ => { let end = (k + 40).min(bytes.len()); let chunk = bytes[k..end].to_vec(); bytes.splice(k..k, chunk); }
            }
        }
        let dir = std::env::temp_dir().join(format!("roverloc-import-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = read_modified_label(&dir, &String::from_utf8_lossy(&bytes));
    }
}

/// `ORIGIN_ROTATION_QUATERNION` is scalar first and rotates the child frame into the reference
/// frame (`p_reference = R(q)·p_child + offset`): checked on the real label against what the label
/// itself says elsewhere, so that the convention is not the test's own assumption.
#[test]
fn quaternion_convention_from_the_labels_own_geometry() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let label = parse_label(&text, "t").unwrap();
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let az_el = |v: &Vector3<f64>| {
        let v = v.normalize();
        (v.y.atan2(v.x).to_degrees().rem_euclid(360.0), (-v.z).asin().to_degrees())
    };
    let derived = |group: &str| {
        let g = label.find_block(&|n| n == group).unwrap();
        (
            g.value("INSTRUMENT_AZIMUTH").unwrap().as_f64().unwrap(),
            g.value("INSTRUMENT_ELEVATION").unwrap().as_f64().unwrap(),
        )
    };
    // The label's instrument pointing is the ray through the image centre, (511.5, 511.5) in the
    // JPL convention (0 at the centre of the first pixel): in the rover frame it agrees to the
    // label's digits, while the 1-based centre (512.5, 512.5) is 0.09° away.
    let centre_ray = |x: f64| p.model_rover.unproject(&Point2::new(x, x)).unwrap().direction;
    let (laz_r, lel_r) = derived("ROVER_DERIVED_GEOMETRY_PARMS");
    let miss = |(az, el): (f64, f64), (laz, lel): (f64, f64)| (az - laz).hypot(el - lel);
    let rover_miss = miss(az_el(&centre_ray(511.5)), (laz_r, lel_r));
    eprintln!(
        "rover-frame pointing: centre ray misses the label by {rover_miss:.4}° (1-based: {:.4}°)",
        miss(az_el(&centre_ray(512.5)), (laz_r, lel_r))
    );
    assert!(rover_miss < 0.005, "{rover_miss}");
    assert!(miss(az_el(&centre_ray(512.5)), (laz_r, lel_r)) > 0.03);
    // The same ray carried into the site frame by the telemetry pose lands on the label's
    // site-frame pointing; the other reading of the quaternion (its conjugate) misses by 50°.
    let t_site_rover = p.telemetry_pose.unwrap().to_isometry();
    let site = az_el(&(t_site_rover.rotation * centre_ray(511.5)));
    let (laz_s, lel_s) = derived("SITE_DERIVED_GEOMETRY_PARMS");
    eprintln!("site pointing: {site:?} from the pose; {laz_s}°, {lel_s}° in the label");
    assert!(miss(site, (laz_s, lel_s)) < 0.01, "{}", miss(site, (laz_s, lel_s)));
    let wrong = az_el(&(t_site_rover.rotation.inverse() * centre_ray(511.5)));
    assert!(miss(wrong, (laz_s, lel_s)) > 20.0);
    let a_rover = p.model_rover.linear_part().unwrap().a;
    // The RSM head frame (RSM_COORD_SYSTEM_PARMS, in ROVER_NAV_FRAME) read the same way puts the
    // right Navcam on the head's +Y side at half the 42.4 cm stereo baseline, looking along +X.
    let g = label.find_block(&|n| n == "RSM_COORD_SYSTEM_PARMS").unwrap();
    let t_rover_head = pose_of_group(g);
    let c_head = t_rover_head.inverse() * nalgebra::Point3::from(p.model_rover.centre());
    let a_head = t_rover_head.rotation.inverse() * a_rover;
    eprintln!("right Navcam in RSM_HEAD_FRAME: C = {c_head:?}, A = {a_head:?}");
    assert!((c_head.y - 0.212).abs() < 0.01, "{c_head:?}");
    assert!(a_head.angle(&Vector3::x()).to_degrees() < 0.5, "{a_head:?}");
}

/// `p_reference = R(q)·p_child + offset` of a coordinate-system group, written out in the test.
fn pose_of_group(g: &dataset::import::pvl::Block) -> nalgebra::Isometry3<f64> {
    let o = g.value("ORIGIN_OFFSET_VECTOR").unwrap().numbers().unwrap();
    let q = g.value("ORIGIN_ROTATION_QUATERNION").unwrap().numbers().unwrap();
    let r = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(o[0], o[1], o[2]), r)
}

/// The label with its camera model replaced by `model` in `frame`.
fn with_model(text: &str, model: &CameraModel, frame: &str) -> String {
    let CameraModel::Cahvor(m) = model else { panic!("{model:?}") };
    let mut label = text.to_owned();
    for (k, v) in [m.c, m.a, m.h, m.v, m.o, m.r].iter().enumerate() {
        let key = format!("MODEL_COMPONENT_{}", k + 1);
        let start = label.find(&key).unwrap();
        let end = start + label[start..].find('\n').unwrap();
        label.replace_range(start..end, &format!("{key} = ({:e}, {:e}, {:e})\r", v.x, v.y, v.z));
    }
    let named = "REFERENCE_COORD_SYSTEM_NAME     = \"ROVER_NAV_FRAME\"";
    assert!(label.contains(named));
    label.replacen(named, &format!("REFERENCE_COORD_SYSTEM_NAME     = \"{frame}\""), 1)
}

/// Models in the mast-head frames come back to the rover frame through the label's group for
/// that frame (MSL's `RSM_COORD_SYSTEM_PARMS`; a MER-style `PMA_COORDINATE_SYSTEM` with unquoted
/// symbols), and through a site frame one site back.
#[test]
fn models_in_mast_head_frames_come_back_to_the_rover_frame() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let label = parse_label(&text, "t").unwrap();
    let p = read_pds3(&d.join(format!("{MSL}.LBL"))).unwrap();
    let dir = temp_dir("head-frames");
    let x = [Vector3::new(4.0, 1.0, 0.5), Vector3::new(3.0, -2.0, 1.5)];
    let same = |q: &Product, what: &str| {
        for x in &x {
            let e = (q.model_rover.project(x).unwrap() - p.model_rover.project(x).unwrap()).norm();
            assert!(e < 1e-6, "{what}: {e} px");
        }
    };
    // RSM_HEAD_FRAME.
    let t_rover_head = pose_of_group(label.find_block(&|n| n == "RSM_COORD_SYSTEM_PARMS").unwrap());
    let head = p.model_rover.transformed(&t_rover_head.inverse());
    let q = read_modified_label(&dir, &with_model(&text, &head, "RSM_HEAD_FRAME")).unwrap();
    assert_eq!(q.model_frame, "RSM_HEAD_FRAME");
    same(&q, "RSM_HEAD_FRAME");
    // PMA_FRAME, with a MER-style group added to the label.
    let (qw, qx, qy, qz) = (0.9f64, 0.1f64, -0.3f64, 0.2f64);
    let n = (qw * qw + qx * qx + qy * qy + qz * qz).sqrt();
    let group = format!(
        "GROUP = PMA_COORDINATE_SYSTEM\r\n  COORDINATE_SYSTEM_NAME = PMA_FRAME\r\n  ORIGIN_OFFSET_VECTOR = (0.458, 0.028, -1.097)\r\n  ORIGIN_ROTATION_QUATERNION = ({}, {}, {}, {})\r\n  REFERENCE_COORD_SYSTEM_NAME = ROVER_NAV_FRAME\r\nEND_GROUP = PMA_COORDINATE_SYSTEM\r\n",
        qw / n,
        qx / n,
        qy / n,
        qz / n
    );
    let with_group = text.replacen(
        "OBJECT                            = IMAGE\r\n",
        &format!("{group}OBJECT                            = IMAGE\r\n"),
        1,
    );
    assert_ne!(with_group, text);
    let pma_label = parse_label(&with_group, "t").unwrap();
    let t_rover_pma = pose_of_group(pma_label.find_block(&|n| n == "PMA_COORDINATE_SYSTEM").unwrap());
    let pma = p.model_rover.transformed(&t_rover_pma.inverse());
    let q = read_modified_label(&dir, &with_model(&with_group, &pma, "PMA_FRAME")).unwrap();
    same(&q, "PMA_FRAME");
    // The same group without COORDINATE_SYSTEM_NAME: its frame is taken from the group's name.
    let unnamed = with_group.replacen("  COORDINATE_SYSTEM_NAME = PMA_FRAME\r\n", "", 1);
    assert_ne!(unnamed, with_group);
    same(&read_modified_label(&dir, &with_model(&unnamed, &pma, "PMA_FRAME")).unwrap(), "PMA_FRAME, unnamed group");
    // Without that group the same label is refused, naming the file, the keyword and the frame.
    let msg = read_modified_label(&dir, &with_model(&text, &pma, "PMA_FRAME")).unwrap_err().to_string();
    assert!(
        msg.contains(&format!("{MSL}.LBL")) && msg.contains("REFERENCE_COORD_SYSTEM_NAME") && msg.contains("PMA_FRAME"),
        "{msg}"
    );
    // SITE_FRAME of site 92: through SITE_COORD_SYSTEM_PARMS (site 93 in site 92) and the rover pose.
    let t_92_93 = pose_of_group(label.find_block(&|n| n == "SITE_COORD_SYSTEM_PARMS").unwrap());
    let t_92_rover = t_92_93 * p.telemetry_pose.unwrap().to_isometry();
    let in_92 = with_model(&text, &p.model_rover.transformed(&t_92_rover), "SITE_FRAME").replacen(
        "REFERENCE_COORD_SYSTEM_INDEX    = (93,3408,58,356,0,0,1450,96,12,0)",
        "REFERENCE_COORD_SYSTEM_INDEX    = 92",
        1,
    );
    same(&read_modified_label(&dir, &in_92).unwrap(), "SITE_FRAME 92");
    // A bad group beside the chain (another frame on the RSM head) is passed over ...
    let beside = with_model(&text, &head, "RSM_HEAD_FRAME").replacen(
        "OBJECT                            = IMAGE\r\n",
        "GROUP = TOOL_COORD_SYSTEM_PARMS\r\n  COORDINATE_SYSTEM_NAME = TOOL_FRAME\r\n  ORIGIN_OFFSET_VECTOR = (0, 0, 0)\r\n  ORIGIN_ROTATION_QUATERNION = (NaN, 0, 0, 0)\r\n  REFERENCE_COORD_SYSTEM_NAME = RSM_HEAD_FRAME\r\nEND_GROUP = TOOL_COORD_SYSTEM_PARMS\r\nOBJECT                            = IMAGE\r\n",
        1,
    );
    same(&read_modified_label(&dir, &beside).unwrap(), "RSM_HEAD_FRAME beside a bad group");
    // ... and a bad group on the way is named.
    let bad = with_model(&text, &head, "RSM_HEAD_FRAME").replacen(
        "(0.898959,-0.0519561,-0.419437,-0.115093)",
        "(0.898959,NaN,-0.419437,-0.115093)",
        1,
    );
    let msg = read_modified_label(&dir, &bad).unwrap_err().to_string();
    assert!(msg.contains("RSM_COORD_SYSTEM_PARMS.ORIGIN_ROTATION_QUATERNION"), "{msg}");
}

/// Malformed numbers, record sizes and data files: each an error naming the file and the keyword,
/// none a panic, none a huge allocation.
#[test]
fn malformed_sizes_and_numbers_name_the_keyword() {
    let Some(d) = data() else { return };
    let text = label_text(&d);
    let dir = temp_dir("malformed-sizes");
    let lbl = format!("{MSL}.LBL");
    let expect = |t: &str, keyword: &str| {
        assert_ne!(t, text, "{keyword}: the edit did not apply");
        let msg = match read_modified_label(&dir, t) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("read although {keyword} is broken"),
        };
        assert!(msg.contains(keyword) && msg.contains(&lbl), "{msg:?} does not name {keyword} and the file");
    };
    // Sets keyword `k` (the first after the IMAGE object begins, for the IMAGE keywords).
    let field = |k: &str, v: &str| {
        let from = if ["LINES", "LINE_SAMPLES", "BANDS", "BAND_STORAGE_TYPE"].contains(&k.trim()) {
            text.find("OBJECT                            = IMAGE\r").unwrap()
        } else {
            0
        };
        let start = from + text[from..].find(k).unwrap();
        let eq = start + text[start..].find('=').unwrap();
        let end = eq + text[eq..].find('\r').unwrap();
        format!("{}= {v}{}", &text[..eq], &text[end..])
    };
    expect(&text.replacen("(622.104,1100.34,388.488)", "(NaN,1100.34,388.488)", 1), "MODEL_COMPONENT_3");
    expect(&text.replacen("(0.618021,-0.158337,0.77004)", "(0.618021,inf,0.77004)", 1), "MODEL_COMPONENT_2");
    expect(&text.replacen("(151.271,-156.017,22.3253)", "(151.271,NaN,22.3253)", 1), "ORIGIN_OFFSET_VECTOR");
    expect(
        &text.replacen("(0.253056,-0.103284,-0.00171674,0.961921)", "(0.253056,-0.103284,NaN,0.961921)", 1),
        "ORIGIN_ROTATION_QUATERNION",
    );
    expect(
        &text.replacen("(\"C\",\"A\",\"H\",\"V\",\"O\",\"R\")", "(\"C\",\"A\",\"V\",\"H\",\"O\",\"R\")", 1),
        "MODEL_COMPONENT_ID",
    );
    for v in ["-5", "2.5", "\"many\"", "1e300"] {
        expect(&field("LINES ", v), "IMAGE.LINES");
    }
    // Sizes whose product overflows, or asks for 10^14 samples: refused before any allocation.
    expect(
        &field("LINES ", "100000000000000").replacen(
            "LINE_SAMPLES                    = 1024",
            "LINE_SAMPLES                    = 100000000000000",
            1,
        ),
        "^IMAGE",
    );
    expect(&field("LINES ", "1000000"), "^IMAGE");
    expect(&field("RECORD_BYTES", "1024"), "FILE_RECORDS");
    // A bit mask in a radix `from_str_radix` cannot take (it panics outside 2..=36): the mask is
    // ignored and SAMPLE_BITS used.
    for mask in ["99#0111#", "0#1#", "1#1#", "37#1#"] {
        let t = text.replacen(
            "SAMPLE_BITS                     = 16",
            &format!("SAMPLE_BITS                     = 16\r\n  SAMPLE_BIT_MASK = {mask}"),
            1,
        );
        assert_eq!(read_modified_label(&dir, &t).unwrap().raster.bits, 16, "{mask}");
    }
    // The rover pose given in another site than the motion counter's.
    expect(
        &text.replacen("REFERENCE_COORD_SYSTEM_INDEX    = 93", "REFERENCE_COORD_SYSTEM_INDEX    = 92", 1),
        "REFERENCE_COORD_SYSTEM_INDEX",
    );
    expect(&field("RECORD_BYTES", "0"), "RECORD_BYTES");
    expect(&field("FILE_RECORDS", "1047"), "FILE_RECORDS");
    expect(
        &text.replacen(
            &format!("\"{MSL}.IMG\"\r\n                                     ,25)"),
            "\"../x/NOPE.IMG\", 25)",
            1,
        ),
        "^IMAGE",
    );
    expect(&text.replacen(",25)", ",0)", 1), "^IMAGE");
    expect(&text.replacen(",25)", ",\"x\")", 1), "^IMAGE");
    expect(
        &field("BAND_STORAGE_TYPE", "LINE_INTERLEAVED").replacen(
            "BANDS                           = 1",
            "BANDS                           = 3",
            1,
        ),
        "BAND_STORAGE_TYPE",
    );

    // The image file shorter than the label says: with fixed-length records, FILE_RECORDS is
    // named; without, the image runs past the end.
    let short = temp_dir("short-img");
    let bytes = std::fs::read(d.join(format!("{MSL}.IMG"))).unwrap();
    std::fs::write(short.join(format!("{MSL}.IMG")), &bytes[..bytes.len() - 5000]).unwrap();
    std::fs::write(short.join(&lbl), &text).unwrap();
    let msg = read_pds3(&short.join(&lbl)).unwrap_err().to_string();
    assert!(msg.contains("FILE_RECORDS"), "{msg}");
    std::fs::write(short.join(&lbl), text.replacen("= FIXED_LENGTH", "= UNDEFINED", 1)).unwrap();
    let msg = read_pds3(&short.join(&lbl)).unwrap_err().to_string();
    assert!(msg.contains("^IMAGE") && msg.contains("past the end"), "{msg}");
    // The attached label's pointer into its own label records.
    let attached = String::from_utf8_lossy(&bytes[..30 * 2048]).into_owned();
    let at = attached.find("^IMAGE                       = 25").unwrap() + "^IMAGE                       = ".len();
    let mut bad = bytes.clone();
    bad[at..at + 2].copy_from_slice(b"03");
    std::fs::write(short.join("ATTACHED.IMG"), &bad).unwrap();
    let msg = read_pds3(&short.join("ATTACHED.IMG")).unwrap_err().to_string();
    assert!(msg.contains("^IMAGE") && msg.contains("inside the label"), "{msg}");
    // VICAR: a label size past the end of the file, and a line count past the data.
    let vic = short.join("X.VIC");
    std::fs::write(&vic, b"LBLSIZE=999999  FORMAT='HALF' NL=2 NS=2").unwrap();
    assert!(read_vicar(&vic).unwrap_err().to_string().contains("LBLSIZE"));
    let mut v = bytes[15 * 2048..].to_vec();
    let nl = String::from_utf8_lossy(&v[..200]).find("NL=1024").unwrap();
    v[nl..nl + 7].copy_from_slice(b"NL=9999");
    std::fs::write(&vic, &v).unwrap();
    let msg = read_vicar(&vic).unwrap_err().to_string();
    assert!(msg.contains("X.VIC") && msg.contains("past the end"), "{msg}");
}

/// A product with only what pairing looks at.
fn bare_product(id: &str, mission: &str, instrument: Instrument, eye: Eye, tdb_s: f64) -> Product {
    let model = CameraModel::Cahv(
        camera::Cahv::new(
            Vector3::zeros(),
            Vector3::x(),
            Vector3::new(512.0, 1000.0, 0.0),
            Vector3::new(512.0, 0.0, 1000.0),
        )
        .unwrap(),
    );
    Product {
        id: id.to_owned(),
        source: format!("{id}.LBL"),
        mission: mission.to_owned(),
        instrument_id: String::new(),
        instrument,
        eye,
        model_rover: model,
        model_frame: "ROVER_NAV_FRAME".into(),
        sol: 1,
        start_utc: String::new(),
        tdb_s,
        sclk: None,
        site: 1,
        drive: 0,
        telemetry_pose: None,
        site_pose: None,
        mast_az_el_deg: None,
        raster: dataset::import::Raster { width: 1, height: 1, bits: 8, float: false, data: vec![0.0] },
        notes: Vec::new(),
        model_grid: None,
    }
}

/// Stereo partners by the id patterns of the three missions: left/right of the same sequence and
/// time pair; another clock, sequence, filter, camera or eye does not; a right is used once.
#[test]
fn stereo_partners_for_mer_msl_and_m2020_ids() {
    use Eye::{Left, Mono, Right};
    use Instrument::{FrontHazcam, Navcam, Pancam};
    let t = 7.0e8;
    type Case = (&'static str, Vec<Product>, Vec<(usize, usize)>);
    let cases: Vec<Case> = vec![
        (
            "MSL Navcam",
            vec![
                bare_product("NRB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Right, t),
                bare_product("NLB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Left, t + 0.2),
                // Another clock (the next image of the sequence), and a left with no partner.
                bare_product("NLB_701384500RAD_F0933408NCAM00200M1", "MSL", Navcam, Left, t + 6.0),
            ],
            vec![(1, 0)],
        ),
        (
            "M2020 Navcam",
            vec![
                bare_product("NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J", "M2020", Navcam, Left, t),
                bare_product("NRF_0670_0726421423_362ECM_N0320604NCAM08112_01_095J", "M2020", Navcam, Right, t),
                bare_product("NRF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J", "M2020", Navcam, Right, t),
            ],
            vec![(0, 2)],
        ),
        (
            "MER Navcam and Hazcam",
            vec![
                bare_product("1N128285082EFF0506P1545L0M1", "MER-A", Navcam, Left, t),
                bare_product("1N128285082EFF0506P1545R0M1", "MER-A", Navcam, Right, t),
                bare_product("1F128285082EFF0506P1545R0M1", "MER-A", FrontHazcam, Right, t),
                bare_product("1F128285082EFF0506P1545L0M1", "MER-A", FrontHazcam, Left, t),
            ],
            vec![(0, 1), (3, 2)],
        ),
        (
            "MER Pancam filters",
            vec![
                bare_product("1P128287577EFF0506P2583L2M1", "MER-A", Pancam, Left, t),
                bare_product("1P128287577EFF0506P2583R7M1", "MER-A", Pancam, Right, t),
                bare_product("1P128287577EFF0506P2583R2M1", "MER-A", Pancam, Right, t),
            ],
            vec![(0, 2)],
        ),
        (
            "times, eyes and missions",
            vec![
                bare_product("NLB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Left, t),
                bare_product("NRB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Right, t + 1.5),
                bare_product("NRB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Mono, t),
                bare_product("NRB_701384494RAD_F0933408NCAM00200M1", "M2020", Navcam, Right, t),
            ],
            vec![],
        ),
        (
            "one right for two lefts",
            vec![
                bare_product("NLB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Left, t),
                bare_product("NLB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Left, t),
                bare_product("NRB_701384494RAD_F0933408NCAM00200M1", "MSL", Navcam, Right, t),
            ],
            vec![(0, 2)],
        ),
    ];
    for (name, products, want) in cases {
        assert_eq!(stereo_pairs(&products), want, "{name}");
    }
}

mod pvl_round_trip {
    //! Labels generated from a random tree, written as PDS3 writes them (with comments, CR/LF,
    //! folded strings, units, nesting and binary data after `END`), must parse back to the same
    //! tree: a property that fails on any parser bug that changes what a valid label means.
    use dataset::import::pvl::{Block, Item, Value, parse_label};
    use proptest::prelude::*;

    fn keyword() -> impl Strategy<Value = String> {
        ("(MSL:)?[A-Z][A-Z0-9_]{0,12}", any::<bool>())
            .prop_filter("not a statement word", |(k, _)| {
                let bare = k.trim_start_matches("MSL:");
                !matches!(
                    bare,
                    "END" | "END_GROUP" | "END_OBJECT" | "GROUP" | "OBJECT" | "BEGIN_GROUP" | "BEGIN_OBJECT"
                )
            })
            .prop_map(|(k, lower)| if lower { k.to_ascii_lowercase() } else { k })
    }

    fn symbol() -> impl Strategy<Value = String> {
        "[A-Z][A-Z0-9_.:-]{0,10}".prop_filter("not a number", |s| s.parse::<f64>().is_err())
    }

    /// A value and how it is written.
    fn value() -> impl Strategy<Value = (Value, String)> {
        let number = (any::<f64>().prop_filter("finite", |x| x.is_finite()), proptest::option::of("[a-zA-Z*/.]{1,6}"))
            .prop_map(|(x, unit)| {
                let text = match &unit {
                    Some(u) => format!("{x:?} <{u}>"),
                    None => format!("{x:?}"),
                };
                (Value::Number { value: x, unit }, text)
            });
        let text = proptest::collection::vec(("[a-z0-9.,=()/]{1,8}", "[ \n\t]{1,3}"), 0..5).prop_map(|words| {
            let value = words.iter().map(|(w, _)| w.as_str()).collect::<Vec<_>>().join(" ");
            let written: String = words.iter().map(|(w, sep)| format!("{w}{sep}")).collect();
            (Value::Text(value), format!("\"{written}\""))
        });
        let sym = symbol().prop_map(|s| (Value::Symbol(s.clone()), s));
        let literal = "[a-zA-Z0-9 _]{0,10}".prop_map(|s| (Value::Symbol(s.clone()), format!("'{s}'")));
        let leaf = prop_oneof![number, text, sym, literal];
        leaf.prop_recursive(3, 24, 5, |inner| {
            (proptest::collection::vec(inner, 1..5), any::<bool>(), "[ \n]{0,2}").prop_map(|(items, set, pad)| {
                let (open, close) = if set { ('{', '}') } else { ('(', ')') };
                let written: Vec<String> = items.iter().map(|(_, t)| t.clone()).collect();
                let text = format!("{open}{pad}{}{pad}{close}", written.join(&format!(",{pad}")));
                (Value::List(items.into_iter().map(|(v, _)| v).collect()), text)
            })
        })
    }

    /// A block's entries and how they are written.
    fn entries(depth: u32) -> BoxedStrategy<(Vec<(String, Item)>, String)> {
        let statement = (keyword(), value(), proptest::option::of("[a-z ]{0,12}"), any::<bool>())
            .prop_map(|(k, (v, text), comment, crlf)| {
                let eol = if crlf { "\r\n" } else { "\n" };
                let c = comment.map(|c| format!("/* {c} */{eol}")).unwrap_or_default();
                (vec![(k.clone(), Item::Value(v))], format!("{c}{k} = {text}{eol}"))
            })
            .boxed();
        let one = if depth == 0 {
            statement
        } else {
            let block = (symbol(), any::<bool>(), any::<bool>(), entries(depth - 1))
                .prop_map(|(name, is_group, named_end, (inner, text))| {
                    let (open, close) = if is_group { ("GROUP", "END_GROUP") } else { ("OBJECT", "END_OBJECT") };
                    let end = if named_end { format!("{close} = {name}") } else { close.to_owned() };
                    let b = Block { name: name.clone(), entries: inner };
                    let item = if is_group { Item::Group(b) } else { Item::Object(b) };
                    (vec![(name.clone(), item)], format!("{open} = {name}\n{text}{end}\n"))
                })
                .boxed();
            prop_oneof![3 => statement, 1 => block].boxed()
        };
        proptest::collection::vec(one, 0..6)
            .prop_map(|parts| {
                let mut entries = Vec::new();
                let mut text = String::new();
                for (e, t) in parts {
                    entries.extend(e);
                    text.push_str(&t);
                }
                (entries, text)
            })
            .boxed()
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn generated_labels_parse_back_to_their_tree(
            (entries, text) in entries(3),
            trailer in proptest::collection::vec(any::<u8>(), 0..64),
        ) {
            let mut bytes = format!("PDS_VERSION_ID = PDS3\r\n{text}END\r\n").into_bytes();
            bytes.extend(trailer);
            let label = parse_label(&String::from_utf8_lossy(&bytes), "gen").unwrap();
            let mut want = vec![("PDS_VERSION_ID".to_owned(), Item::Value(Value::Symbol("PDS3".into())))];
            want.extend(entries);
            prop_assert_eq!(label, Block { name: String::new(), entries: want });
        }

        /// The same labels cut anywhere before their `END`: an error at a line of the label, never
        /// a panic and never a label.
        #[test]
        fn generated_labels_cut_short_are_errors((_, text) in entries(2), cut in any::<prop::sample::Index>()) {
            let full = format!("A = 1\n{text}");
            let mut k = cut.index(full.len() + 1);
            while !full.is_char_boundary(k) {
                k -= 1;
            }
            match parse_label(&full[..k], "gen") {
                Err(dataset::import::ImportError::Syntax { line, .. }) => {
                    prop_assert!(line >= 1 && line <= full[..k].lines().count().max(1) + 1);
                }
                other => prop_assert!(false, "{:?}", other),
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 160, failure_persistence: None, ..ProptestConfig::default() })]

    /// The real label with its layout, model and pose keywords set to hostile values (drawn from
    /// the kinds that break readers: zero, negative, fractional, huge, non-finite, text, lists,
    /// odd radices), read end to end: an error or a product, never a panic or a huge allocation.
    #[test]
    fn hostile_keyword_values_never_panic(
        picks in proptest::collection::vec((0usize..14, 0usize..22), 0..3),
        mask in proptest::option::of(0usize..22),
    ) {
        let Some(d) = data() else { return Ok(()) };
        const KEYS: [&str; 14] = [
            "LINES                           =", "LINE_SAMPLES                    =", "SAMPLE_BITS                     =",
            "SAMPLE_TYPE                     =", "BANDS                           =", "RECORD_BYTES                      =",
            "FILE_RECORDS                      =", "LABEL_RECORDS                     =", "MODEL_TYPE                      =",
            "MODEL_COMPONENT_2               =", "ORIGIN_ROTATION_QUATERNION      =", "ROVER_MOTION_COUNTER              =",
            "PLANET_DAY_NUMBER                 =", "REFERENCE_COORD_SYSTEM_INDEX    =",
        ];
        const VALUES: [&str; 22] = [
            "0", "-1", "2.5", "1e300", "18446744073709551616", "99999999999999", "NaN", "inf", "\"x\"", "(1, 2)",
            "(1, 2, 3)", "(NaN, 0, 0)", "()", "99#0111#", "0#1#", "2#1111111111111111111111111111111111111111111111111111111111111111111#",
            "MSB_INTEGER", "PC_REAL", "VAX_REAL", "CAHVORE", "(0.0, 0.0, 0.0, 0.0)", "4294967296",
        ];
        let mut text = label_text(&d);
        // A SAMPLE_BIT_MASK beside the sample bits (the detached label has none).
        if let Some(v) = mask {
            text = text.replacen("SAMPLE_BITS ", &format!("SAMPLE_BIT_MASK = {}\r\n  SAMPLE_BITS ", VALUES[v]), 1);
        }
        for (k, v) in picks {
            let Some(at) = text.find(KEYS[k]) else { continue };
            let start = at + KEYS[k].len();
            let end = start + text[start..].find('\r').unwrap_or(0);
            text.replace_range(start..end, &format!(" {}", VALUES[v]));
        }
        let dir = std::env::temp_dir().join(format!("roverloc-import-hostile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let _ = read_modified_label(&dir, &text);
        let lbl = dir.join(format!("{MSL}.LBL"));
        let _ = read_pds3_with(&lbl, Pixels::SizeOnly);
    }
}

/// A MER-style EDR, constructed (no MER product is in the shared data): attached label of
/// 64-byte records with unquoted symbols, `GROUP = GEOMETRIC_CAMERA_MODEL` in `ROVER_FRAME`,
/// `ROVER_COORDINATE_SYSTEM` in `SITE_FRAME`, 12 significant bits in MSB 16-bit samples; written
/// for the left and the right eye, imported as a stereo pair of Spirit (MER2 → MER-A).
fn mer_edr(dir: &Path, eye: char) -> PathBuf {
    let (w, h) = (24usize, 16usize);
    let id = format!("2N126468021EFF0000P1900{eye}0M1");
    let y = if eye == 'L' { -0.1 } else { 0.1 };
    let label_for = |label_records: usize, file_records: usize| {
        format!(
            "PDS_VERSION_ID = PDS3\r\nRECORD_TYPE = FIXED_LENGTH\r\nRECORD_BYTES = 64\r\nFILE_RECORDS = {file_records}\r\n\
             LABEL_RECORDS = {label_records}\r\n^IMAGE = {}\r\nDATA_SET_ID = \"MER2-M-NAVCAM-2-EDR-OPS-V1.0\"\r\n\
             PRODUCT_ID = \"{id}\"\r\nINSTRUMENT_HOST_ID = MER2\r\nINSTRUMENT_ID = \"NAVCAM_{}\"\r\nFRAME_ID = {}\r\n\
             PLANET_DAY_NUMBER = 1\r\nSTART_TIME = 2004-01-04T13:46:43.536Z\r\nSPACECRAFT_CLOCK_START_COUNT = \"126468021.683\"\r\n\
             ROVER_MOTION_COUNTER = (0, 0, 0, 0, 0)\r\n/* CAMERA MODEL */\r\nGROUP = GEOMETRIC_CAMERA_MODEL\r\n\
             MODEL_TYPE = CAHVOR\r\nMODEL_COMPONENT_ID = (\"C\",\"A\",\"H\",\"V\",\"O\",\"R\")\r\n\
             MODEL_COMPONENT_1 = (0.45, {y}, -1.5)\r\nMODEL_COMPONENT_2 = (1.0, 0.0, 0.0)\r\n\
             MODEL_COMPONENT_3 = (11.5, 30.0, 0.0)\r\nMODEL_COMPONENT_4 = (7.5, 0.0, 30.0)\r\nMODEL_COMPONENT_5 = (1.0, 0.0, 0.0)\r\n\
             MODEL_COMPONENT_6 = (0.0, 0.01, 0.0)\r\nREFERENCE_COORD_SYSTEM_INDEX = (0, 0, 0, 0, 0)\r\n\
             REFERENCE_COORD_SYSTEM_NAME = ROVER_FRAME\r\nEND_GROUP = GEOMETRIC_CAMERA_MODEL\r\n\
             GROUP = ROVER_COORDINATE_SYSTEM\r\nCOORDINATE_SYSTEM_INDEX = (0, 0, 0, 0, 0)\r\nCOORDINATE_SYSTEM_NAME = ROVER_FRAME\r\n\
             ORIGIN_OFFSET_VECTOR = (1.0, 2.0, 0.1)\r\nORIGIN_ROTATION_QUATERNION = (0.6, 0.0, 0.0, 0.8)\r\n\
             REFERENCE_COORD_SYSTEM_INDEX = 0\r\nREFERENCE_COORD_SYSTEM_NAME = SITE_FRAME\r\nEND_GROUP = ROVER_COORDINATE_SYSTEM\r\n\
             OBJECT = IMAGE\r\nLINES = {h}\r\nLINE_SAMPLES = {w}\r\nSAMPLE_TYPE = MSB_INTEGER\r\nSAMPLE_BITS = 16\r\n\
             SAMPLE_BIT_MASK = 2#0000111111111111#\r\nEND_OBJECT = IMAGE\r\nEND\r\n",
            label_records + 1,
            if eye == 'L' { "LEFT" } else { "RIGHT" },
            if eye == 'L' { "LEFT" } else { "RIGHT" },
        )
    };
    let label_records = label_for(99, 99).len().div_ceil(64);
    let data_records = (w * h * 2).div_ceil(64);
    let mut bytes = label_for(label_records, label_records + data_records).into_bytes();
    assert!(bytes.len() <= label_records * 64);
    bytes.resize(label_records * 64, b' ');
    for k in 0..w * h {
        bytes.extend((((k * 37) % 4096) as u16).to_be_bytes());
    }
    bytes.resize((label_records + data_records) * 64, 0);
    let path = dir.join(format!("{id}.IMG"));
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn mer_style_edr_and_its_stereo_partner() {
    let dir = temp_dir("mer");
    let (left, right) = (mer_edr(&dir, 'L'), mer_edr(&dir, 'R'));
    let p = read_pds3(&left).unwrap();
    assert_eq!((p.mission.as_str(), p.instrument, p.eye), ("MER-A", Instrument::Navcam, Eye::Left));
    assert_eq!((p.sol, p.site, p.drive, p.model_frame.as_str()), (1, 0, 0, "ROVER_FRAME"));
    assert_eq!(p.sclk.as_deref(), Some("126468021.683"));
    assert_eq!((p.raster.width, p.raster.height, p.raster.bits), (24, 16, 12));
    assert!(p.raster.data.iter().enumerate().all(|(k, v)| *v == ((k * 37) % 4096) as f32));
    let pose = p.telemetry_pose.unwrap();
    assert_eq!((pose.position_m, pose.quaternion_wxyz), ([1.0, 2.0, 0.1], [0.6, 0.0, 0.0, 0.8]));
    let CameraModel::Cahvor(m) = p.model_rover else { panic!("{:?}", p.model_rover) };
    assert_eq!(m.c, Vector3::new(0.45, -0.1, -1.5));
    let out = dir.join("dataset");
    let report = import_products(&[right, left], &out, &ImportConfig::default()).unwrap();
    assert_eq!(
        report.pairs,
        vec![("2N126468021EFF0000P1900L0M1".to_owned(), "2N126468021EFF0000P1900R0M1".to_owned())]
    );
    let ds = Dataset::load(&out).unwrap();
    assert_eq!((ds.manifest.mission.as_str(), ds.manifest.images.len()), ("MER-A", 2));
    assert_eq!(ds.manifest.cameras.iter().map(|c| c.bits).collect::<Vec<_>>(), vec![12, 12]);
}
