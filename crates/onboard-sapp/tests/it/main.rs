//! The onboard estimator on the simulator's rover (slip, wheel-radius and steering errors, an
//! LN-200-like IMU, 0.2° sun sightings) over rolling ground, scored against the simulated truth.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dataset::manifest::{DriveRecord, LandingSite, RoverConstants, SiteRecord};
use dataset::telemetry::{EncoderSample, ImuSample, SunObservation};
use mars_frames::shape::Planetocentric;
use mars_frames::time::epoch_from_tdb_seconds;
use onboard_sapp::attitude::{heading_of, wrap_pi};
use onboard_sapp::{HeadingSource, ImageEpoch, SappConfig, SappInput, estimate};
use sim::rover::{DriveCommand, DrivePlan, RoverConfig, RoverNoiseConfig, RoverSim, TruthSample};
use sim::{Ground, Soil};

/// Gentle rolling ground of loose soil: slopes up to ≈ 6°.
struct Rolling;

impl Ground for Rolling {
    fn elevation_m(&self, n: f64, e: f64) -> f64 {
        0.4 * (n / 7.0).sin() + 0.3 * (e / 5.0).cos() + 0.02 * n
    }
    fn soil(&self, _: f64, _: f64) -> Soil {
        Soil::Loose
    }
}

struct Traverse {
    landing: LandingSite,
    rover: RoverConstants,
    sites: Vec<SiteRecord>,
    drives: Vec<DriveRecord>,
    images: Vec<ImageEpoch>,
    imu: Vec<ImuSample>,
    encoders: Vec<EncoderSample>,
    sun: Vec<SunObservation>,
    truth: Vec<TruthSample>,
    /// True site origins and path length to them.
    site_truth: Vec<(nalgebra::Vector3<f64>, f64)>,
}

fn simulate(plans: &[Vec<DriveCommand>], seed: u64) -> Traverse {
    let config = RoverConfig { initial_heading_deg: 35.0, ..RoverConfig::default() };
    let mut rover = RoverSim::new(config, RoverNoiseConfig::default(), seed).unwrap();
    let lander = rover.lander_frame().origin_mbf;
    let c = Planetocentric::from_xyz(&lander).unwrap();
    let landing = LandingSite {
        name: "rolling".into(),
        lander_ocentric_deg_deg_m: [c.lat_rad.to_degrees(), c.lon_east_rad.to_degrees(), c.radius_m],
        lander_sigma_m: 100.0,
        rotation_model: "li2004".into(),
        landing_utc: "2004-01-04T04:35:00Z".into(),
    };
    // A morning of sol 2 when the sun stands 35°–45° high.
    let t_land = mars_frames::time::parse_utc("2004-01-04T04:35:00Z").unwrap().to_tdb_seconds();
    let frame = *rover.lander_frame();
    let elevation = |t: f64| {
        let sun = mars_frames::solar::sun_at(
            &mars_frames::solar::MarsSolarTime::at(epoch_from_tdb_seconds(t).unwrap()),
            &frame,
        );
        sun.elevation_deg
    };
    let mut t = (0..300)
        .map(|k| t_land + 88_775.0 + f64::from(k) * 300.0)
        .find(|&t| (35.0..45.0).contains(&elevation(t)) && elevation(t + 300.0) > elevation(t))
        .unwrap();
    let mut tr = Traverse {
        landing,
        rover: RoverConstants {
            wheel_radius_m: 0.125,
            encoder_counts_per_rev: 96_000.0,
            wheel_positions_rover_m: [
                [0.70, -0.58, 0.0],
                [0.0, -0.58, 0.0],
                [-0.65, -0.58, 0.0],
                [0.70, 0.58, 0.0],
                [0.0, 0.58, 0.0],
                [-0.65, 0.58, 0.0],
            ],
            imu_interval_s: 0.125,
        },
        sites: vec![SiteRecord { id: 0, sol: 2, parent: None, telemetry_pose: None }],
        drives: Vec::new(),
        images: Vec::new(),
        imu: Vec::new(),
        encoders: Vec::new(),
        sun: Vec::new(),
        truth: Vec::new(),
        site_truth: Vec::new(),
    };
    let mut distance = 0.0;
    for (k, commands) in plans.iter().enumerate() {
        let site = k as u32;
        tr.images.push(ImageEpoch { id: format!("pano{site}"), tdb_s: t - 60.0, site });
        let record =
            rover.drive(&Rolling, &DrivePlan::new(commands.clone()), epoch_from_tdb_seconds(t).unwrap()).unwrap();
        assert!(record.halted.is_none());
        if k == 0 {
            tr.site_truth.push((record.truth[0].t_site_rover.translation(), 0.0));
        }
        let last = *record.truth.last().unwrap();
        distance += last.distance_m;
        tr.drives.push(DriveRecord {
            id: 1,
            site,
            sol: 2,
            start_tdb_s: record.start_tdb_s,
            end_tdb_s: last.tdb_s,
            commanded_length_m: last.commanded_distance_m,
        });
        tr.imu.extend(record.imu.iter().map(|s| ImuSample {
            tdb_s: s.tdb_s,
            dt_s: s.dt_s,
            delta_angle_rad: s.delta_angle_rad.into(),
            delta_velocity_m_s: s.delta_velocity_m_s.into(),
        }));
        // Consecutive drives share the instant of the rover at rest: keep one encoder sample.
        let from = usize::from(tr.encoders.last().is_some_and(|e| e.tdb_s >= record.encoders[0].tdb_s));
        tr.encoders.extend(record.encoders[from..].iter().map(|s| EncoderSample {
            tdb_s: s.tdb_s,
            wheel_counts: s.wheel_counts,
            steer_rad: s.steer_rad,
        }));
        tr.sun.extend(record.sun.iter().map(|s| SunObservation {
            tdb_s: s.tdb_s,
            direction_rover: s.sun_rover.into(),
            sigma_rad: 0.2f64.to_radians(),
        }));
        tr.truth.extend(record.truth.iter().copied());
        tr.sites.push(SiteRecord { id: site + 1, sol: 2, parent: Some(site), telemetry_pose: None });
        tr.site_truth.push((last.t_site_rover.translation(), distance));
        t = last.tdb_s + 1800.0;
    }
    tr.images.push(ImageEpoch { id: format!("pano{}", plans.len()), tdb_s: t - 1700.0, site: plans.len() as u32 });
    tr
}

fn input(tr: &Traverse) -> SappInput<'_> {
    SappInput {
        landing_site: &tr.landing,
        rover: Some(&tr.rover),
        sites: &tr.sites,
        drives: &tr.drives,
        images: &tr.images,
        imu: &tr.imu,
        encoders: &tr.encoders,
        sun: &tr.sun,
    }
}

fn plans() -> Vec<Vec<DriveCommand>> {
    use DriveCommand::*;
    vec![
        vec![SunSighting, Straight { distance_m: 12.0 }, Arc { radius_m: 6.0, turn_deg: 45.0 }],
        vec![SunSighting, TurnInPlace { turn_deg: -70.0 }, Straight { distance_m: 10.0 }],
        // No sun sighting at this site: the heading is carried by the gyros.
        vec![Arc { radius_m: 8.0, turn_deg: -30.0 }, Straight { distance_m: 8.0 }],
    ]
}

#[test]
fn simulated_traverse_is_followed_within_the_onboard_error_budget() {
    let tr = simulate(&plans(), 11);
    let sol = estimate(&input(&tr), &SappConfig::default()).unwrap();
    // Attitude: the sun fixes (0.2° sightings, ≈ 45° sun) put the heading within 0.5° and the
    // accelerometers the tilt within 0.15° (their 300 µg bias is 0.045° of tilt per axis, 1σ).
    for f in &sol.attitude_fixes {
        let truth = tr.truth.iter().find(|s| (s.tdb_s - f.tdb_s).abs() < 1e-6).unwrap();
        let dpsi = wrap_pi(f.heading_rad - truth.heading_rad).to_degrees();
        assert!(dpsi.abs() < 0.5, "site {}: heading error {dpsi}°", f.site);
        let droll = (f.tilt.roll_rad - truth.roll_rad).to_degrees();
        let dpitch = (f.tilt.pitch_rad - truth.pitch_rad).to_degrees();
        assert!(droll.abs() < 0.15 && dpitch.abs() < 0.15, "site {}: roll {droll}°, pitch {dpitch}°", f.site);
    }
    assert!(matches!(sol.attitude_fixes[0].source, HeadingSource::Sun { sightings: 1 }));
    assert!(matches!(sol.attitude_fixes[1].source, HeadingSource::SunAndGyro { sightings: 1 }));
    assert_eq!(sol.attitude_fixes[2].source, HeadingSource::Gyro);
    assert!(sol.warnings.iter().any(|w| w.contains("site 2") && w.contains("gyros")), "{:?}", sol.warnings);
    // The gyro-propagated heading at every sample stays within 0.5° of truth (1 °/h bias, Mars'
    // rate removed: without that removal it would drift by up to 1° per hour).
    for (s, t) in sol.samples.iter().zip(tr.truth.iter().filter(|t| sol.samples.iter().any(|s| s.tdb_s == t.tdb_s))) {
        assert!((s.tdb_s - t.tdb_s).abs() < 1e-9);
        let dpsi = wrap_pi(heading_of(&s.pose.t_s_rover.rotation()) - t.heading_rad).to_degrees();
        assert!(dpsi.abs() < 0.5, "t = {}: heading error {dpsi}°", s.tdb_s);
    }
    // Position: no slip estimation, so the error is the slip's few per cent (loose soil) plus the
    // wheel-radius error: within 12 % of the distance (seeds 1–8 give at most 9.4 %, seed 6 at
    // 15 m) and within 3 σ of the predicted covariance at every site past 10 m.
    for (id, (p_true, dist)) in tr.site_truth.iter().enumerate() {
        let s = sol.sites[&(id as u32)];
        let err = (s.t_s_site.translation() - p_true).norm();
        if *dist > 10.0 {
            assert!(err / dist < 0.12, "site {id}: {err} m over {dist} m");
            assert!(err < 3.0 * s.sigma_m(), "site {id}: {err} m vs σ {} m", s.sigma_m());
        } else {
            assert!(err < 0.8, "site {id}: {err} m");
        }
    }
    // And the error is not nothing: slip is there and SAPP does not see it (> 0.3 % at the end).
    let (p_end, d_end) = tr.site_truth.last().unwrap();
    let last = sol.sites[&(tr.site_truth.len() as u32 - 1)];
    assert!((last.t_s_site.translation() - p_end).norm() / d_end > 0.003);
    // Every image has a pose; the last panorama sits at its site's origin.
    assert_eq!(sol.image_poses.len(), tr.images.len());
    assert!(sol.image_poses[&format!("pano{}", plans().len())].t_site_rover.translation().norm() < 1e-9);
}
