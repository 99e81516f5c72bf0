//! The radio stage: the lander (and parked-rover) fixes from the dataset's tracking, the
//! orbital-landmark resection of the first rover position, their fusion, and their scores against
//! truth (`report.json`'s `radio`).
//!
//! Passes are grouped by where the rover rests: the passes between the same two drives locate the
//! same point (the first group: the rover on the lander, sol 1).

use dataset::radio::{LinkKind, RadioData, TrackingRecord};
use dataset::{Dataset, Truth};
use mars_frames::local::LocalFrame;
use mars_frames::rotation::RotationModel;
use mars_frames::shape::Planetocentric;
use nalgebra::Vector3;
use radio_nav::{Fix, Geometry, Resection, SolveConfig};
use serde::Serialize;

/// One fix as `report.json` and `roverloc radio --json` give it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RadioFixReport {
    /// `xband_doppler`, `xband_doppler_range`, `uhf_doppler`, `orbital_landmarks` or `combined`.
    pub method: String,
    /// Sol of the data (the first pass's).
    pub sol: u32,
    /// Passes used (empty for landmarks).
    pub passes: Vec<u32>,
    /// Planetocentric latitude, deg.
    pub lat_deg: f64,
    /// East longitude, deg.
    pub lon_east_deg: f64,
    /// Radius, m.
    pub radius_m: f64,
    /// Body-fixed position, m.
    pub position_mbf_m: [f64; 3],
    /// √trace of the covariance (rotation model and ephemerides considered), m.
    pub sigma_m: f64,
    /// 1-σ north, east, up, m.
    pub sigma_neu_m: [f64; 3],
    /// √trace of the covariance of the noise alone (the inertial accuracy), m.
    pub sigma_noise_m: f64,
    /// Noise 1-σ of the distance from the spin axis, the east component, the distance from the equator, m.
    pub sigma_noise_cylindrical_m: [f64; 3],
    /// Rover heading, deg from north (landmark resection only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// Rover position in the orbital map frame, easting, northing, up, m (landmark resection only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map_enu_m: Option<[f64; 3]>,
    /// |estimate − truth|, m (with truth).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_m: Option<f64>,
    /// Estimate − truth in north, east, up, m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_neu_m: Option<[f64; 3]>,
    /// Estimate − truth carried into the rotation model's frame (what the data fix; radio only), m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_model_frame_m: Option<f64>,
    /// Error of the distance from the spin axis, the east component and the distance from the
    /// equator, in the model's frame, m (radio only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_model_frame_cylindrical_m: Option<[f64; 3]>,
    /// Error in the orbital map frame (landmarks only: the map tie's error removed), m.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_map_m: Option<f64>,
    /// Heading error, deg (landmarks only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heading_error_deg: Option<f64>,
}

/// The section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RadioReport {
    /// The fixes.
    pub fixes: Vec<RadioFixReport>,
    /// Methods that could not be computed, with why.
    pub failures: Vec<String>,
}

/// A fix before scoring.
#[derive(Debug, Clone)]
struct Estimate {
    method: &'static str,
    sol: u32,
    fix: Fix,
    resection: Option<Resection>,
}

fn rest_group(ds: &Dataset, t: f64) -> usize {
    ds.manifest.drives.iter().filter(|d| d.end_tdb_s <= t).count()
}

fn estimates(ds: &Dataset) -> (Vec<Estimate>, Vec<String>) {
    let mut out = Vec::new();
    let mut failures = Vec::new();
    let model = RotationModel::by_name(&ds.manifest.landing_site.rotation_model);
    let [lat, lon, rad] = ds.manifest.landing_site.lander_ocentric_deg_deg_m;
    let prior = Planetocentric::from_degrees(lat, lon, rad).map(|p| p.to_xyz());
    let mut sol1_radio: Option<Fix> = None;
    if let (Some(radio), Ok(model), Ok(prior)) = (&ds.radio, model, prior) {
        let geo = Geometry::new(radio, model);
        let cfg = SolveConfig {
            prior_sigma_m: ds.manifest.landing_site.lander_sigma_m.max(1_000.0),
            ..SolveConfig::default()
        };
        let mut groups: Vec<usize> = radio.section.passes.iter().map(|p| rest_group(ds, p.start_tdb_s)).collect();
        groups.sort_unstable();
        groups.dedup();
        for g in groups {
            let in_group: Vec<&dataset::radio::PassRecord> =
                radio.section.passes.iter().filter(|p| rest_group(ds, p.start_tdb_s) == g).collect();
            let sol = in_group.first().map_or(0, |p| p.sol);
            let ids: Vec<u32> = in_group.iter().map(|p| p.id).collect();
            let pick = |f: &dyn Fn(&TrackingRecord) -> bool| -> Vec<TrackingRecord> {
                radio.tracking.iter().copied().filter(|t| ids.contains(&t.pass) && f(t)).collect()
            };
            let first_x = in_group.iter().find(|p| p.band == "xband").map(|p| p.id);
            let uhf: Vec<u32> = in_group.iter().filter(|p| p.band == "uhf").map(|p| p.id).take(2).collect();
            let mut runs: Vec<(&'static str, Vec<TrackingRecord>)> = Vec::new();
            if let Some(x) = first_x {
                runs.push(("xband_doppler", pick(&|t| t.pass == x && t.kind == LinkKind::XbandDoppler)));
                if radio.tracking.iter().any(|t| ids.contains(&t.pass) && t.kind == LinkKind::XbandRange) {
                    runs.push(("xband_doppler_range", pick(&|t| t.kind != LinkKind::UhfDoppler)));
                }
            }
            if !uhf.is_empty() {
                runs.push(("uhf_doppler", pick(&|t| uhf.contains(&t.pass))));
            }
            if g == 0 && runs.len() > 1 {
                runs.push(("combined", pick(&|_| true)));
            }
            for (method, obs) in runs {
                match radio_nav::solve(&geo, &obs, &prior, &cfg) {
                    Ok(fix) => {
                        if g == 0 && method == "combined" {
                            sol1_radio = Some(fix.clone());
                        }
                        out.push(Estimate { method, sol, fix, resection: None });
                    }
                    Err(e) => failures.push(format!("{method} (sol {sol}): {e}")),
                }
            }
        }
    }
    match radio_nav::resect(ds) {
        Ok(r) => {
            let sol = ds.manifest.images.first().map_or(1, |i| i.sol);
            out.push(Estimate {
                method: "orbital_landmarks",
                sol,
                fix: r.absolute.clone(),
                resection: Some(r.clone()),
            });
            // The combined fix: the sol-1 radio solution fused with the landmarks' absolute fix.
            if let Some(radio_fix) = &sol1_radio {
                match radio_nav::fuse(&[radio_fix, &r.absolute]) {
                    Ok(f) => {
                        out.retain(|e| e.method != "combined");
                        out.push(Estimate { method: "combined", sol: 1, fix: f, resection: None });
                    }
                    Err(e) => failures.push(format!("combined: {e}")),
                }
            }
        }
        Err(e) => failures.push(format!("orbital_landmarks: {e}")),
    }
    (out, failures)
}

fn report_of(e: &Estimate) -> RadioFixReport {
    let f = &e.fix;
    let n = f.covariance_neu_m2;
    RadioFixReport {
        method: e.method.into(),
        sol: e.sol,
        passes: f.passes.clone(),
        lat_deg: f.lat_deg,
        lon_east_deg: f.lon_east_deg,
        radius_m: f.radius_m,
        position_mbf_m: f.position_mbf_m.into(),
        sigma_m: f.sigma_m(),
        sigma_neu_m: [n[(0, 0)].sqrt(), n[(1, 1)].sqrt(), n[(2, 2)].sqrt()],
        sigma_noise_m: f.noise_covariance_mbf_m2.trace().max(0.0).sqrt(),
        sigma_noise_cylindrical_m: f.noise_sigma_cylindrical_m,
        heading_deg: e.resection.as_ref().map(|r| r.heading_rad.to_degrees()),
        map_enu_m: e.resection.as_ref().map(|r| r.position_map_enu_m.into()),
        error_m: None,
        error_neu_m: None,
        error_model_frame_m: None,
        error_model_frame_cylindrical_m: None,
        error_map_m: None,
        heading_error_deg: None,
    }
}

/// The fixes of a dataset without scoring (what `roverloc radio` prints).
pub fn fixes(ds: &Dataset) -> RadioReport {
    let (est, failures) = estimates(ds);
    RadioReport { fixes: est.iter().map(report_of).collect(), failures }
}

/// The fixes scored against truth (`None` when the dataset has neither radio nor landmarks).
pub fn run(ds: &Dataset, truth: Option<&Truth>) -> Option<RadioReport> {
    if ds.radio.is_none() && ds.manifest.landmarks.is_empty() {
        return None;
    }
    let (est, failures) = estimates(ds);
    let mut fixes = Vec::new();
    for e in &est {
        let mut r = report_of(e);
        if let Some(t) = truth {
            score(ds, t, e, &mut r);
        }
        fixes.push(r);
    }
    Some(RadioReport { fixes, failures })
}

fn score(ds: &Dataset, t: &Truth, e: &Estimate, r: &mut RadioFixReport) {
    let Some(summary) = &t.summary else { return };
    let Ok(lander) = LocalFrame::at(Vector3::from(summary.lander_mbf_m)) else { return };
    // The rover at the first panorama (where the landmarks were sighted; on sol 1, the radio's place).
    let first_pano = ds.manifest.images.iter().find(|i| i.purpose == dataset::manifest::ImagePurpose::Panorama);
    let pano_pose =
        first_pano.and_then(|i| t.image_poses.iter().find(|p| p.image == i.id)).map(|p| p.t_s_rover.to_isometry());
    let site0 = pano_pose.map_or_else(
        || summary.sites.first().map_or(Vector3::zeros(), |s| Vector3::from(s.t_s_site.position_m)),
        |q| q.translation.vector,
    );
    let radio_truth = t.radio.as_ref();
    let truth_mbf = match (e.method, radio_truth, e.fix.passes.first()) {
        ("orbital_landmarks", _, _) | (_, None, _) | (_, _, None) => lander.s_to_mbf(&site0),
        (_, Some(rt), Some(p)) => {
            rt.antenna_mbf_m.iter().find(|(id, _)| id == p).map_or(lander.s_to_mbf(&site0), |(_, x)| Vector3::from(*x))
        }
    };
    let d = e.fix.position_mbf_m - truth_mbf;
    r.error_m = Some(d.norm());
    r.error_neu_m = e.fix.neu_of(&d).ok().map(Into::into);
    if let (Some(rt), None) = (radio_truth, &e.resection)
        && let Ok(model) = RotationModel::by_name(&ds.manifest.landing_site.rotation_model)
        && let Ok(ep) = mars_frames::time::epoch_from_tdb_seconds(e.fix.mid_tdb_s)
    {
        let mut true_rot = model.clone();
        true_rot.pole_ra_deg[0] += rt.rotation_error[0];
        true_rot.pole_dec_deg[0] += rt.rotation_error[1];
        true_rot.prime_meridian_deg[0] += rt.rotation_error[2];
        true_rot.prime_meridian_deg[1] += rt.rotation_error[3];
        let in_model = model.m_mbf_icrf(ep) * true_rot.m_mbf_icrf(ep).transpose() * truth_mbf;
        let dm = e.fix.position_mbf_m - in_model;
        r.error_model_frame_m = Some(dm.norm());
        r.error_model_frame_cylindrical_m = Some((radio_nav::solve::cylindrical(&truth_mbf) * dm).into());
    }
    if let Some(res) = &e.resection {
        // The map frame is the true tangent plane shifted by the tie's error.
        let tie = summary.orbital_georeference_error_en_m;
        if let Some(g) = ds.manifest.orbital_images.first().map(|o| &o.georeference)
            && let [la, lo, ra] = g.map_origin_ocentric_deg_deg_m
            && let Ok(origin) = Planetocentric::from_degrees(la, lo, ra)
            && let Ok(map) = LocalFrame::at_planetocentric(&origin)
        {
            let enu_true = map.mbf_to_lsc(&lander.s_to_mbf(&site0)) + Vector3::new(tie[0], tie[1], 0.0);
            r.error_map_m = Some((res.position_map_enu_m - enu_true).norm());
        }
        if let Some(q) = pano_pose {
            let x = q.rotation * Vector3::x();
            let true_heading = x.y.atan2(x.x);
            let dh = (res.heading_rad - true_heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            r.heading_error_deg = Some(dh.to_degrees());
        }
    }
}

/// Everything a fix was made from, for the CLI's table.
pub fn describe(data: Option<&RadioData>) -> String {
    match data {
        None => "no radio tracking in this dataset".into(),
        Some(d) => {
            let count = |k: LinkKind| d.tracking.iter().filter(|t| t.kind == k).count();
            format!(
                "{} passes: {} X-band Doppler, {} range, {} UHF Doppler points",
                d.section.passes.len(),
                count(LinkKind::XbandDoppler),
                count(LinkKind::XbandRange),
                count(LinkKind::UhfDoppler)
            )
        }
    }
}
