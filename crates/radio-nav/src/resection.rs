//! Resection of the first rover position from orbital landmarks: the landmarks' sightings in the
//! first panorama (pixels → rays through each image's camera model, in the rover frame), the rover
//! tilt from the accelerometers at rest, and the landmarks' orbital-map coordinates give the rover
//! position and heading by Gauss–Newton on the ray directions, in the orbital map's frame and, through
//! the georeference, absolutely.

use dataset::Dataset;
use mars_frames::local::LocalFrame;
use mars_frames::shape::Planetocentric;
use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Point2, Rotation3, Vector3};

use crate::error::{RadioNavError, Result};
use crate::solve::Fix;

/// The fewest landmarks of a resection.
pub const MIN_LANDMARKS: usize = 3;
/// Stated pixel precision of a surface sighting, px.
pub const SIGHTING_SIGMA_PX: f64 = 1.0;
/// Relative precision of an orbital landmark position, in orbital pixels.
pub const ORBITAL_PICK_SIGMA_PX: f64 = 1.5;
/// Precision of a landmark elevation from the orbital DTM, m.
pub const ELEVATION_SIGMA_M: f64 = 2.0;
/// Elevation uncertainty of a landmark the map gives no elevation for (taken at the map origin's
/// height: flat MER landing sites), m.
pub const NO_ELEVATION_SIGMA_M: f64 = 30.0;
/// Prior on the rover's height in the map frame (0: the map origin's height), m.
pub const ROVER_HEIGHT_PRIOR_SIGMA_M: f64 = 50.0;
/// Vertical accuracy of the map's tie to Mars (MOLA radius), m.
pub const TIE_VERTICAL_SIGMA_M: f64 = 10.0;

/// The resection result.
#[derive(Debug, Clone, PartialEq)]
pub struct Resection {
    /// Rover position in the map frame: easting, northing, up (m).
    pub position_map_enu_m: Vector3<f64>,
    /// Heading of rover +X, radians from north toward east.
    pub heading_rad: f64,
    /// Covariance of (easting, northing, up, heading), m² and rad².
    pub covariance: Matrix4<f64>,
    /// The absolute fix (map tie included in its covariance).
    pub absolute: Fix,
    /// Landmarks used.
    pub landmarks: Vec<String>,
}

struct Sight {
    landmark: String,
    image: String,
    origin: Vector3<f64>,
    dir: Vector3<f64>,
    target_ned: Vector3<f64>,
    sigma_rad: f64,
    sigma_h_m: f64,
    sigma_v_m: f64,
}

/// Samples used for the tilt when the IMU stream starts with the first drive (as the simulator's
/// does): its first 5 s at 8 Hz, when the rover has barely begun to move.
pub const TILT_FALLBACK_SAMPLES: usize = 40;

/// Tilt (rover → level) from the mean specific force of IMU samples at rest before the first
/// drive (or, when the stream starts with it, its first [`TILT_FALLBACK_SAMPLES`]).
fn tilt(ds: &Dataset, t: f64) -> Result<Rotation3<f64>> {
    let first_drive = ds.manifest.drives.first().map_or(f64::INFINITY, |d| d.start_tdb_s);
    let before: Vec<_> = ds.imu.iter().filter(|s| s.tdb_s < first_drive).collect();
    let used: Vec<_> = if before.is_empty() { ds.imu.iter().take(TILT_FALLBACK_SAMPLES).collect() } else { before };
    let (mut f, mut dt) = (Vector3::zeros(), 0.0);
    for s in used {
        f += Vector3::from(s.delta_velocity_m_s);
        dt += s.dt_s;
    }
    if dt <= 0.0 || f.norm() <= 0.0 || !f.iter().all(|v| v.is_finite()) {
        return Err(RadioNavError::NoTilt { tdb_s: t });
    }
    let d = -f.normalize(); // gravity (down) in rover axes
    let pitch = (-d.x).clamp(-1.0, 1.0).asin();
    let roll = d.y.atan2(d.z);
    Ok(Rotation3::from_euler_angles(roll, pitch, 0.0))
}

/// Resects the rover at the first site (site of the first panorama image).
pub fn resect(ds: &Dataset) -> Result<Resection> {
    let m = &ds.manifest;
    let first = m.images.iter().find(|i| i.purpose == dataset::manifest::ImagePurpose::Panorama);
    let Some(first) = first else { return Err(RadioNavError::TooFewLandmarks { found: 0, needed: MIN_LANDMARKS }) };
    let site = first.site;
    let mut sights = Vec::new();
    let mut names = Vec::new();
    let mut georef = None;
    for l in &m.landmarks {
        let (elev, elev_sigma) = l.elevation_m.map_or((0.0, NO_ELEVATION_SIGMA_M), |e| (e, ELEVATION_SIGMA_M));
        let Some(orb) = m.orbital_images.iter().find(|o| o.id == l.orbital_image) else { continue };
        let g = &orb.georeference;
        georef.get_or_insert_with(|| g.clone());
        for s in &l.surface {
            let Some(img) = m.images.iter().find(|i| i.id == s.image && i.site == site) else { continue };
            let ray = img
                .model_rover
                .unproject(&Point2::new(s.pixel[0], s.pixel[1]))
                .map_err(|source| RadioNavError::Camera { image: img.id.clone(), source })?;
            let ifov = img.model_rover.cahv_info().map_or(1.0e-3, |c| 1.0 / c.hs.max(1.0));
            sights.push(Sight {
                landmark: l.id.clone(),
                image: img.id.clone(),
                origin: ray.origin,
                dir: ray.direction,
                target_ned: Vector3::new(l.map_en_m[1], l.map_en_m[0], -elev),
                sigma_rad: SIGHTING_SIGMA_PX * ifov,
                sigma_h_m: ORBITAL_PICK_SIGMA_PX * g.gsd_m,
                sigma_v_m: (ORBITAL_PICK_SIGMA_PX * g.gsd_m).hypot(elev_sigma),
            });
            if !names.contains(&l.id) {
                names.push(l.id.clone());
            }
        }
    }
    if names.len() < MIN_LANDMARKS {
        return Err(RadioNavError::TooFewLandmarks { found: names.len(), needed: MIN_LANDMARKS });
    }
    let Some(georef) = georef else { return Err(RadioNavError::TooFewLandmarks { found: 0, needed: MIN_LANDMARKS }) };
    let r_tilt = tilt(ds, first.tdb_s)?;
    // Unknowns: north, east, down of the rover in the map's NED, heading. Start from the map
    // position of the a-priori lander, every 30° of heading; keep the best.
    let [mlat, mlon, mrad] = georef.map_origin_ocentric_deg_deg_m;
    let map_frame = LocalFrame::at_planetocentric(&Planetocentric::from_degrees(mlat, mlon, mrad)?)?;
    let [plat, plon, prad] = m.landing_site.lander_ocentric_deg_deg_m;
    let prior_lsc = map_frame.mbf_to_lsc(&Planetocentric::from_degrees(plat, plon, prad)?.to_xyz());
    let residuals = |x: &[f64; 4]| -> (DVector<f64>, DMatrix<f64>) {
        let n = sights.len();
        let (mut r, mut h) = (DVector::zeros(2 * n + 1), DMatrix::zeros(2 * n + 1, 4));
        r[2 * n] = -x[2] / ROVER_HEIGHT_PRIOR_SIGMA_M;
        h[(2 * n, 2)] = 1.0 / ROVER_HEIGHT_PRIOR_SIGMA_M;
        let f = |x: &[f64; 4], s: &Sight| -> [f64; 2] {
            let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), x[3]) * r_tilt;
            let c = Vector3::new(x[0], x[1], x[2]) + rot * s.origin;
            let d = rot * s.dir;
            let to = (s.target_ned - c).normalize();
            let u = d.cross(&Vector3::z()).try_normalize(1e-9).unwrap_or_else(Vector3::x);
            let v = d.cross(&u);
            [to.dot(&u), to.dot(&v)]
        };
        for (k, s) in sights.iter().enumerate() {
            let dist = (s.target_ned - Vector3::new(x[0], x[1], x[2])).norm().max(1.0);
            // u is horizontal (azimuth), v mostly vertical (elevation).
            let wu = 1.0 / s.sigma_rad.hypot(s.sigma_h_m / dist);
            let wv = 1.0 / s.sigma_rad.hypot(s.sigma_v_m / dist);
            let f0 = f(x, s);
            r[2 * k] = -f0[0] * wu;
            r[2 * k + 1] = -f0[1] * wv;
            for j in 0..4 {
                let step = if j == 3 { 1e-6 } else { 1e-3 };
                let mut xp = *x;
                xp[j] += step;
                let fp = f(&xp, s);
                h[(2 * k, j)] = (fp[0] - f0[0]) / step * wu;
                h[(2 * k + 1, j)] = (fp[1] - f0[1]) / step * wv;
            }
        }
        (r, h)
    };
    // The first landmark behind its camera at `x` (the residuals cannot tell a direction from its
    // opposite, so a start can converge on the mirror image of the geometry).
    let behind = |x: &[f64; 4]| {
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), x[3]) * r_tilt;
        sights.iter().find(|s| {
            let c = Vector3::new(x[0], x[1], x[2]) + rot * s.origin;
            (s.target_ned - c).dot(&(rot * s.dir)) <= 0.0
        })
    };
    let mut best: Option<([f64; 4], f64, DMatrix<f64>)> = None;
    let mut mirrored = None;
    for start in 0..12 {
        let mut x = [prior_lsc.y, prior_lsc.x, -prior_lsc.z, f64::from(start) * 30f64.to_radians()];
        let mut ok = false;
        for _ in 0..30 {
            let (r, h) = residuals(&x);
            let normal = h.transpose() * &h;
            let Some(chol) = normal.clone().cholesky() else { break };
            let dx = chol.solve(&(h.transpose() * &r));
            if !dx.iter().all(|v| v.is_finite()) {
                break;
            }
            for j in 0..4 {
                x[j] += dx[j].clamp(-500.0, 500.0);
            }
            if dx.norm() < 1e-6 {
                ok = true;
                break;
            }
        }
        if !ok {
            continue;
        }
        // Only a solution with every landmark in front of its camera is one.
        if let Some(s) = behind(&x) {
            mirrored.get_or_insert((s.landmark.clone(), s.image.clone()));
            continue;
        }
        let (r, h) = residuals(&x);
        let cost = r.norm_squared();
        if best.as_ref().is_none_or(|b| cost < b.1) {
            best = Some((x, cost, h.transpose() * &h));
        }
    }
    let Some((x, _, normal)) = best else {
        return Err(match mirrored {
            Some((landmark, image)) => RadioNavError::LandmarkBehindCamera { landmark, image },
            None => RadioNavError::NotConverged { what: "resection", iterations: 30, step_m: f64::NAN },
        });
    };
    let cov_ned = normal.try_inverse().ok_or(RadioNavError::Singular { what: "resection" })?;
    // NED → ENU for the map-frame result.
    let p = Matrix4::new(0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let cov4 = Matrix4::from_fn(|i, j| cov_ned[(i, j)]);
    let covariance = p * cov4 * p.transpose();
    let enu = Vector3::new(x[1], x[0], -x[2]);
    let p_mbf = map_frame.lsc_to_mbf(&enu);
    let r_lsc = map_frame.t_mbf_lsc().rotation_matrix();
    let cov_enu = Matrix3::from_fn(|i, j| covariance[(i, j)]);
    let tie = Matrix3::from_diagonal(&Vector3::new(
        georef.sigma_m.powi(2),
        georef.sigma_m.powi(2),
        TIE_VERTICAL_SIGMA_M.powi(2),
    ));
    let noise = r_lsc * cov_enu * r_lsc.transpose();
    let total = r_lsc * (cov_enu + tie) * r_lsc.transpose();
    let absolute = Fix::from_position(p_mbf, total, noise, Vec::new(), first.tdb_s)?;
    Ok(Resection {
        position_map_enu_m: enu,
        heading_rad: x[3].rem_euclid(std::f64::consts::TAU),
        covariance,
        absolute,
        landmarks: names,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::panic)]
    use camera::{Cahv, CameraModel};
    use dataset::manifest::*;
    use dataset::telemetry::ImuSample;

    use super::*;

    const ORIGIN: [f64; 3] = [-14.5692, 175.4729, 3_394_100.0];

    fn rotation(heading: f64) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), heading) * Rotation3::from_euler_angles(0.03, -0.05, 0.0)
    }

    /// A rover at `p` (map NED) with heading 40°, tilted, sighting `landmarks` (map NED) exactly.
    fn dataset(p: Vector3<f64>, landmarks: &[Vector3<f64>]) -> Dataset {
        let rot = rotation(40f64.to_radians());
        let c = Vector3::new(0.5, 0.3, -1.5);
        let mut images = Vec::new();
        let mut lms = Vec::new();
        for (k, l) in landmarks.iter().enumerate() {
            let in_rover = rot.inverse() * (l - p);
            let az = (in_rover - c).y.atan2((in_rover - c).x);
            let a = Vector3::new(az.cos(), az.sin(), 0.0);
            let (hp, vp) = (Vector3::new(-az.sin(), az.cos(), 0.0), Vector3::z());
            let model = CameraModel::Cahv(Cahv { c, a, h: hp * 300.0 + a * 128.0, v: vp * 300.0 + a * 128.0 });
            let px = model.project(&in_rover).unwrap();
            let id = format!("pano_{k}");
            images.push(ImageRecord {
                id: id.clone(),
                file: String::new(),
                camera: "navcam_left".into(),
                model_rover: model,
                sol: 1,
                tdb_s: 1000.0 + k as f64,
                site: 0,
                drive: 0,
                purpose: ImagePurpose::Panorama,
                telemetry_pose: None,
                stereo_partner: None,
                mast_az_el_deg: None,
            });
            lms.push(Landmark {
                id: format!("lm{k}"),
                kind: "hill top".into(),
                orbital_image: "ctx".into(),
                orbital_pixel: [0.0, 0.0],
                map_en_m: [l.y, l.x],
                elevation_m: Some(-l.z),
                surface: vec![LandmarkSighting { image: id, pixel: [px.x, px.y] }],
            });
        }
        let f = rot.inverse() * Vector3::new(0.0, 0.0, -3.71 * 0.125);
        let imu = (0..10)
            .map(|k| ImuSample {
                tdb_s: 900.0 + f64::from(k),
                dt_s: 0.125,
                delta_angle_rad: [0.0; 3],
                delta_velocity_m_s: f.into(),
            })
            .collect();
        let manifest = Manifest {
            format_version: FORMAT_VERSION,
            name: "resection".into(),
            mission: "synthetic".into(),
            scenario: None,
            seed: None,
            landing_site: LandingSite {
                name: "t".into(),
                lander_ocentric_deg_deg_m: ORIGIN,
                lander_sigma_m: 100.0,
                rotation_model: "li2004".into(),
                landing_utc: "2004-01-04T04:35:00Z".into(),
            },
            cameras: vec![],
            rover: None,
            sites: vec![],
            drives: vec![],
            images,
            telemetry: TelemetryFiles::default(),
            orbital_images: vec![OrbitalImage {
                id: "ctx".into(),
                file: String::new(),
                width: 100,
                height: 100,
                georeference: Georeference {
                    map_origin_ocentric_deg_deg_m: ORIGIN,
                    easting_of_first_pixel_m: 0.0,
                    northing_of_first_pixel_m: 0.0,
                    gsd_m: 0.5,
                    sigma_m: 100.0,
                },
            }],
            orbital_dtms: vec![],
            landmarks: lms,
            truth: None,
            radio: None,
        };
        Dataset { root: ".".into(), manifest, imu, encoders: vec![], sun: vec![], radio: None }
    }

    fn landmarks() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(300.0, 50.0, -12.0),
            Vector3::new(-120.0, 220.0, -4.0),
            Vector3::new(-60.0, -350.0, -20.0),
            Vector3::new(150.0, -200.0, -2.0),
            Vector3::new(40.0, 500.0, -30.0),
        ]
    }

    #[test]
    fn exact_sightings_give_the_rover_position_and_heading() {
        let p = Vector3::new(12.0, -7.0, 0.4);
        let r = resect(&dataset(p, &landmarks())).unwrap();
        // Exact pixels: the only errors are the iteration's, far below a millimetre.
        let want = Vector3::new(p.y, p.x, -p.z);
        assert!((r.position_map_enu_m - want).norm() < 1e-3, "{:?}", r.position_map_enu_m);
        assert!((r.heading_rad - 40f64.to_radians()).abs() < 1e-5, "{}", r.heading_rad.to_degrees());
        // Absolute: σ carries the 100 m map tie.
        assert!(r.absolute.sigma_m() > 100.0 && r.absolute.sigma_m() < 200.0);
        assert!(r.covariance[(0, 0)] > 0.0 && r.covariance[(3, 3)] > 0.0);
    }

    #[test]
    fn too_few_landmarks_and_a_landmark_behind_the_camera_are_named() {
        let p = Vector3::new(12.0, -7.0, 0.4);
        match resect(&dataset(p, &landmarks()[..2])) {
            Err(RadioNavError::TooFewLandmarks { found: 2, needed: 3 }) => {}
            other => panic!("{other:?}"),
        }
        let mut ds = dataset(p, &landmarks());
        // Landmark 1's map position moved to the other side of the rover: its sighting now looks away.
        let l = &mut ds.manifest.landmarks[1];
        l.map_en_m = [2.0 * p.y - l.map_en_m[0], 2.0 * p.x - l.map_en_m[1]];
        match resect(&ds) {
            Err(RadioNavError::LandmarkBehindCamera { landmark, .. }) => assert_eq!(landmark, "lm1"),
            other => panic!("{other:?}"),
        }
        let mut ds = dataset(p, &landmarks());
        ds.imu.clear();
        assert!(matches!(resect(&ds), Err(RadioNavError::NoTilt { .. })));
    }
}
