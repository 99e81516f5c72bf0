//! Integration tests of the dataset format: a small dataset written, loaded and broken.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

use camera::{CameraModel, cahv::Cahv};
use dataset::manifest::*;
use dataset::telemetry::*;
use dataset::truth::{Dem, RockTruth, SiteOrtho, TruthSummary};
use dataset::{Dataset, DatasetError, DatasetWriter};
use nalgebra::Vector3;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roverloc-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn png(width: u32, height: u32) -> Vec<u8> {
    let img = image::GrayImage::from_fn(width, height, |x, y| image::Luma([((x * 7 + y * 3) % 256) as u8]));
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png).unwrap();
    bytes
}

fn model() -> CameraModel {
    // A 64×48 camera looking along rover +X with f = 50 px.
    CameraModel::Cahv(
        Cahv::new(
            Vector3::new(0.0, 0.0, -1.5),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(31.5, 50.0, 0.0),
            Vector3::new(23.5, 0.0, 50.0),
        )
        .unwrap(),
    )
}

fn pose(x: f64) -> PoseRecord {
    PoseRecord { position_m: [x, 0.0, 0.0], quaternion_wxyz: [1.0, 0.0, 0.0, 0.0] }
}

fn manifest() -> Manifest {
    let image = |id: &str, partner: &str, t: f64, camera: &str| ImageRecord {
        id: id.into(),
        file: format!("images/{id}.png"),
        camera: camera.into(),
        model_rover: model(),
        sol: 1,
        tdb_s: t,
        site: 0,
        drive: 0,
        purpose: ImagePurpose::Panorama,
        telemetry_pose: Some(pose(0.0)),
        stereo_partner: Some(partner.into()),
        mast_az_el_deg: Some([0.0, -30.0]),
    };
    let camera = |id: &str, eye| CameraRecord {
        id: id.into(),
        instrument: Instrument::Navcam,
        eye,
        width: 64,
        height: 48,
        bits: 12,
    };
    Manifest {
        format_version: FORMAT_VERSION,
        name: "tiny".into(),
        mission: "synthetic".into(),
        scenario: Some("test".into()),
        seed: Some(1),
        landing_site: LandingSite {
            name: "test site".into(),
            lander_ocentric_deg_deg_m: [-14.57, 175.47, 3_392_500.0],
            lander_sigma_m: 100.0,
            rotation_model: "li2004".into(),
            landing_utc: "2004-01-04T04:35:00Z".into(),
        },
        cameras: vec![camera("navcam_left", Eye::Left), camera("navcam_right", Eye::Right)],
        rover: None,
        sites: vec![
            SiteRecord { id: 0, sol: 1, parent: None, telemetry_pose: Some(pose(0.0)) },
            SiteRecord { id: 1, sol: 2, parent: Some(0), telemetry_pose: None },
        ],
        drives: vec![DriveRecord {
            id: 1,
            site: 0,
            sol: 1,
            start_tdb_s: 10.0,
            end_tdb_s: 20.0,
            commanded_length_m: 5.0,
        }],
        images: vec![image("a_l", "a_r", 5.0, "navcam_left"), image("a_r", "a_l", 5.0, "navcam_right")],
        telemetry: TelemetryFiles { imu: Some("telemetry/imu.csv".into()), encoders: None, sun: None },
        orbital_images: vec![],
        orbital_dtms: vec![],
        landmarks: vec![],
        truth: Some(TruthFiles {
            rover_poses: None,
            image_poses: None,
            summary: Some("truth/summary.ron".into()),
            dem: Some("truth/dem.f32".into()),
            ..Default::default()
        }),
        radio: None,
    }
}

fn write_valid(dir: &Path) -> PathBuf {
    let target = dir.join("ds");
    let w = DatasetWriter::create(&target).unwrap();
    w.write_file("images/a_l.png", &png(64, 48)).unwrap();
    w.write_file("images/a_r.png", &png(64, 48)).unwrap();
    let imu =
        vec![ImuSample { tdb_s: 1.0, dt_s: 0.125, delta_angle_rad: [0.0; 3], delta_velocity_m_s: [0.0, 0.0, -0.46] }];
    w.write_file("telemetry/imu.csv", imu_to_csv(&imu).as_bytes()).unwrap();
    let summary = TruthSummary {
        lander_mbf_m: [1.0, 2.0, 3.0],
        sites: vec![],
        landmarks: vec![],
        slip: vec![],
        traverse_length_m: 5.0,
        orbital_georeference_error_en_m: [10.0, -20.0],
        wheel_contact_max_gap_m: 0.0,
        wheel_contact_gap_over_1cm_fraction: 0.0,
        halted_drives: 0,
        halts: vec![],
        orbital_dtm_datum_offset_m: Default::default(),
        imu: Some(dataset::truth::ImuErrorTruth {
            gyro_bias_rad_s: [1e-6, -2e-6, 3e-6],
            gyro_scale_factor: [1e-4, 0.0, -1e-4],
            accel_bias_m_s2: [1e-3, 0.0, 0.0],
            accel_scale_factor: [0.0; 3],
        }),
    };
    w.write_file("truth/summary.ron", ron::to_string(&summary).unwrap().as_bytes()).unwrap();
    let dem = Dem {
        north_first_m: 10.0,
        east_first_m: -10.0,
        spacing_m: 0.5,
        rows: 3,
        cols: 4,
        elevation_m: (0..12).map(|v| v as f32 * 0.25).collect(),
    };
    dem.write(&w.path("truth/dem.f32")).unwrap();
    w.finish(&manifest()).unwrap()
}

#[test]
fn a_written_dataset_loads_with_its_truth() {
    let dir = temp_dir("ok");
    let root = write_valid(&dir);
    assert!(!dir.join("ds.partial").exists());
    let ds = Dataset::load(&root).unwrap();
    assert_eq!(ds.manifest, manifest());
    assert_eq!(ds.imu.len(), 1);
    let truth = ds.load_truth().unwrap().unwrap();
    let dem = truth.dem.unwrap();
    assert_eq!((dem.rows, dem.cols), (3, 4));
    assert!((dem.north_first_m - 10.0).abs() < 1e-12 && (dem.east_first_m + 10.0).abs() < 1e-12);
    assert!((dem.elevation_m[11] - 2.75).abs() < 1e-6);
    let summary = truth.summary.unwrap();
    assert_eq!(summary.traverse_length_m, 5.0);
    assert_eq!(summary.imu.unwrap().gyro_bias_rad_s, [1e-6, -2e-6, 3e-6]);
    std::fs::remove_dir_all(dir).unwrap();
}

/// Writes the valid dataset, applies `break_it`, and returns the load error text.
fn broken(name: &str, break_it: impl FnOnce(&Path, &mut Manifest)) -> (DatasetError, String) {
    let dir = temp_dir(name);
    let root = write_valid(&dir);
    let mut m = manifest();
    break_it(&root, &mut m);
    std::fs::write(root.join("dataset.ron"), dataset::write::manifest_to_ron(&m).unwrap()).unwrap();
    let e = Dataset::load(&root).unwrap_err();
    let text = e.to_string();
    std::fs::remove_dir_all(dir).unwrap();
    (e, text)
}

#[test]
fn every_inconsistency_is_named() {
    let (e, t) = broken("missing", |root, _| std::fs::remove_file(root.join("images/a_r.png")).unwrap());
    assert!(matches!(e, DatasetError::MissingFile { .. }) && t.contains("a_r") && t.contains("dataset.ron"), "{t}");
    let (e, t) = broken("dup", |_, m| m.images[1].id = "a_l".into());
    assert!(matches!(e, DatasetError::DuplicateId { .. }) && t.contains("a_l"), "{t}");
    let (e, t) = broken("size", |root, _| std::fs::write(root.join("images/a_l.png"), png(32, 48)).unwrap());
    assert!(matches!(e, DatasetError::SizeMismatch { .. }) && t.contains("32×48") && t.contains("navcam_left"), "{t}");
    let (e, t) = broken("time", |_, m| {
        m.images[1].tdb_s = 1.0;
        m.images[0].tdb_s = 1.0;
        m.images.swap(0, 1);
        m.images[0].tdb_s = 3.0;
    });
    assert!(!t.is_empty() && matches!(e, DatasetError::TimeNotIncreasing { .. } | DatasetError::Invalid { .. }), "{t}");
    let (e, t) = broken("nan", |_, m| {
        m.images[0].telemetry_pose =
            Some(PoseRecord { position_m: [f64::NAN, 0.0, 0.0], quaternion_wxyz: [1.0, 0.0, 0.0, 0.0] })
    });
    assert!(matches!(e, DatasetError::BadNumber { .. }) && t.contains("image \"a_l\""), "{t}");
    let (e, t) = broken("camera", |_, m| m.images[0].camera = "pancam".into());
    assert!(matches!(e, DatasetError::UnknownId { .. }) && t.contains("pancam"), "{t}");
    let (e, t) = broken("partner", |_, m| m.images[0].stereo_partner = Some("zz".into()));
    assert!(matches!(e, DatasetError::UnknownId { .. }) && t.contains("zz"), "{t}");
    let (e, t) = broken("site", |_, m| m.sites[1].parent = Some(7));
    assert!(matches!(e, DatasetError::UnknownId { .. }) && t.contains("site 1"), "{t}");
    let (e, t) = broken("drive", |_, m| m.drives[0].end_tdb_s = 5.0);
    assert!(matches!(e, DatasetError::TimeNotIncreasing { .. }) && t.contains("drive 1"), "{t}");
    let (e, t) = broken("version", |_, m| m.format_version = 99);
    assert!(matches!(e, DatasetError::Version { .. }) && t.contains("99"), "{t}");
    let (e, t) = broken("imu", |root, _| {
        std::fs::write(root.join("telemetry/imu.csv"), format!("{IMU_HEADER}\n1,0.125,0,0,0,0,0\n")).unwrap()
    });
    assert!(matches!(e, DatasetError::Csv { line: 2, .. }) && t.contains("telemetry/imu.csv"), "{t}");
    let (e, t) =
        broken("png", |root, _| std::fs::write(root.join("images/a_l.png"), b"not a png at all, really not").unwrap());
    assert!(matches!(e, DatasetError::BadPng { .. }) && t.contains("a_l.png"), "{t}");
    // An orbital DTM: its file must exist, its σ be positive, its orthoimage be an orbital image.
    let dtm = |orthoimage: Option<&str>, vertical_sigma_m: f64| OrbitalDtm {
        id: "dtm".into(),
        file: "orbital/dtm.exr".into(),
        width: 2,
        height: 2,
        georeference: Georeference {
            map_origin_ocentric_deg_deg_m: [-14.6, 175.5, 3_390_000.0],
            easting_of_first_pixel_m: 0.0,
            northing_of_first_pixel_m: 0.0,
            gsd_m: 1.0,
            sigma_m: 100.0,
        },
        orthoimage: orthoimage.map(Into::into),
        vertical_sigma_m,
        datum_sigma_m: 10.0,
        errors: None,
    };
    let (e, t) = broken("dtm-file", |_, m| m.orbital_dtms.push(dtm(None, 0.3)));
    assert!(matches!(e, DatasetError::MissingFile { .. }) && t.contains("orbital/dtm.exr"), "{t}");
    let write_dtm = |root: &Path| {
        std::fs::create_dir_all(root.join("orbital")).unwrap();
        dataset::orbital_dtm::OrbitalDtmGrid::write(&root.join("orbital/dtm.exr"), 2, 2, vec![1.0; 4]).unwrap();
    };
    let (e, t) = broken("dtm-ortho", |root, m| {
        write_dtm(root);
        m.orbital_dtms.push(dtm(Some("hirise"), 0.3));
    });
    assert!(matches!(e, DatasetError::UnknownId { .. }) && t.contains("hirise") && t.contains("orbital DTM"), "{t}");
    let (e, t) = broken("dtm-sigma", |root, m| {
        write_dtm(root);
        m.orbital_dtms.push(dtm(None, 0.0));
    });
    assert!(t.contains("vertical_sigma_m") && t.contains("orbital DTM \"dtm\""), "{e:?}: {t}");
    // Its stated systematic errors: a wavelength must be positive, a σ not negative.
    let model = DtmErrorModel {
        ripple_sigma_m: 0.18,
        ripple_wavelength_m: 500.0,
        track_azimuth_deg: 0.0,
        tilt_sigma_mrad: 0.1,
    };
    for (name, field, bad) in [
        ("dtm-wavelength", "errors.ripple_wavelength_m", DtmErrorModel { ripple_wavelength_m: 0.0, ..model }),
        ("dtm-ripple", "errors.ripple_sigma_m", DtmErrorModel { ripple_sigma_m: -0.1, ..model }),
        ("dtm-tilt", "errors.tilt_sigma_mrad", DtmErrorModel { tilt_sigma_mrad: f64::NAN, ..model }),
    ] {
        let (e, t) = broken(name, |root, m| {
            write_dtm(root);
            m.orbital_dtms.push(OrbitalDtm { errors: Some(bad), ..dtm(None, 0.3) });
        });
        assert!(matches!(e, DatasetError::BadNumber { .. }) && t.contains(field), "{e:?}: {t}");
    }
}

#[test]
fn a_malformed_manifest_names_its_position() {
    let dir = temp_dir("ron");
    let root = write_valid(&dir);
    std::fs::write(root.join("dataset.ron"), "(format_version: 1, name: ").unwrap();
    let t = Dataset::load(&root).unwrap_err().to_string();
    assert!(t.contains("dataset.ron") && t.contains("1:"), "{t}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn salvaging_leaves_out_what_cannot_be_read_and_names_it() {
    // Intact: nothing is left out and the dataset equals the strict load's.
    let dir = temp_dir("salvage-ok");
    let root = write_valid(&dir);
    let (ds, problems) = Dataset::load_salvaging(&root).unwrap();
    assert!(problems.is_empty(), "{problems:?}");
    assert_eq!(ds.manifest, Dataset::load(&root).unwrap().manifest);
    std::fs::remove_dir_all(dir).unwrap();

    // A truncated image (its header intact, its data cut) and a missing IMU table.
    let dir = temp_dir("salvage");
    let root = write_valid(&dir);
    let bytes = std::fs::read(root.join("images/a_r.png")).unwrap();
    std::fs::write(root.join("images/a_r.png"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::remove_file(root.join("telemetry/imu.csv")).unwrap();
    assert!(Dataset::load(&root).is_err(), "the strict load must still refuse it");
    let (ds, problems) = Dataset::load_salvaging(&root).unwrap();
    assert_eq!(problems.len(), 2, "{problems:?}");
    assert!(problems.iter().any(|p| p.file == "images/a_r.png" && p.what.contains("a_r")), "{problems:?}");
    assert!(problems.iter().any(|p| p.file == "telemetry/imu.csv" && p.what == "telemetry.imu"), "{problems:?}");
    // The image went with the reference to it; its partner is kept as a single image.
    assert_eq!(ds.manifest.images.len(), 1);
    assert_eq!(ds.manifest.images[0].id, "a_l");
    assert_eq!(ds.manifest.images[0].stereo_partner, None);
    assert!(ds.imu.is_empty() && ds.manifest.telemetry.imu.is_none());

    // A malformed table (a bad number) is left out with its line named.
    std::fs::write(root.join("telemetry/imu.csv"), "tdb_s,dt_s\nnot,numbers\n").unwrap();
    let (ds, problems) = Dataset::load_salvaging(&root).unwrap();
    let p = problems.iter().find(|p| p.what == "telemetry.imu").unwrap();
    assert!(p.message.contains("imu.csv"), "{p:?}");
    assert!(ds.imu.is_empty());
    // A broken manifest still fails: there is nothing to salvage without it.
    std::fs::write(root.join("dataset.ron"), "(format_version: 1,").unwrap();
    assert!(Dataset::load_salvaging(&root).is_err());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_site_ortho_round_trips_with_its_world_file_and_rocks_and_bad_sidecars_are_named() {
    let dir = temp_dir("site-ortho");
    let image = camera::GrayImage::from_fn(7, 5, |i, j| (i * 5 + j) as f32 / 40.0);
    let ortho = SiteOrtho {
        image,
        north_first_m: 12.25,
        east_first_m: -3.5,
        spacing_m: 0.02,
        rocks: vec![RockTruth { north_m: 12.2, east_m: -3.4, diameter_m: 0.31 }],
    };
    let path = dir.join("site_3.png");
    ortho.write(&path).unwrap();
    let back = SiteOrtho::read(&path).unwrap();
    assert_eq!((back.north_first_m, back.east_first_m, back.spacing_m), (12.25, -3.5, 0.02));
    assert_eq!(back.rocks, ortho.rocks);
    // 16-bit storage: within half a step of 1/65535.
    for j in 0..5 {
        for i in 0..7 {
            let (a, b) = (ortho.image.get(i, j).unwrap(), back.image.get(i, j).unwrap());
            assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-7, "({i}, {j}): {a} vs {b}");
        }
    }
    // The pixel centres' radiance, bilinear between them.
    let v = back.radiance_at(12.25 - 0.01, -3.5 + 0.02).unwrap();
    let want = 0.5 * (ortho.image.get(1, 0).unwrap() + ortho.image.get(1, 1).unwrap());
    assert!((v - want).abs() < 1e-4, "{v} vs {want}");
    assert!(back.radiance_at(20.0, 0.0).is_none());
    // A rotated world file and a bad rock line are errors that name their file (and line).
    std::fs::write(dir.join("site_3.pgw"), "0.02\n0.001\n0\n-0.02\n-3.5\n12.25\n").unwrap();
    let e = SiteOrtho::read(&path).unwrap_err().to_string();
    assert!(e.contains("site_3.pgw") && e.contains("north-up"), "{e}");
    ortho.write(&path).unwrap();
    std::fs::write(dir.join("site_3.rocks.csv"), "north_m,east_m,diameter_m\n1,2,0.3\n1,x,0.3\n").unwrap();
    let e = SiteOrtho::read(&path).unwrap_err().to_string();
    assert!(e.contains("site_3.rocks.csv") && e.contains("line 3"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
