//! Tests of whole drives against truth, on simple grounds defined here.

use mars_frames::Epoch;
use mars_frames::local::LocalFrame;
use mars_frames::solar::{MarsSolarTime, sun_at};
use nalgebra::{Point3, Vector2, Vector3};

use super::geometry::{CORNER_WHEELS, wheel_ground_points};
use super::suspension::wheel_centres_rover;
use super::*;
use crate::{Ground, Soil};

/// A plane `e = h0 + dn·north + de·east` of one soil, NaN beyond `extent_m` from the origin.
struct Plane {
    h0: f64,
    dn: f64,
    de: f64,
    soil: Soil,
    extent_m: f64,
}

impl Plane {
    fn flat(soil: Soil) -> Self {
        Self { h0: 0.0, dn: 0.0, de: 0.0, soil, extent_m: f64::INFINITY }
    }
    /// A plane rising `slope_deg` toward the azimuth `toward_deg` (from north, toward east).
    fn tilted(slope_deg: f64, toward_deg: f64, soil: Soil) -> Self {
        let t = slope_deg.to_radians().tan();
        let a = toward_deg.to_radians();
        Self { h0: 2.0, dn: t * a.cos(), de: t * a.sin(), soil, extent_m: f64::INFINITY }
    }
}

impl Ground for Plane {
    fn elevation_m(&self, n: f64, e: f64) -> f64 {
        if n.abs() > self.extent_m || e.abs() > self.extent_m {
            return f64::NAN;
        }
        self.h0 + self.dn * n + self.de * e
    }
    fn soil(&self, _: f64, _: f64) -> Soil {
        self.soil
    }
}

/// Crossed sinusoidal undulations.
struct Waves;
impl Ground for Waves {
    fn elevation_m(&self, n: f64, e: f64) -> f64 {
        0.08 * (n * std::f64::consts::TAU / 2.3).sin() + 0.05 * (e * std::f64::consts::TAU / 1.7 + 0.4).cos()
    }
    fn soil(&self, n: f64, _: f64) -> Soil {
        if n < 2.0 { Soil::Bedrock } else { Soil::Loose }
    }
}

/// Flat ground with one box-shaped rock of `height_m` under the left wheels.
struct Rock {
    height_m: f64,
}
impl Ground for Rock {
    fn elevation_m(&self, n: f64, e: f64) -> f64 {
        if (3.0..3.6).contains(&n) && (-0.8..-0.35).contains(&e) { self.height_m } else { 0.0 }
    }
    fn soil(&self, _: f64, _: f64) -> Soil {
        Soil::Hard
    }
}

fn epoch() -> Epoch {
    mars_frames::time::parse_utc("2004-01-15T12:00:00Z").unwrap()
}

fn exact_rover(seed: u64) -> RoverSim {
    RoverSim::new(RoverConfig::default(), RoverNoiseConfig::zero(), seed).unwrap()
}

fn start(north_m: f64, east_m: f64, heading_deg: f64) -> PlanarPose {
    PlanarPose { north_m, east_m, heading_deg }
}

fn position(t: &TruthSample) -> Vector3<f64> {
    t.t_site_rover.translation()
}

/// Distance each wheel rolled by its encoder, metres.
fn encoder_distance(record: &DriveRecord, i: usize) -> f64 {
    let (a, b) = (record.encoders[0].wheel_counts[i], record.encoders.last().unwrap().wheel_counts[i]);
    (b - a) as f64 / f64::from(record.counts_per_wheel_rev) * std::f64::consts::TAU * record.wheel_radius_m
}

/// Independent contact check: the lowest clearance between each wheel's circle (vertical plane
/// of its heading) and the ground, sampled every 0.1 mm. Zero when the wheel touches.
fn wheel_clearances(ground: &dyn Ground, g: &RoverGeometry, t: &TruthSample, e: &EncoderSample) -> [f64; 6] {
    let centres = wheel_centres_rover(g, t.rocker_rad[0], t.bogie_rad);
    let mut steer = [0.0; 6];
    for (k, &i) in CORNER_WHEELS.iter().enumerate() {
        steer[i] = e.steer_rad[k];
    }
    let r = g.wheel_radius_m;
    std::array::from_fn(|i| {
        let c = t.t_site_rover.transform_point(&Point3::from(centres[i]));
        let f3 = t.t_site_rover.transform_vector(&Vector3::new(steer[i].cos(), steer[i].sin(), 0.0));
        let f = Vector2::new(f3.x, f3.y).normalize();
        let n = 2500;
        (0..=n)
            .map(|j| {
                let s = -r + 2.0 * r * j as f64 / n as f64;
                -c.z - (r * r - s * s).max(0.0).sqrt() - ground.elevation_m(c.x + s * f.x, c.y + s * f.y)
            })
            .fold(f64::INFINITY, f64::min)
    })
}

#[test]
fn straight_drive_on_a_plane_ends_at_its_length_and_encoders_agree() {
    let mut rover = exact_rover(1);
    let plan = DrivePlan::starting_at(start(1.0, 2.0, 0.0), vec![DriveCommand::Straight { distance_m: 10.0 }]);
    let record = rover.drive(&Plane::flat(Soil::Hard), &plan, epoch()).unwrap();
    let end = record.truth.last().unwrap();
    assert!((position(end) - Vector3::new(11.0, 2.0, 0.0)).norm() < 1e-3, "{:?}", position(end));
    assert!(end.heading_rad.abs() < 1e-12 && end.pitch_rad.abs() < 1e-9 && end.roll_rad.abs() < 1e-9);
    assert!((end.distance_m - 10.0).abs() < 1e-9 && (end.commanded_distance_m - 10.0).abs() < 1e-9);
    // 10 m at 5 cm/s at 8 Hz.
    assert_eq!(record.truth.len(), 1601);
    assert_eq!(record.imu.len(), 1600);
    let count_m = std::f64::consts::TAU * 0.125 / f64::from(record.counts_per_wheel_rev);
    for i in 0..6 {
        assert!((encoder_distance(&record, i) - 10.0).abs() <= count_m + 1e-12, "wheel {i}");
    }
    assert!(record.truth.iter().all(|t| t.wheel_slip.iter().all(|s| s.abs() < 1e-12)));
}

#[test]
fn arc_ends_where_geometry_says_and_wheels_roll_their_own_radii() {
    let mut rover = exact_rover(2);
    let (radius, turn_deg, h0) = (4.0, 75.0, 30.0f64);
    let plan = DrivePlan::starting_at(start(0.0, 0.0, h0), vec![DriveCommand::Arc { radius_m: radius, turn_deg }]);
    let record = rover.drive(&Plane::flat(Soil::Hard), &plan, epoch()).unwrap();
    let end = record.truth.last().unwrap();
    // Right turn: the centre is to the right of the start heading.
    let (h, a) = (h0.to_radians(), turn_deg.to_radians());
    let centre = Vector2::new(-h.sin(), h.cos()) * radius;
    let p_end = centre + Vector2::new((h + a).sin(), -(h + a).cos()) * radius;
    let p = position(end);
    assert!((Vector2::new(p.x, p.y) - p_end).norm() < 1e-3, "{p:?} vs {p_end:?}");
    assert!((end.heading_rad - (h0 + turn_deg).to_radians()).abs() < 1e-9);
    for (i, q) in wheel_ground_points(&RoverConfig::default().geometry).iter().enumerate() {
        let expected = (q - Vector2::new(0.0, radius)).norm() * a;
        assert!(
            (encoder_distance(&record, i) - expected).abs() < 1e-4,
            "wheel {i}: {} vs {expected}",
            encoder_distance(&record, i)
        );
    }
    // Ackermann: the front corner wheels toe right, the rear ones left.
    let steer = record.encoders.last().unwrap().steer_rad;
    assert!(steer[0] > 0.0 && steer[2] > 0.0 && steer[1] < 0.0 && steer[3] < 0.0);
}

#[test]
fn turn_in_place_changes_heading_only() {
    let mut rover = exact_rover(3);
    let plan = DrivePlan::starting_at(start(5.0, -3.0, 10.0), vec![DriveCommand::TurnInPlace { turn_deg: -120.0 }]);
    let record = rover.drive(&Plane::flat(Soil::Hard), &plan, epoch()).unwrap();
    let end = record.truth.last().unwrap();
    assert!((end.heading_rad - (-110.0f64).to_radians()).abs() < 1e-9);
    assert!((position(end) - Vector3::new(5.0, -3.0, 0.0)).norm() < 1e-9);
    for (i, q) in wheel_ground_points(&RoverConfig::default().geometry).iter().enumerate() {
        let expected = -q.y.signum() * q.norm() * 120f64.to_radians();
        // Left wheels (y < 0) roll backward in a left turn.
        assert!((encoder_distance(&record, i) + expected).abs() < 1e-4, "wheel {i}");
    }
}

#[test]
fn waypoints_are_reached_without_slip() {
    let mut rover = exact_rover(4);
    let plan = DrivePlan::starting_at(
        start(0.0, 0.0, 0.0),
        vec![DriveCommand::GoTo { north_m: 3.0, east_m: 4.0 }, DriveCommand::GoTo { north_m: -2.0, east_m: 4.0 }],
    );
    let record = rover.drive(&Plane::flat(Soil::Bedrock), &plan, epoch()).unwrap();
    let end = position(record.truth.last().unwrap());
    assert!((end - Vector3::new(-2.0, 4.0, 0.0)).norm() < 1e-3, "{end:?}");
    assert!((record.truth.last().unwrap().heading_rad.abs() - std::f64::consts::PI).abs() < 1e-9);
    // The rover continues from where it stopped.
    let record = rover
        .drive(&Plane::flat(Soil::Bedrock), &DrivePlan::new(vec![DriveCommand::Straight { distance_m: 1.0 }]), epoch())
        .unwrap();
    assert!((position(record.truth.last().unwrap()) - Vector3::new(-3.0, 4.0, 0.0)).norm() < 1e-3);
}

#[test]
fn attitude_on_a_tilted_plane_equals_its_slope_and_all_wheels_touch() {
    let g = RoverConfig::default().geometry;
    for (slope, toward, heading) in [(12.0, 0.0, 0.0), (12.0, 90.0, 0.0), (20.0, 35.0, 200.0), (8.0, 300.0, 70.0)] {
        let plane = Plane::tilted(slope, toward, Soil::Hard);
        let mut rover = exact_rover(5);
        let plan = DrivePlan::starting_at(start(0.0, 0.0, heading), vec![DriveCommand::Straight { distance_m: 3.0 }]);
        let record = rover.drive(&plane, &plan, epoch()).unwrap();
        let h = heading.to_radians();
        let grad = Vector2::new(plane.dn, plane.de);
        let a = grad.dot(&Vector2::new(h.cos(), h.sin()));
        let b = grad.dot(&Vector2::new(-h.sin(), h.cos()));
        let pitch = a.atan();
        let roll = (-b * pitch.cos()).atan();
        for (t, e) in record.truth.iter().zip(&record.encoders).step_by(97) {
            assert!(
                (t.pitch_rad - pitch).abs().to_degrees() < 0.01,
                "pitch {} vs {}",
                t.pitch_rad.to_degrees(),
                pitch.to_degrees()
            );
            assert!(
                (t.roll_rad - roll).abs().to_degrees() < 0.01,
                "roll {} vs {}",
                t.roll_rad.to_degrees(),
                roll.to_degrees()
            );
            assert!(t.rocker_rad[0].abs() < 1e-6 && t.bogie_rad.iter().all(|b| b.abs() < 1e-6));
            for (i, c) in wheel_clearances(&plane, &g, t, e).iter().enumerate() {
                assert!(c.abs() < 1e-5, "slope {slope} toward {toward}: wheel {i} clearance {c}");
            }
        }
        // Without slip the rover travels its commanded 3 m along the surface.
        let end = record.truth.last().unwrap();
        assert!((end.distance_m - 3.0).abs() < 1e-3, "{}", end.distance_m);
        assert!((position(end) - position(&record.truth[0])).norm() - 3.0 < 1e-3);
    }
}

#[test]
fn rocker_bogie_climbs_a_rock_with_every_wheel_on_the_ground() {
    let g = RoverConfig::default().geometry;
    let rock = Rock { height_m: 0.10 };
    let mut rover = exact_rover(6);
    let plan = DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::Straight { distance_m: 5.5 }]);
    let record = rover.drive(&rock, &plan, epoch()).unwrap();
    let (mut max_pitch, mut min_pitch, mut max_roll, mut max_rocker, mut max_bogie, mut min_bogie) =
        (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for t in &record.truth {
        let x = position(t).x;
        // LF on the rock, LM and LR not yet: nose up, right side down, left rocker front-up.
        if x + g.front_x_m > 3.1 && x + g.front_x_m < 3.5 && x < 2.9 {
            assert!(t.pitch_rad > 0.0 && t.roll_rad > 0.0 && t.rocker_rad[0] > 0.0, "at {x}: {t:?}");
        }
        // LM on the rock, LF beyond, LR not yet: the left bogie tilts front-up.
        if x > 3.1 && x < 3.5 && x + g.front_x_m > 3.7 && x + g.rear_x_m < 2.9 {
            assert!(t.bogie_rad[0] > 0.0 && t.roll_rad > 0.0, "at {x}: {t:?}");
        }
        max_pitch = max_pitch.max(t.pitch_rad);
        min_pitch = min_pitch.min(t.pitch_rad);
        max_roll = max_roll.max(t.roll_rad);
        max_rocker = max_rocker.max(t.rocker_rad[0]);
        max_bogie = max_bogie.max(t.bogie_rad[0]);
        min_bogie = min_bogie.min(t.bogie_rad[0]);
        assert!(t.bogie_rad[1].abs() < 1e-9, "the right bogie stays level on flat ground");
    }
    assert!(max_pitch.to_degrees() > 1.0 && min_pitch.to_degrees() < -1.0, "{max_pitch} {min_pitch}");
    assert!(max_roll.to_degrees() > 2.0 && max_rocker.to_degrees() > 2.0);
    assert!(max_bogie.to_degrees() > 5.0 && min_bogie.to_degrees() < -5.0);
    // Independent contact check every 8th sample: no wheel floats or sinks by more than 1 mm.
    for (t, e) in record.truth.iter().zip(&record.encoders).step_by(8) {
        for (i, c) in wheel_clearances(&rock, &g, t, e).iter().enumerate() {
            assert!(c.abs() < 1e-3, "at {}: wheel {i} clearance {c}", position(t).x);
        }
    }
}

#[test]
fn wheels_follow_undulating_ground() {
    let g = RoverConfig::default().geometry;
    let mut rover = RoverSim::new(
        RoverConfig::default(),
        RoverNoiseConfig { encoders: EncoderNoiseConfig::zero(), ..RoverNoiseConfig::zero() },
        8,
    )
    .unwrap();
    let plan = DrivePlan::starting_at(
        start(0.0, 0.0, 20.0),
        vec![
            DriveCommand::Arc { radius_m: 6.0, turn_deg: 30.0 },
            DriveCommand::TurnInPlace { turn_deg: -45.0 },
            DriveCommand::Straight { distance_m: 2.0 },
        ],
    );
    let record = rover.drive(&Waves, &plan, epoch()).unwrap();
    let spread = record.truth.iter().map(|t| t.pitch_rad).fold(f64::NEG_INFINITY, f64::max)
        - record.truth.iter().map(|t| t.pitch_rad).fold(f64::INFINITY, f64::min);
    assert!(spread.to_degrees() > 2.0, "{}", spread.to_degrees());
    for (t, e) in record.truth.iter().zip(&record.encoders).step_by(23) {
        for (i, c) in wheel_clearances(&Waves, &g, t, e).iter().enumerate() {
            assert!(c.abs() < 1e-4, "wheel {i} clearance {c}");
        }
    }
    // The zero-noise IMU integrates back to the true attitude.
    let mut r = record.truth[0].t_site_rover.rotation();
    for (imu, t) in record.imu.iter().zip(record.truth.windows(2)) {
        let (r0, r1) = (t[0].t_site_rover.rotation(), t[1].t_site_rover.rotation());
        let r_mid = r0 * nalgebra::UnitQuaternion::from_scaled_axis((r0.inverse() * r1).scaled_axis() * 0.5);
        let earth = r_mid.inverse() * record.omega_mars_site_rad_s * imu.dt_s;
        r *= nalgebra::UnitQuaternion::from_scaled_axis(imu.delta_angle_rad - earth);
    }
    let last = record.truth.last().unwrap().t_site_rover.rotation();
    assert!(r.angle_to(&last) < 1e-9, "{}", r.angle_to(&last));
}

/// Slip seen the way an estimator would: 1 − true distance / encoder distance.
fn drive_slip(ground: &dyn Ground, heading_deg: f64, length_m: f64, seed: u64) -> (f64, f64, DriveRecord) {
    let noise = RoverNoiseConfig { slip: SlipConfig::default(), ..RoverNoiseConfig::zero() };
    let mut rover = RoverSim::new(RoverConfig::default(), noise, seed).unwrap();
    let plan =
        DrivePlan::starting_at(start(0.0, 0.0, heading_deg), vec![DriveCommand::Straight { distance_m: length_m }]);
    let record = rover.drive(ground, &plan, epoch()).unwrap();
    let encoder = (0..6).map(|i| encoder_distance(&record, i)).sum::<f64>() / 6.0;
    let end = record.truth.last().unwrap();
    let max_step =
        record.truth.iter().map(|t| t.wheel_slip.iter().sum::<f64>() / 6.0).fold(f64::NEG_INFINITY, f64::max);
    (1.0 - end.distance_m / encoder, max_step, record)
}

#[test]
fn sand_slope_slip_matches_the_configured_model() {
    let c = SlipConfig::default();
    let slope = 15.0;
    let expected = c.sand.s0 + c.sand.s1_per_deg * (slope - c.sand.theta0_deg);
    let plane = Plane::tilted(slope, 0.0, Soil::Sand);
    let mut slips = Vec::new();
    for seed in 0..4 {
        let (s, _, record) = drive_slip(&plane, 0.0, 20.0, 100 + seed);
        // 400 s of driving is 20 correlation times: σ_mean = σ √(2τ/T) ≈ 0.013; 4σ.
        assert!((s - expected).abs() < 0.05, "seed {seed}: slip {s} vs {expected}");
        // The per-wheel truth agrees with the distance budget.
        let mean_wheel = record.truth[1..].iter().map(|t| t.wheel_slip.iter().sum::<f64>() / 6.0).sum::<f64>()
            / (record.truth.len() - 1) as f64;
        assert!((mean_wheel - s).abs() < 1e-3, "{mean_wheel} vs {s}");
        slips.push(s);
    }
    let mean = slips.iter().sum::<f64>() / slips.len() as f64;
    assert!((mean - expected).abs() < 0.025, "{mean} vs {expected}");
    // Downhill the rover runs ahead of its wheels.
    let (down, _, _) = drive_slip(&plane, 180.0, 10.0, 7);
    assert!(down < c.sand.s0, "{down}");
}

#[test]
fn bedrock_slip_on_flat_ground_is_a_few_percent() {
    let (s, _, _) = drive_slip(&Plane::flat(Soil::Bedrock), 45.0, 20.0, 11);
    assert!(s > 0.0 && s < 0.05, "{s}");
}

#[test]
fn side_slopes_skid_downhill_and_sand_eats_turns() {
    // A 12° slope rising to the west; the rover drives north: it skids east (to its right).
    let plane = Plane::tilted(12.0, 270.0, Soil::Sand);
    let (_, _, record) = drive_slip(&plane, 0.0, 10.0, 21);
    let end = position(record.truth.last().unwrap());
    assert!(end.y > 0.02, "{end:?}");
    let noise = RoverNoiseConfig { slip: SlipConfig::default(), ..RoverNoiseConfig::zero() };
    let mut rover = RoverSim::new(RoverConfig::default(), noise, 22).unwrap();
    let plan = DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::TurnInPlace { turn_deg: 90.0 }]);
    let record = rover.drive(&Plane::flat(Soil::Sand), &plan, epoch()).unwrap();
    let turned = record.truth.last().unwrap().heading_rad.to_degrees();
    let expected = 90.0 * (1.0 - SlipConfig::default().sand.yaw_slip);
    assert!((turned - expected).abs() < 90.0 * 0.04 * 4.0, "{turned} vs {expected}");
}

#[test]
fn report_slip_per_soil() {
    // Mean and maximum slip of 10 m drives, per soil, on the flat and up a 15° slope.
    for soil in [Soil::Bedrock, Soil::Hard, Soil::Loose, Soil::Sand] {
        for slope in [0.0, 15.0] {
            let plane = Plane::tilted(slope, 0.0, soil);
            let (s, max, _) = drive_slip(&plane, 0.0, 10.0, 31);
            println!("slip {soil:?} {slope:>4}°: mean {:5.1} %, max {:5.1} %", 100.0 * s, 100.0 * max);
            assert!(s > -0.2 && s < 0.9);
        }
    }
}

fn stationary_record(noise: ImuNoiseConfig, duration_s: f64, heading_deg: f64) -> (RoverSim, DriveRecord) {
    let mut rover =
        RoverSim::new(RoverConfig::default(), RoverNoiseConfig { imu: noise, ..RoverNoiseConfig::zero() }, 41).unwrap();
    let plan = DrivePlan::starting_at(start(0.0, 0.0, heading_deg), vec![DriveCommand::Wait { duration_s }]);
    let record = rover.drive(&Plane::flat(Soil::Hard), &plan, epoch()).unwrap();
    (rover, record)
}

fn mean_and_std(v: impl Iterator<Item = Vector3<f64>> + Clone) -> (Vector3<f64>, Vector3<f64>) {
    let n = v.clone().count() as f64;
    let mean = v.clone().sum::<Vector3<f64>>() / n;
    let var = v.map(|x| (x - mean).component_mul(&(x - mean))).sum::<Vector3<f64>>() / (n - 1.0);
    (mean, var.map(f64::sqrt))
}

#[test]
fn stationary_imu_senses_mars_rotation_and_gravity() {
    let heading = 40.0f64;
    let (rover, record) = stationary_record(ImuNoiseConfig::zero(), 60.0, heading);
    // Mars' spin in the S frame: Ω (cos φ, 0, −sin φ) at geodetic latitude φ (north, east, down).
    let lat = rover.lander_frame().geodetic_lat_rad;
    let omega = 350.891_982_26f64.to_radians() / 86_400.0;
    let omega_s = Vector3::new(lat.cos(), 0.0, -lat.sin()) * omega;
    assert!((record.omega_mars_site_rad_s - omega_s).norm() < 1e-6 * omega);
    let h = heading.to_radians();
    let omega_rover = Vector3::new(h.cos() * omega_s.x, -h.sin() * omega_s.x, omega_s.z);
    let g = RoverConfig::default().gravity_m_s2;
    for s in &record.imu {
        assert!((s.delta_angle_rad / s.dt_s - omega_rover).norm() < 1e-7 * omega, "{:?}", s.delta_angle_rad / s.dt_s);
        // Specific force up (the ground's reaction), i.e. along −Z of the rover frame.
        assert!((s.delta_velocity_m_s / s.dt_s - Vector3::new(0.0, 0.0, -g)).norm() < 1e-12);
    }

    // With LN-200 errors: the averages land on truth + bias within 4σ of their white noise, and
    // the per-sample scatter matches the configured random walks.
    let noise = ImuNoiseConfig { gyro_quantum_rad: 0.0, accel_quantum_m_s: 0.0, ..ImuNoiseConfig::default() };
    let duration = 3_600.0;
    let (rover, record) = stationary_record(noise, duration, heading);
    let e = *rover.imu_errors();
    let dt = record.dt_s;
    let (mean_w, std_w) = mean_and_std(record.imu.iter().map(|s| s.delta_angle_rad / dt));
    let (mean_f, std_f) = mean_and_std(record.imu.iter().map(|s| s.delta_velocity_m_s / dt));
    let expected_w = omega_rover.component_mul(&(Vector3::repeat(1.0) + e.gyro_scale_factor)) + e.gyro_bias_rad_s;
    let expected_f =
        Vector3::new(0.0, 0.0, -g).component_mul(&(Vector3::repeat(1.0) + e.accel_scale_factor)) + e.accel_bias_m_s2;
    let sigma_w = e.gyro_arw_rad_sqrt_s / duration.sqrt();
    let sigma_f = e.accel_vrw_m_s_sqrt_s / duration.sqrt();
    assert!((mean_w - expected_w).amax() < 4.0 * sigma_w, "{:?} vs {:?} (σ {sigma_w})", mean_w, expected_w);
    assert!((mean_f - expected_f).amax() < 4.0 * sigma_f, "{:?} vs {:?} (σ {sigma_f})", mean_f, expected_f);
    // The bias is visible: 1°/h is ~7 % of Mars' rate.
    assert!(e.gyro_bias_rad_s.norm() > 0.0);
    // Per-sample std of a rate: ARW / √Δt; 28 800 samples give it to ~0.4 %, checked to 3 %.
    for k in 0..3 {
        assert!((std_w[k] / (e.gyro_arw_rad_sqrt_s / dt.sqrt()) - 1.0).abs() < 0.03, "{std_w:?}");
        assert!((std_f[k] / (e.accel_vrw_m_s_sqrt_s / dt.sqrt()) - 1.0).abs() < 0.03, "{std_f:?}");
    }
    // 0.07°/√h and 0.03 m/s/√h in SI.
    assert!((e.gyro_arw_rad_sqrt_s - 0.07f64.to_radians() / 60.0).abs() < 1e-15);
    assert!((e.accel_vrw_m_s_sqrt_s - 0.0005).abs() < 1e-15);
}

/// An epoch near local noon at the default landing site (LTST 12:00 ± a few minutes).
fn noon_epoch(frame: &LocalFrame, hours_from_noon: f64) -> Epoch {
    let lon = frame.lon_east_rad.to_degrees();
    let mut t = epoch().to_tdb_seconds();
    for _ in 0..5 {
        let ltst = MarsSolarTime::at(Epoch::from_tdb_seconds(t)).ltst_hours(lon);
        let mut d = 12.0 + hours_from_noon - ltst;
        d -= 24.0 * (d / 24.0).round();
        t += d * 3_600.0 * mars_frames::solar::SOL_IN_DAYS;
    }
    Epoch::from_tdb_seconds(t)
}

#[test]
fn noiseless_sun_sighting_is_the_solar_direction_in_the_rover_frame() {
    let mut rover = exact_rover(51);
    let frame = *rover.lander_frame();
    let plane = Plane::tilted(10.0, 60.0, Soil::Hard);
    let plan = DrivePlan::starting_at(
        start(0.0, 0.0, 75.0),
        vec![DriveCommand::SunSighting, DriveCommand::Arc { radius_m: 3.0, turn_deg: 40.0 }, DriveCommand::SunSighting],
    );
    let t0 = noon_epoch(&frame, -1.5);
    let record = rover.drive(&plane, &plan, t0).unwrap();
    assert_eq!(record.sun.len(), 2);
    for obs in &record.sun {
        let t = record.truth.iter().find(|t| (t.tdb_s - obs.tdb_s).abs() < 1e-6).unwrap();
        let sun = sun_at(&MarsSolarTime::at(Epoch::from_tdb_seconds(obs.tdb_s)), &frame);
        assert!(sun.elevation_deg > 20.0);
        let expected = t.t_site_rover.inverse().transform_vector(&sun.direction_s);
        assert!((obs.sun_rover - expected).norm() < 1e-12);
        assert!((obs.sun_rover.norm() - 1.0).abs() < 1e-12);
    }
    // At night there is nothing to see.
    let night = noon_epoch(&frame, 12.0);
    let record = rover.drive(&plane, &DrivePlan::new(vec![DriveCommand::SunSighting]), night).unwrap();
    assert!(record.sun.is_empty());
}

#[test]
fn sun_sighting_errors_have_the_configured_spread() {
    let noise = RoverNoiseConfig { sun: SunNoiseConfig { sigma_deg: 0.3 }, ..RoverNoiseConfig::zero() };
    let mut rover = RoverSim::new(RoverConfig::default(), noise, 52).unwrap();
    let t0 = noon_epoch(&rover.lander_frame().clone(), 1.0);
    let record =
        rover.drive(&Plane::flat(Soil::Hard), &DrivePlan::new(vec![DriveCommand::SunSighting; 4000]), t0).unwrap();
    assert_eq!(record.sun.len(), 4000);
    // The angle between measured and true is Rayleigh: E[angle²] = 2σ².
    let ms = record.sun.iter().map(|o| o.sun_rover.angle(&o.true_sun_rover).powi(2)).sum::<f64>() / 4000.0;
    let rms_per_axis = (ms / 2.0).sqrt().to_degrees();
    assert!((rms_per_axis / 0.3 - 1.0).abs() < 0.05, "{rms_per_axis}");
}

#[test]
fn same_seed_same_record_other_seed_other_record() {
    let plan = DrivePlan::starting_at(
        start(0.5, 0.5, 10.0),
        vec![
            DriveCommand::Straight { distance_m: 1.5 },
            DriveCommand::Arc { radius_m: 2.0, turn_deg: -30.0 },
            DriveCommand::SunSighting,
            DriveCommand::GoTo { north_m: 3.0, east_m: 2.0 },
        ],
    );
    let run = |seed| {
        let mut rover = RoverSim::new(RoverConfig::default(), RoverNoiseConfig::default(), seed).unwrap();
        rover.drive(&Waves, &plan, noon_epoch(rover.lander_frame(), 0.5)).unwrap()
    };
    let a = run(9);
    let b = run(9);
    assert!(a == b, "same seed must give the same record");
    let c = run(10);
    assert!(a.imu != c.imu && a.truth != c.truth && a.sun != c.sun);
    // The record survives a RON round trip (the dataset writer's format).
    let text = ron::to_string(&a.encoders[..3]).unwrap();
    let back: Vec<EncoderSample> = ron::from_str(&text).unwrap();
    assert_eq!(back.as_slice(), &a.encoders[..3]);
}

#[test]
fn bad_inputs_are_errors_that_name_the_culprit() {
    let c = RoverConfig { drive_speed_m_s: 0.0, ..RoverConfig::default() };
    let e = RoverSim::new(c, RoverNoiseConfig::default(), 1).unwrap_err();
    assert!(matches!(e, RoverError::InvalidConfig { field: "drive_speed_m_s", .. }), "{e}");
    let mut n = RoverNoiseConfig::default();
    n.slip.sand.s1_per_deg = f64::NAN;
    let e = RoverSim::new(RoverConfig::default(), n, 1).unwrap_err();
    assert!(e.to_string().contains("slip.sand.s1_per_deg"), "{e}");

    let mut rover = exact_rover(61);
    let flat = Plane::flat(Soil::Hard);
    let e = rover.drive(
        &flat,
        &DrivePlan::new(vec![
            DriveCommand::Straight { distance_m: 1.0 },
            DriveCommand::Arc { radius_m: -2.0, turn_deg: 10.0 },
        ]),
        epoch(),
    );
    assert!(matches!(e, Err(RoverError::InvalidCommand { index: 1, field: "radius_m", .. })), "{e:?}");
    let e = rover.drive(&flat, &DrivePlan::new(vec![DriveCommand::GoTo { north_m: 5_000.0, east_m: 0.0 }]), epoch());
    assert!(matches!(e, Err(RoverError::UnreachableWaypoint { index: 0, .. })), "{e:?}");
    let e = rover.drive(&flat, &DrivePlan::new(vec![DriveCommand::Wait { duration_s: f64::INFINITY }]), epoch());
    assert!(matches!(e, Err(RoverError::InvalidCommand { field: "duration_s", .. })), "{e:?}");
    let e = rover.drive(&flat, &DrivePlan::new(vec![DriveCommand::Wait { duration_s: 1e9 }]), epoch());
    assert!(matches!(e, Err(RoverError::PlanTooLong { .. })), "{e:?}");

    // Driving off the edge of the ground.
    let small = Plane { extent_m: 3.0, ..Plane::flat(Soil::Hard) };
    let e = rover.drive(
        &small,
        &DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::Straight { distance_m: 5.0 }]),
        epoch(),
    );
    assert!(matches!(e, Err(RoverError::OffGround { .. })), "{e:?}");
    // A slope beyond the tilt limit.
    let steep = Plane::tilted(50.0, 0.0, Soil::Bedrock);
    let e = rover.drive(
        &steep,
        &DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::Straight { distance_m: 0.1 }]),
        epoch(),
    );
    assert!(matches!(e, Err(RoverError::TiltLimit { .. })), "{e:?}");
    // A NaN start.
    let e = rover.drive(&flat, &DrivePlan::starting_at(start(f64::NAN, 0.0, 0.0), vec![]), epoch());
    assert!(matches!(e, Err(RoverError::InvalidCommand { field: "start.north_m", .. })), "{e:?}");
}

/// A wall across the whole path, far higher than a wheel: the wheels cannot follow it, and the
/// rover's fault protection ends the drive in front of it with the record marked halted, its
/// truth, IMU and odometry consistent up to that sample; the next drive starts from there.
#[test]
fn a_wall_halts_the_drive_in_front_of_it() {
    struct Wall;
    impl Ground for Wall {
        fn elevation_m(&self, n: f64, _: f64) -> f64 {
            if n > 3.0 { 0.8 } else { 0.0 }
        }
        fn soil(&self, _: f64, _: f64) -> Soil {
            Soil::Hard
        }
    }
    let mut rover = exact_rover(5);
    let plan = DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::Straight { distance_m: 6.0 }]);
    let record = rover.drive(&Wall, &plan, epoch()).unwrap();
    let halt = record.halted.as_ref().expect("the drive must be halted");
    let last = record.truth.last().unwrap();
    // Stopped with the front wheels at the wall (the wheel base reaches ~0.7 m ahead of the
    // rover's origin), far short of the 6 m planned.
    let p = position(last);
    assert!(p.x < 3.0 && p.x > 1.5, "stopped at {p}");
    assert!((halt.tdb_s - last.tdb_s).abs() < 1e-9, "{halt:?} vs {}", last.tdb_s);
    assert_eq!(record.imu.len() + 1, record.truth.len());
    assert_eq!(record.encoders.len(), record.truth.len());
    assert!(last.contact_residual_m < 0.1);
    // The rover stays where it stopped.
    assert!((rover.pose().north_m - p.x).abs() < 1e-9);
    // A drive that can be done is not marked.
    let mut rover = exact_rover(5);
    let ok = rover
        .drive(
            &Wall,
            &DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::Straight { distance_m: 1.0 }]),
            epoch(),
        )
        .unwrap();
    assert!(ok.halted.is_none());
}

/// Boulders (sheer-sided, half a metre high) on flat hard ground across the straight line to a
/// goal 14 m away: driven blind (`GoTo`), the rover runs into the first and its fault protection
/// halts it; under hazard avoidance (`AutoNav`), with slip and instrument errors, it sees them,
/// drives round them with its wheels clear, and stops where its onboard estimate says the goal is —
/// within the tolerance plus its odometry's drift of the true goal.
#[test]
fn autonav_drives_round_boulders_that_halt_a_blind_drive() {
    struct Boulders;
    const ROCKS: [(f64, f64, f64); 3] = [(5.0, 0.2, 0.4), (5.3, 1.4, 0.3), (9.5, -0.8, 0.5)];
    impl Ground for Boulders {
        fn elevation_m(&self, n: f64, e: f64) -> f64 {
            if ROCKS.iter().any(|&(rn, re, r)| (n - rn).hypot(e - re) < r) { 0.5 } else { 0.0 }
        }
        fn soil(&self, _: f64, _: f64) -> Soil {
            Soil::Hard
        }
    }
    let goal = (14.0, 0.0);
    let blind = RoverSim::new(RoverConfig::default(), RoverNoiseConfig::default(), 3)
        .unwrap()
        .drive(
            &Boulders,
            &DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::GoTo { north_m: goal.0, east_m: goal.1 }]),
            epoch(),
        )
        .unwrap();
    assert!(blind.halted.is_some(), "the blind drive must run into the boulder");
    assert!(position(blind.truth.last().unwrap()).x < 5.0);

    let mut rover = RoverSim::new(RoverConfig::default(), RoverNoiseConfig::default(), 3).unwrap();
    let plan =
        DrivePlan::starting_at(start(0.0, 0.0, 0.0), vec![DriveCommand::AutoNav { north_m: goal.0, east_m: goal.1 }]);
    let record = rover.drive(&Boulders, &plan, epoch()).unwrap();
    assert!(record.halted.is_none(), "{:?}", record.halted);
    let last = record.truth.last().unwrap();
    let end = position(last);
    let tolerance = AutoNavConfig::default().goal_tolerance_m + 0.05 * last.distance_m;
    assert!((end.x - goal.0).hypot(end.y - goal.1) < tolerance, "ended at {end} after {} m", last.distance_m);
    // No wheel ever stood on a boulder.
    for s in &record.truth {
        for (i, w) in wheel_centres_rover(&rover.config().geometry, s.rocker_rad[0], s.bogie_rad).iter().enumerate() {
            let p = s.t_site_rover.iso * Point3::from(*w);
            assert!(Boulders.elevation_m(p.x, p.y) == 0.0, "wheel {i} on a boulder at {:.2} s", s.tdb_s);
        }
    }
    // It went round, not far: a few per cent over the straight line.
    assert!(last.distance_m < 1.25 * 14.0, "{} m driven", last.distance_m);
}
