//! Drive plans and their execution.
//!
//! A plan is a list of MER-style mobility commands in the site frame: straight segments, arcs of
//! constant curvature (Ackermann steering of the four corner wheels), turns in place, waypoints,
//! waits and sun sightings. Each motion is executed open loop from the rover's *onboard
//! estimate*, which is dead-reckoned from the commands themselves (as if every wheel rolled as
//! commanded): a waypoint is reached by turning in place toward it and driving straight, both
//! computed from that estimate. Slip, radius errors and terrain then make the true motion differ
//! from the commanded one, which is what an estimator must recover.
//!
//! Every command lasts a whole number of sample intervals: its speed is lowered slightly (at
//! most one interval's worth) so that its commanded length or angle is met exactly.
//!
//! Per interval of Δt: the commanded body motion `(vx, ω)` gives the wheel steering and surface
//! speeds ([`super::geometry::wheel_command`]); each wheel's true radius scales its surface
//! speed; the rigid motion fitting the six wheels ([`super::geometry::rigid_fit`]) is reduced by
//! the slip (longitudinal, or yaw for a turn in place) and given the side-slope skid; it is
//! integrated exactly as a planar screw motion in the body's tangent plane, projected on the
//! horizontal; the heading advances by `ω Δt cos φ / cos θ`; the suspension then settles the
//! rover on the ground at its new place.

use mars_frames::Epoch;
use mars_frames::pose::Pose;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::autonav::{Decision, GoalField, HazardMap, decide};
use super::geometry::{WHEELS, rigid_fit, wheel_command, wheel_point_velocities};
use super::imu::{ImuSample, true_increments};
use super::suspension::{SiteGround, SuspensionState, r_site_rover, solve};
use super::{DriveHalt, DriveRecord, RoverError, RoverSim, TruthSample};
use crate::Ground;

/// A planar pose in the site frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct PlanarPose {
    /// North, metres.
    pub north_m: f64,
    /// East, metres.
    pub east_m: f64,
    /// Heading from north toward east, degrees.
    pub heading_deg: f64,
}

/// One mobility command.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum DriveCommand {
    /// Drive straight ahead (negative: backward) by a distance, metres.
    Straight {
        /// Signed distance, metres.
        distance_m: f64,
    },
    /// Drive forward along an arc of constant curvature.
    Arc {
        /// Radius of the arc at the rover origin, metres (> 0).
        radius_m: f64,
        /// Change of heading, degrees (positive: turn right).
        turn_deg: f64,
    },
    /// Turn in place about the rover origin.
    TurnInPlace {
        /// Change of heading, degrees (positive: turn right).
        turn_deg: f64,
    },
    /// Turn in place toward a site-frame waypoint, then drive straight to it (both from the
    /// onboard estimate).
    GoTo {
        /// Waypoint north, metres.
        north_m: f64,
        /// Waypoint east, metres.
        east_m: f64,
    },
    /// Drive to a site-frame goal under onboard hazard avoidance ([`super::autonav`]): look,
    /// pick a safe arc toward the goal from the onboard estimate, drive a short step, look again.
    AutoNav {
        /// Goal north, metres.
        north_m: f64,
        /// Goal east, metres.
        east_m: f64,
    },
    /// Stand still, seconds.
    Wait {
        /// Duration, seconds.
        duration_s: f64,
    },
    /// Take a sun sighting with the Pancam now (if the sun is up).
    SunSighting,
}

/// A drive: where it starts and what it commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct DrivePlan {
    /// Where the rover stands at the start (true and estimated); `None` continues from where the
    /// previous drive left it (or from the configured initial pose).
    pub start: Option<PlanarPose>,
    /// The commands, in order.
    pub commands: Vec<DriveCommand>,
}

impl DrivePlan {
    /// A plan that starts where the rover is.
    pub fn new(commands: Vec<DriveCommand>) -> Self {
        Self { start: None, commands }
    }

    /// A plan that starts at `start`.
    pub fn starting_at(start: PlanarPose, commands: Vec<DriveCommand>) -> Self {
        Self { start: Some(start), commands }
    }
}

/// One executable piece of a plan.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Segment {
    Move {
        vx_m_s: f64,
        omega_rad_s: f64,
        steps: usize,
        in_place: bool,
    },
    Wait {
        steps: usize,
    },
    Sun,
    /// Turn toward a waypoint and drive straight to it, from the onboard estimate when reached.
    GoTo {
        north_m: f64,
        east_m: f64,
    },
    /// Drive to a goal under hazard avoidance.
    AutoNav {
        north_m: f64,
        east_m: f64,
    },
}

/// Minimum length of a waypoint leg worth driving, metres.
const MIN_WAYPOINT_DISTANCE_M: f64 = 1e-3;

pub(crate) fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI { w + std::f64::consts::TAU } else { w }
}

fn steps_for(duration_s: f64, dt_s: f64) -> usize {
    // A hair under an integer counts as that integer (durations that are multiples of Δt).
    ((duration_s / dt_s) - 1e-9).ceil().max(1.0) as usize
}

/// Planar screw motion of a body moving at `(vx, vy)` (its own axes) turning at `ω`, over `dt`:
/// the displacement in the body axes at the start.
pub(super) fn screw(vx: f64, vy: f64, omega: f64, dt: f64) -> Vector2<f64> {
    let a = omega * dt;
    let (s, c) = if a.abs() < 1e-9 { (1.0 - a * a / 6.0, a / 2.0) } else { (a.sin() / a, (1.0 - a.cos()) / a) };
    Vector2::new(s * vx - c * vy, c * vx + s * vy) * dt
}

/// Moves the rover at the planar body velocity `body = (vx, vy, ω)` for `dt` in `sub` equal
/// sub-steps, each a screw motion in the body's tangent plane projected on the horizontal, with
/// the suspension settled after each.
#[allow(clippy::too_many_arguments)]
fn advance(
    g: &super::config::RoverGeometry,
    ground: &SiteGround<'_>,
    (mut north, mut east, mut heading): (f64, f64, f64),
    susp: &SuspensionState,
    body: &Vector3<f64>,
    dt: f64,
    sub: usize,
    steer: &[f64; WHEELS],
) -> Result<(f64, f64, f64, SuspensionState), RoverError> {
    let h = dt / sub as f64;
    let mut s = *susp;
    for _ in 0..sub {
        let r = r_site_rover(heading, s.pitch_rad, s.roll_rad);
        let d = screw(body.x, body.y, body.z, h);
        let d_site = r * Vector3::new(d.x, d.y, 0.0);
        north += d_site.x;
        east += d_site.y;
        heading += body.z * h * s.roll_rad.cos() / s.pitch_rad.cos();
        s = solve(g, ground, north, east, heading, steer, Some(&s))?;
    }
    Ok((north, east, heading, s))
}

fn invalid(index: usize, field: &'static str, value: f64, reason: &'static str) -> RoverError {
    RoverError::InvalidCommand { index, field, value, reason }
}

/// A waypoint or goal of command `index`, checked: finite and within `max_m` of the estimate
/// `est`; its offset (north, east) and distance from it.
fn checked_goal(
    index: usize,
    north_m: f64,
    east_m: f64,
    est: (f64, f64, f64),
    max_m: f64,
) -> Result<(f64, f64, f64), RoverError> {
    if !north_m.is_finite() {
        return Err(invalid(index, "north_m", north_m, "must be finite"));
    }
    if !east_m.is_finite() {
        return Err(invalid(index, "east_m", east_m, "must be finite"));
    }
    let (dn, de) = (north_m - est.0, east_m - est.1);
    let distance_m = dn.hypot(de);
    if distance_m > max_m {
        let reason = "farther than max_waypoint_distance_m";
        return Err(RoverError::UnreachableWaypoint { index, north_m, east_m, distance_m, reason });
    }
    Ok((dn, de, distance_m))
}

impl RoverSim {
    fn expand(&self, plan: &DrivePlan, start: PlanarPose) -> Result<Vec<(usize, Segment)>, RoverError> {
        let c = &self.config;
        let dt = c.dt_s();
        let v = c.drive_speed_m_s;
        let turn_rate = c.turn_rate_deg_s.to_radians();
        let mut est = (start.north_m, start.east_m, start.heading_deg.to_radians());
        let mut out = Vec::new();
        let mut total = 0usize;
        let straight = |index: usize, d: f64, est: &mut (f64, f64, f64)| {
            let steps = steps_for(d.abs() / v, dt);
            est.0 += d * est.2.cos();
            est.1 += d * est.2.sin();
            (index, Segment::Move { vx_m_s: d / (steps as f64 * dt), omega_rad_s: 0.0, steps, in_place: false })
        };
        let turn = |index: usize, a: f64, est: &mut (f64, f64, f64)| {
            let steps = steps_for(a.abs() / turn_rate, dt);
            est.2 += a;
            (index, Segment::Move { vx_m_s: 0.0, omega_rad_s: a / (steps as f64 * dt), steps, in_place: true })
        };
        for (index, command) in plan.commands.iter().enumerate() {
            match *command {
                DriveCommand::Straight { distance_m } => {
                    if !distance_m.is_finite() {
                        return Err(invalid(index, "distance_m", distance_m, "must be finite"));
                    }
                    if distance_m != 0.0 {
                        out.push(straight(index, distance_m, &mut est));
                    }
                }
                DriveCommand::Arc { radius_m, turn_deg } => {
                    if !(radius_m.is_finite() && radius_m > 0.0) {
                        return Err(invalid(index, "radius_m", radius_m, "must be finite and positive"));
                    }
                    if !turn_deg.is_finite() {
                        return Err(invalid(index, "turn_deg", turn_deg, "must be finite"));
                    }
                    let a = turn_deg.to_radians();
                    let length = radius_m * a.abs();
                    if length > 0.0 {
                        let steps = steps_for(length / v, dt);
                        let time = steps as f64 * dt;
                        let chord = Vector2::new(radius_m * a.abs().sin(), radius_m * (1.0 - a.cos()) * a.signum());
                        let (s, co) = est.2.sin_cos();
                        est.0 += co * chord.x - s * chord.y;
                        est.1 += s * chord.x + co * chord.y;
                        est.2 += a;
                        out.push((
                            index,
                            Segment::Move { vx_m_s: length / time, omega_rad_s: a / time, steps, in_place: false },
                        ));
                    }
                }
                DriveCommand::TurnInPlace { turn_deg } => {
                    if !turn_deg.is_finite() {
                        return Err(invalid(index, "turn_deg", turn_deg, "must be finite"));
                    }
                    if turn_deg != 0.0 {
                        out.push(turn(index, turn_deg.to_radians(), &mut est));
                    }
                }
                DriveCommand::GoTo { north_m, east_m } => {
                    let (dn, de, distance_m) = checked_goal(index, north_m, east_m, est, c.max_waypoint_distance_m)?;
                    if distance_m >= MIN_WAYPOINT_DISTANCE_M {
                        // The plan's length is reckoned as if the wheels rolled as commanded;
                        // the turn and the leg are computed when the rover gets there.
                        let a = wrap_pi(de.atan2(dn) - est.2);
                        if a.abs() > 1e-9 {
                            total = total.saturating_add(steps_for(a.abs() / turn_rate, dt));
                        }
                        total = total.saturating_add(steps_for(distance_m / v, dt));
                        est = (north_m, east_m, est.2 + a);
                        out.push((index, Segment::GoTo { north_m, east_m }));
                    }
                }
                DriveCommand::AutoNav { north_m, east_m } => {
                    let (dn, de, distance_m) = checked_goal(index, north_m, east_m, est, c.max_waypoint_distance_m)?;
                    est.2 = de.atan2(dn);
                    est.0 = north_m;
                    est.1 = east_m;
                    total = total.saturating_add(steps_for(distance_m / v, dt));
                    out.push((index, Segment::AutoNav { north_m, east_m }));
                }
                DriveCommand::Wait { duration_s } => {
                    if !(duration_s.is_finite() && duration_s >= 0.0) {
                        return Err(invalid(index, "duration_s", duration_s, "must be finite and not negative"));
                    }
                    let steps = (duration_s / dt).round() as usize;
                    if steps > 0 {
                        out.push((index, Segment::Wait { steps }));
                    }
                }
                DriveCommand::SunSighting => out.push((index, Segment::Sun)),
            }
            if let Some((_, Segment::Move { steps, .. } | Segment::Wait { steps })) = out.last() {
                total = total.saturating_add(*steps);
            }
            if total >= c.max_samples {
                return Err(RoverError::PlanTooLong { samples: total.saturating_add(1), max: c.max_samples });
            }
        }
        Ok(out)
    }

    /// Drives `plan` on `ground`, starting at `start_epoch`, and returns the truth and telemetry.
    /// The rover keeps its place, instrument errors and random streams for the next drive.
    ///
    /// The rover's onboard estimate, which `GoTo` and `AutoNav` steer by, starts at the drive's
    /// start pose and is kept as MER's was: heading from the gyros (less Mars' spin, the known
    /// tilt), position from the wheel odometry along it.
    pub fn drive(
        &mut self,
        ground: &dyn Ground,
        plan: &DrivePlan,
        start_epoch: Epoch,
    ) -> Result<DriveRecord, RoverError> {
        let start = plan.start.unwrap_or(self.pose);
        for (field, v) in
            [("start.north_m", start.north_m), ("start.east_m", start.east_m), ("start.heading_deg", start.heading_deg)]
        {
            if !v.is_finite() {
                return Err(invalid(0, field, v, "must be finite"));
            }
        }
        let segments = self.expand(plan, start)?;
        let c = self.config;
        let g = c.geometry;
        let dt = c.dt_s();
        let site_ground = SiteGround::new(ground, c.site_origin_s_m);
        let t0 = start_epoch.to_tdb_seconds();

        // Mars' spin in the site (= S) axes.
        let attitude = mars_frames::rotation::RotationModel::default().attitude(start_epoch);
        let omega_mars_site = self.lander.r_mbf_s().transpose() * attitude.omega_mbf_rad_s;

        let north = start.north_m;
        let east = start.east_m;
        let heading = start.heading_deg.to_radians();
        let warm = if plan.start.is_none() { self.suspension } else { None };
        let susp = solve(&g, &site_ground, north, east, heading, &self.steer_rad, warm.as_ref())?;
        let limit = c.max_tilt_deg.to_radians();
        if susp.roll_rad.abs() > limit || susp.pitch_rad.abs() > limit {
            return Err(RoverError::TiltLimit {
                roll_deg: susp.roll_rad.to_degrees(),
                pitch_deg: susp.pitch_rad.to_degrees(),
                limit_deg: c.max_tilt_deg,
                north_m: north,
                east_m: east,
                tdb_s: t0,
            });
        }
        let estimated_steps: usize = segments
            .iter()
            .map(|(_, s)| match s {
                Segment::Move { steps, .. } | Segment::Wait { steps } => *steps,
                _ => 0,
            })
            .sum();
        let mut run = Run {
            ground: site_ground,
            t0,
            dt,
            omega_mars_site,
            north,
            east,
            heading,
            susp,
            steer: self.steer_rad,
            est: (north, east, heading),
            k: 0,
            distance: 0.0,
            commanded: 0.0,
            velocity: Vector3::zeros(),
            truth: Vec::with_capacity(estimated_steps + 1),
            imu: Vec::with_capacity(estimated_steps),
            encoders: Vec::with_capacity(estimated_steps + 1),
            sun: Vec::new(),
            halted: None,
        };
        run.truth.push(run.truth_at(0));
        run.encoders.push(self.encoders.read(t0, &run.steer));

        let v = c.drive_speed_m_s;
        let turn_rate = c.turn_rate_deg_s.to_radians();
        let turn_move = |a: f64| {
            let steps = steps_for(a.abs() / turn_rate, dt);
            (0.0, a / (steps as f64 * dt), steps, true)
        };
        let arc_move = |length: f64, kappa: f64| {
            let steps = steps_for(length.abs() / v, dt);
            let vx = length / (steps as f64 * dt);
            (vx, vx * kappa, steps, false)
        };
        'segments: for &(index, segment) in &segments {
            match segment {
                Segment::Move { vx_m_s, omega_rad_s, steps, in_place } => {
                    if !run.drive(self, index, (vx_m_s, omega_rad_s, steps, in_place))? {
                        break 'segments;
                    }
                }
                Segment::Wait { steps } => {
                    if !run.drive(self, index, (0.0, 0.0, steps, false))? {
                        break 'segments;
                    }
                }
                Segment::Sun => {
                    let epoch = Epoch::from_tdb_seconds(t0 + run.k as f64 * dt);
                    let r = r_site_rover(run.heading, run.susp.pitch_rad, run.susp.roll_rad);
                    if let Some(obs) = super::sun::observe(
                        &self.lander,
                        epoch,
                        &r,
                        self.noise.sun.sigma_deg.to_radians(),
                        c.min_sun_elevation_deg,
                        &mut self.sun_rng,
                    ) {
                        run.sun.push(obs);
                    }
                    if let Some(last) = run.truth.last_mut() {
                        last.command_index = index;
                    }
                }
                Segment::GoTo { north_m, east_m } => {
                    let (dn, de) = (north_m - run.est.0, east_m - run.est.1);
                    let distance_m = dn.hypot(de);
                    if distance_m >= MIN_WAYPOINT_DISTANCE_M {
                        let a = wrap_pi(de.atan2(dn) - run.est.2);
                        if a.abs() > 1e-9 && !run.drive(self, index, turn_move(a))? {
                            break 'segments;
                        }
                        if !run.drive(self, index, arc_move(distance_m, 0.0))? {
                            break 'segments;
                        }
                    }
                }
                Segment::AutoNav { north_m, east_m } => {
                    let nav = c.autonav;
                    let goal = (north_m, east_m);
                    let mut map = HazardMap::new(nav.cell_m);
                    let d0 = (north_m - run.est.0).hypot(east_m - run.est.1);
                    let max_cycles = 40 + (nav.max_cycles_per_m * d0).ceil() as usize;
                    let mut back_ups = 0;
                    for cycle in 0.. {
                        if cycle >= max_cycles {
                            run.halt(
                                index,
                                format!(
                                    "AutoNav: goal (N {north_m:.2}, E {east_m:.2}) m not reached in {max_cycles} cycles"
                                ),
                            );
                            break 'segments;
                        }
                        let ground = &run.ground;
                        map.sense(&nav, run.est, (run.north, run.east, run.heading), &|n, e| ground.height_m(n, e));
                        let field = GoalField::new(&nav, &g, &map, (run.est.0, run.est.1), goal);
                        let step = match decide(&nav, &g, &map, field.as_ref(), run.est, goal) {
                            Decision::Arrived => break,
                            Decision::Arc { kappa, length_m } => arc_move(length_m, kappa),
                            Decision::Turn(a) => turn_move(a),
                            Decision::Stuck if back_ups < nav.max_back_ups => {
                                // Back away the way it came, and look again.
                                back_ups += 1;
                                arc_move(-nav.cycle_m, 0.0)
                            }
                            Decision::Stuck => {
                                run.halt(
                                    index,
                                    format!(
                                        "AutoNav: no safe path toward (N {north_m:.2}, E {east_m:.2}) m after {back_ups} back-ups"
                                    ),
                                );
                                break 'segments;
                            }
                        };
                        if !run.drive(self, index, step)? {
                            break 'segments;
                        }
                    }
                }
            }
        }

        self.pose = PlanarPose { north_m: run.north, east_m: run.east, heading_deg: run.heading.to_degrees() };
        self.suspension = Some(run.susp);
        self.steer_rad = run.steer;
        Ok(DriveRecord {
            start_tdb_s: t0,
            dt_s: dt,
            truth: run.truth,
            imu: run.imu,
            encoders: run.encoders,
            sun: run.sun,
            counts_per_wheel_rev: self.encoders.counts_per_rev(),
            wheel_radius_m: g.wheel_radius_m,
            omega_mars_site_rad_s: omega_mars_site,
            imu_errors: *self.imu.errors(),
            odometry_errors: *self.encoders.errors(),
            halted: run.halted,
        })
    }
}

/// The state of a drive being executed.
struct Run<'g> {
    ground: SiteGround<'g>,
    t0: f64,
    dt: f64,
    omega_mars_site: Vector3<f64>,
    north: f64,
    east: f64,
    heading: f64,
    susp: SuspensionState,
    steer: [f64; WHEELS],
    /// The onboard estimate (north, east, heading).
    est: (f64, f64, f64),
    k: usize,
    distance: f64,
    commanded: f64,
    velocity: Vector3<f64>,
    truth: Vec<TruthSample>,
    imu: Vec<ImuSample>,
    encoders: Vec<super::EncoderSample>,
    sun: Vec<super::SunObservation>,
    halted: Option<DriveHalt>,
}

impl Run<'_> {
    fn truth_at(&self, k: usize) -> TruthSample {
        let s = &self.susp;
        TruthSample {
            tdb_s: self.t0 + k as f64 * self.dt,
            t_site_rover: Pose::from_parts(
                r_site_rover(self.heading, s.pitch_rad, s.roll_rad),
                Vector3::new(self.north, self.east, s.z_m),
            ),
            heading_rad: self.heading,
            pitch_rad: s.pitch_rad,
            roll_rad: s.roll_rad,
            velocity_site_m_s: Vector3::zeros(),
            rocker_rad: [s.rocker_rad, -s.rocker_rad],
            bogie_rad: s.bogie_rad,
            wheel_slip: [0.0; WHEELS],
            wheel_soil: s.wheel_centres_site_m.map(|p| self.ground.soil(p.x, p.y)),
            distance_m: 0.0,
            commanded_distance_m: 0.0,
            command_index: 0,
            contact_residual_m: s.residual_m,
        }
    }

    fn halt(&mut self, command_index: usize, reason: String) {
        self.halted = Some(DriveHalt { tdb_s: self.t0 + self.k as f64 * self.dt, command_index, reason });
    }

    /// Drives `(vx, ω, steps, in place)` for command `index`; `false` when the fault protection
    /// stopped the drive.
    fn drive(
        &mut self,
        rover: &mut RoverSim,
        index: usize,
        (vx_cmd, omega_cmd, steps, in_place): (f64, f64, usize, bool),
    ) -> Result<bool, RoverError> {
        let c = rover.config;
        let g = c.geometry;
        let dt = self.dt;
        let limit = c.max_tilt_deg.to_radians();
        let radius_error = rover.encoders.errors().wheel_radius_error;
        let command = wheel_command(&g, vx_cmd, omega_cmd);
        if let Some(w) = command {
            self.steer = w.steer_rad;
        }
        for _ in 0..steps {
            if self.k + 1 >= c.max_samples {
                return Err(RoverError::PlanTooLong { samples: self.k + 2, max: c.max_samples });
            }
            let r_k = r_site_rover(self.heading, self.susp.pitch_rad, self.susp.roll_rad);
            let p_k = Vector3::new(self.north, self.east, self.susp.z_m);
            let mut wheel_slip = [0.0; WHEELS];
            if let Some(w) = command {
                // Slip from the soil under the wheels and the slope along the travel.
                let wheel_soil = self.susp.wheel_centres_site_m.map(|p| self.ground.soil(p.x, p.y));
                let slope_along = if in_place { 0.0 } else { self.susp.pitch_rad.to_degrees() * vx_cmd.signum() };
                let slip = rover.slip.step(dt, &wheel_soil, slope_along, self.susp.roll_rad.to_degrees());
                let true_speed: [f64; WHEELS] = std::array::from_fn(|i| w.speed_m_s[i] * (1.0 + radius_error[i]));
                let mut body = rigid_fit(&g, &w.steer_rad, &true_speed);
                let keep = 1.0 - if in_place { slip.yaw } else { slip.longitudinal };
                body *= keep;
                if !in_place {
                    body.y += body.x.abs() * slip.lateral;
                }
                for (i, v) in wheel_point_velocities(&g, &body).iter().enumerate() {
                    let along = v.dot(&Vector2::new(w.steer_rad[i].cos(), w.steer_rad[i].sin()));
                    wheel_slip[i] = if true_speed[i].abs() > 1e-12 { 1.0 - along / true_speed[i] } else { 0.0 };
                }
                // Move in 1 sub-step; where the ground is too abrupt for the contact solver to
                // follow in one, retry from the same state in 4, then 16 sub-steps.
                let mut moved = Err(RoverError::SuspensionNotConverged {
                    north_m: self.north,
                    east_m: self.east,
                    residual_m: f64::NAN,
                });
                for sub in [1usize, 4, 16] {
                    moved = advance(
                        &g,
                        &self.ground,
                        (self.north, self.east, self.heading),
                        &self.susp,
                        &body,
                        dt,
                        sub,
                        &self.steer,
                    );
                    if !matches!(moved, Err(RoverError::SuspensionNotConverged { .. })) {
                        break;
                    }
                }
                // The rover's fault protection stops the drive where its wheels cannot follow
                // the ground (a rock it was driven against) or its tilt passes the limit, as
                // MER's did; the drive ends at the last good sample.
                let tilt_of = |s: &SuspensionState| s.roll_rad.abs().max(s.pitch_rad.abs());
                match moved {
                    Ok(m) if tilt_of(&m.3) <= limit => (self.north, self.east, self.heading, self.susp) = m,
                    Ok(m) => {
                        self.halt(
                            index,
                            format!(
                                "tilt limit of {}° (roll {:.1}°, pitch {:.1}°)",
                                c.max_tilt_deg,
                                m.3.roll_rad.to_degrees(),
                                m.3.pitch_rad.to_degrees()
                            ),
                        );
                        return Ok(false);
                    }
                    Err(RoverError::SuspensionNotConverged { residual_m, .. }) => {
                        self.halt(index, format!("wheels cannot follow the ground (contact gap {residual_m:.3} m)"));
                        return Ok(false);
                    }
                    Err(e) => return Err(e),
                }
                self.commanded += vx_cmd.abs() * dt;
                rover.encoders.rotate(&w.speed_m_s.map(|s| s * dt / g.wheel_radius_m));
            }
            self.k += 1;
            let tdb_s = self.t0 + self.k as f64 * dt;
            let r_k1 = r_site_rover(self.heading, self.susp.pitch_rad, self.susp.roll_rad);
            let p_k1 = Vector3::new(self.north, self.east, self.susp.z_m);
            let v_new = (p_k1 - p_k) / dt;
            self.distance += (p_k1 - p_k).norm();
            let inc = true_increments(&r_k, &r_k1, &self.velocity, &v_new, dt, &self.omega_mars_site, c.gravity_m_s2);
            self.velocity = v_new;
            let measured = rover.imu.measure(tdb_s, dt, &inc);
            // The onboard estimate: the gyros' turn less Mars' spin, about the vertical
            // (ψ̇ = (q sin φ + r cos φ)/cos θ with the tilt the accelerometers give), and the
            // odometry's distance along the heading, horizontal.
            let (phi, theta) = (self.susp.roll_rad, self.susp.pitch_rad);
            let w_body = measured.delta_angle_rad - r_k1.inverse() * self.omega_mars_site * dt;
            let d_heading = (w_body.y * phi.sin() + w_body.z * phi.cos()) / theta.cos();
            let mid = self.est.2 + 0.5 * d_heading;
            let d = if command.is_some() { vx_cmd * dt * theta.cos() } else { 0.0 };
            self.est = (self.est.0 + d * mid.cos(), self.est.1 + d * mid.sin(), self.est.2 + d_heading);
            self.imu.push(measured);
            self.encoders.push(rover.encoders.read(tdb_s, &self.steer));
            let mut t = self.truth_at(self.k);
            t.velocity_site_m_s = self.velocity;
            t.wheel_slip = wheel_slip;
            t.distance_m = self.distance;
            t.commanded_distance_m = self.commanded;
            t.command_index = index;
            self.truth.push(t);
        }
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn screw_motion_is_an_exact_arc() {
        let (v, w, dt) = (0.05, 0.02, 100.0);
        let d = screw(v, 0.0, w, dt);
        let r = v / w;
        let a = w * dt;
        assert!((d - Vector2::new(r * a.sin(), r * (1.0 - a.cos()))).norm() < 1e-12);
        let d = screw(v, 0.0, 0.0, dt);
        assert!((d - Vector2::new(5.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn wrap_pi_stays_in_range() {
        for a in [-7.0, -3.2, 0.0, 3.2, 7.0, std::f64::consts::PI] {
            let w = wrap_pi(a);
            assert!(w > -std::f64::consts::PI - 1e-15 && w <= std::f64::consts::PI + 1e-15);
            assert!(
                ((w - a) / std::f64::consts::TAU).fract().abs() < 1e-12
                    || ((w - a) / std::f64::consts::TAU).fract().abs() > 1.0 - 1e-12
            );
        }
    }
}
