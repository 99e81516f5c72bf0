//! The rocker-bogie suspension: the rover's height, pitch, roll and rocker/bogie angles from the
//! terrain under its six wheels.
//!
//! # Model
//!
//! Each side carries a *rocker* pivoting about the body's Y axis at the differential; the front
//! wheel hangs from the rocker's front end and a *bogie*, pivoting freely on the rocker's rear
//! end, carries the middle and rear wheels. The differential ties the two rockers so that their
//! angles relative to the body are opposite (`ρ_L = −ρ_R = δ`): the body pitch is the mean of the
//! two rockers' absolute pitches. The unknowns are `q = (z, θ, φ, δ, β_L, β_R)`: the down
//! coordinate of the rover origin, body pitch and roll, the rocker angle and the two bogie angles
//! (relative to their rockers). The horizontal position and the heading ψ come from the drive.
//!
//! Wheel `i` is a disk of radius `r` centred at `c_i(q)`, standing in the vertical plane of its
//! steered heading. It touches the ground when its centre is at the height
//! `h_i = max_s [e(c_i + s·f_i) + √(r² − s²)]`, `|s| < r` (`e` the ground elevation, `f_i` the
//! horizontal heading of the wheel): exact for a vertical disk on any terrain profile, and the
//! reason a wheel meets a rock with its leading edge, not its axle. The six contact equations
//! `height(c_i(q)) = h_i` are solved by Newton's method (numeric Jacobian of the linkage,
//! `h_i` re-sampled at every iteration), warm-started from the previous sample.

use nalgebra::{Matrix6, UnitQuaternion, Vector2, Vector3, Vector6};

use super::RoverError;
use super::config::RoverGeometry;
use super::geometry::WHEELS;
use crate::{Ground, Soil};

/// Residual height error at which the contact is considered solved, metres.
pub const CONTACT_TOLERANCE_M: f64 = 1e-9;
/// Where the ground has edges (a rock's flank, a pebble) the contact height is a kinked function of
/// the wheel's place, and a wheel against the side of a rock can leave both the Newton and the
/// fixed-point solvers cycling between "on the rock" and "beside it". The best configuration found
/// is then accepted when every wheel is within this of the ground, metres: up to 10 cm is a wheel
/// riding a rock's shoulder for a sample (the rover routes around rocks taller than 15 cm); beyond,
/// the rover has driven into something it cannot climb, and the drive stops with an error. The truth
/// pose is the pose the IMU and the cameras see, so the telemetry stays consistent with it either
/// way; accepted residuals above [`CONTACT_TOLERANCE_M`] are logged at debug level.
pub const CONTACT_ACCEPT_M: f64 = 0.10;
/// Largest attitude or linkage angle (pitch, roll, rocker, bogies) of a configuration the solver
/// may return, radians: beyond it the linkage would be folded, which no terrain the rover can
/// drive on asks for (its tilt limit is far below).
const PHYSICAL_ANGLE_RAD: f64 = 1.0;
/// Rounds of the fixed-point fallback of the contact solver.
const FIXED_POINT_ROUNDS: usize = 60;
/// Iterations allowed to the contact solver.
pub const MAX_ITERATIONS: usize = 40;
/// Samples of the terrain profile under each wheel (coarse pass).
const PROFILE_SAMPLES: usize = 33;
/// Local maxima of the sampled profile refined (the highest first).
const MAX_PEAKS: usize = 3;
/// Rounds of grid refinement of a contact point.
const REFINE_ROUNDS: usize = 5;
/// Cells of each refinement grid.
const REFINE_CELLS: usize = 8;

/// The ground expressed in the site frame: heights positive up, relative to the site origin.
#[derive(Clone, Copy)]
pub struct SiteGround<'a> {
    ground: &'a dyn Ground,
    origin_s_m: [f64; 3],
}

impl<'a> SiteGround<'a> {
    /// The ground of the S frame seen from a site whose origin is at `origin_s_m` (north, east,
    /// down) in the S frame, axes parallel.
    pub fn new(ground: &'a dyn Ground, origin_s_m: [f64; 3]) -> Self {
        Self { ground, origin_s_m }
    }

    /// Height of the ground above the site origin at site (north, east), metres (NaN off the ground).
    pub fn height_m(&self, north_m: f64, east_m: f64) -> f64 {
        self.ground.elevation_m(north_m + self.origin_s_m[0], east_m + self.origin_s_m[1]) + self.origin_s_m[2]
    }

    /// The soil at site (north, east).
    pub fn soil(&self, north_m: f64, east_m: f64) -> Soil {
        self.ground.soil(north_m + self.origin_s_m[0], east_m + self.origin_s_m[1])
    }
}

/// The solved configuration of the suspension at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SuspensionState {
    /// Down coordinate of the rover origin in the site frame, metres.
    pub z_m: f64,
    /// Body pitch θ, radians (nose up positive).
    pub pitch_rad: f64,
    /// Body roll φ, radians (right side down positive).
    pub roll_rad: f64,
    /// Rocker angle of the left rocker relative to the body, radians (front end up positive);
    /// the right rocker is at the opposite angle.
    pub rocker_rad: f64,
    /// Bogie angles (left, right) relative to their rockers, radians (front end up positive).
    pub bogie_rad: [f64; 2],
    /// Wheel centres in the site frame, metres.
    pub wheel_centres_site_m: [Vector3<f64>; WHEELS],
    /// Largest wheel-height residual of the solution, metres.
    pub residual_m: f64,
    /// Solver iterations used.
    pub iterations: usize,
}

impl SuspensionState {
    fn q(&self) -> Vector6<f64> {
        Vector6::new(self.z_m, self.pitch_rad, self.roll_rad, self.rocker_rad, self.bogie_rad[0], self.bogie_rad[1])
    }
}

/// Rotation `r_site_rover` from heading ψ, pitch θ and roll φ (Z-Y-X order about +Z down, +Y,
/// +X; heading from north toward east).
pub fn r_site_rover(heading_rad: f64, pitch_rad: f64, roll_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, heading_rad)
}

fn rot_y(a: f64, v: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = a.sin_cos();
    Vector3::new(c * v.x + s * v.z, v.y, -s * v.x + c * v.z)
}

/// Wheel centres in the rover frame for rocker angle `delta` (left; right = −delta) and bogie
/// angles `bogie` (left, right). At zero angles on flat ground the centres are at height `r`.
pub fn wheel_centres_rover(g: &RoverGeometry, delta: f64, bogie: [f64; 2]) -> [Vector3<f64>; WHEELS] {
    let r = g.wheel_radius_m;
    let mut c = [Vector3::zeros(); WHEELS];
    for (side, y) in [(0usize, -g.half_track_m), (1usize, g.half_track_m)] {
        let rho = if side == 0 { delta } else { -delta };
        let d = Vector3::new(g.differential_x_m, y, -g.differential_height_m);
        let front = Vector3::new(g.front_x_m - g.differential_x_m, 0.0, g.differential_height_m - r);
        let pivot = Vector3::new(g.bogie_x_m - g.differential_x_m, 0.0, g.differential_height_m - g.bogie_height_m);
        let b = d + rot_y(rho, &pivot);
        let a = rho + bogie[side];
        let middle = Vector3::new(-g.bogie_x_m, 0.0, g.bogie_height_m - r);
        let rear = Vector3::new(g.rear_x_m - g.bogie_x_m, 0.0, g.bogie_height_m - r);
        c[3 * side] = d + rot_y(rho, &front);
        c[3 * side + 1] = b + rot_y(a, &middle);
        c[3 * side + 2] = b + rot_y(a, &rear);
    }
    c
}

fn centres_site(g: &RoverGeometry, north: f64, east: f64, heading: f64, q: &Vector6<f64>) -> [Vector3<f64>; WHEELS] {
    let r = r_site_rover(heading, q[1], q[2]);
    let p = Vector3::new(north, east, q[0]);
    wheel_centres_rover(g, q[3], [q[4], q[5]]).map(|c| p + r * c)
}

/// Jacobian of the contact residuals `−z_i(q) − h_i` by central differences of the linkage; with
/// `ground_gradient`, it includes how each required height `h_i` moves with its wheel over the
/// ground.
fn linkage_jacobian(
    g: &RoverGeometry,
    north: f64,
    east: f64,
    heading: f64,
    q: &Vector6<f64>,
    ground_gradient: Option<&[Vector2<f64>; WHEELS]>,
) -> Matrix6<f64> {
    let eps = 1e-7;
    let mut jac = Matrix6::zeros();
    for k in 0..6 {
        let mut qp = *q;
        qp[k] += eps;
        let mut qm = *q;
        qm[k] -= eps;
        let (cp, cm) = (centres_site(g, north, east, heading, &qp), centres_site(g, north, east, heading, &qm));
        for i in 0..WHEELS {
            let dc = (cp[i] - cm[i]) / (2.0 * eps);
            jac[(i, k)] = -dc.z - ground_gradient.map_or(0.0, |gr| gr[i].dot(&Vector2::new(dc.x, dc.y)));
        }
    }
    jac
}

/// Height at which a vertical wheel of radius `r` centred above `(north, east)` and heading
/// along the horizontal unit vector `f` rests on the ground.
pub fn contact_height(ground: &SiteGround<'_>, north: f64, east: f64, f: &Vector2<f64>, r: f64) -> f64 {
    let profile = |s: f64| ground.height_m(north + s * f.x, east + s * f.y) + (r * r - s * s).max(0.0).sqrt();
    // Coarse samples uniform in the angle round the rim (dense near its ends, where √(r² − s²)
    // changes fastest).
    let half_pi = std::f64::consts::FRAC_PI_2;
    let at = |j: usize| r * (-half_pi + std::f64::consts::PI * j as f64 / (PROFILE_SAMPLES - 1) as f64).sin();
    let mut values = [0.0; PROFILE_SAMPLES];
    for (j, v) in values.iter_mut().enumerate() {
        *v = profile(at(j));
        if v.is_nan() {
            return f64::NAN;
        }
    }
    // Refine every local maximum of the samples (an edge of a rock makes one that the highest
    // sample can miss), the highest few first, by repeated grid search on its bracket: robust
    // where the profile jumps at an edge, unlike a golden-section search.
    let mut peaks: Vec<usize> = (0..PROFILE_SAMPLES)
        .filter(|&j| (j == 0 || values[j] >= values[j - 1]) && (j + 1 == PROFILE_SAMPLES || values[j] >= values[j + 1]))
        .collect();
    peaks.sort_by(|&a, &b| values[b].total_cmp(&values[a]));
    let mut best = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    for &j in peaks.iter().take(MAX_PEAKS) {
        let (mut a, mut b) = (at(j.saturating_sub(1)), at((j + 1).min(PROFILE_SAMPLES - 1)));
        for _ in 0..REFINE_ROUNDS {
            let h = (b - a) / REFINE_CELLS as f64;
            let (mut k_best, mut v_best) = (0usize, f64::NEG_INFINITY);
            for k in 0..=REFINE_CELLS {
                let v = profile(a + k as f64 * h);
                if v.is_nan() {
                    return f64::NAN;
                }
                if v > v_best {
                    (k_best, v_best) = (k, v);
                }
            }
            best = best.max(v_best);
            let centre = a + k_best as f64 * h;
            (a, b) = ((centre - h).max(-r), (centre + h).min(r));
        }
    }
    best
}

/// The wheel heights, required heights and contact-height gradients at one configuration.
struct Evaluation {
    centres: [Vector3<f64>; WHEELS],
    residual: Vector6<f64>,
    gradient: [Vector2<f64>; WHEELS],
}

/// Step of the finite difference of the contact height along the ground, metres.
const GRADIENT_STEP_M: f64 = 1e-3;

/// Solves the suspension at horizontal position `(north, east)` and heading ψ with the wheels
/// steered at `steer_rad`, starting from `warm` (or from a level rover at the ground height).
///
/// Newton's method on the six contact residuals `height(c_i(q)) − h_i(c_i(q))`, whose Jacobian
/// includes how the required height `h_i` changes as the wheel moves over the ground (needed where
/// a wheel meets a rock edge), with a backtracking line search on the largest residual.
pub fn solve(
    g: &RoverGeometry,
    ground: &SiteGround<'_>,
    north: f64,
    east: f64,
    heading: f64,
    steer_rad: &[f64; WHEELS],
    warm: Option<&SuspensionState>,
) -> Result<SuspensionState, RoverError> {
    let off_ground = |n: f64, e: f64| RoverError::OffGround { north_m: n, east_m: e };
    let mut q = match warm {
        Some(w) => w.q(),
        None => {
            let h = ground.height_m(north, east);
            if !h.is_finite() {
                return Err(off_ground(north, east));
            }
            Vector6::new(-h, 0.0, 0.0, 0.0, 0.0, 0.0)
        }
    };
    let r = g.wheel_radius_m;
    let evaluate = |q: &Vector6<f64>, with_gradient: bool| -> Result<Evaluation, RoverError> {
        let centres = centres_site(g, north, east, heading, q);
        let r_sr = r_site_rover(heading, q[1], q[2]);
        let mut residual = Vector6::zeros();
        let mut gradient = [Vector2::zeros(); WHEELS];
        for i in 0..WHEELS {
            let f3 = r_sr * Vector3::new(steer_rad[i].cos(), steer_rad[i].sin(), 0.0);
            let f = Vector2::new(f3.x, f3.y);
            let f = if f.norm() > 1e-6 { f.normalize() } else { Vector2::new(heading.cos(), heading.sin()) };
            let (x, y) = (centres[i].x, centres[i].y);
            let h = contact_height(ground, x, y, &f, r);
            if !h.is_finite() {
                return Err(off_ground(x, y));
            }
            residual[i] = -centres[i].z - h;
            if with_gradient {
                let hx = contact_height(ground, x + GRADIENT_STEP_M, y, &f, r);
                let hy = contact_height(ground, x, y + GRADIENT_STEP_M, &f, r);
                if !(hx.is_finite() && hy.is_finite()) {
                    return Err(off_ground(x, y));
                }
                gradient[i] = Vector2::new(hx - h, hy - h) / GRADIENT_STEP_M;
            }
        }
        Ok(Evaluation { centres, residual, gradient })
    };
    let state = |q: &Vector6<f64>, e: &Evaluation, iterations: usize| SuspensionState {
        z_m: q[0],
        pitch_rad: q[1],
        roll_rad: q[2],
        rocker_rad: q[3],
        bogie_rad: [q[4], q[5]],
        wheel_centres_site_m: e.centres,
        residual_m: e.residual.amax(),
        iterations,
    };
    // Newton with the linkage Jacobian alone converges on smooth ground; where a line search
    // fails (a wheel at a rock edge), the ground gradient under each wheel joins the Jacobian.
    let mut with_gradient = false;
    let mut current = evaluate(&q, with_gradient)?;
    let mut last_residual = current.residual.amax();
    let physical = |q: &Vector6<f64>| q.rows(1, 5).amax() < PHYSICAL_ANGLE_RAD;
    let mut best = (if physical(&q) { last_residual } else { f64::INFINITY }, q);
    for iteration in 0..MAX_ITERATIONS {
        if last_residual < CONTACT_TOLERANCE_M {
            if physical(&q) {
                return Ok(state(&q, &current, iteration));
            }
            break; // converged onto a folded linkage: not a rover
        }
        let jac = linkage_jacobian(g, north, east, heading, &q, with_gradient.then_some(&current.gradient));
        let Some(mut step) = jac.lu().solve(&(-current.residual)) else {
            break;
        };
        // Limit angle steps to 0.2 rad so that a poor start cannot fold the linkage.
        let max_angle = step.rows(1, 5).amax();
        if max_angle > 0.2 {
            step *= 0.2 / max_angle;
        }
        let mut accepted = None;
        for _ in 0..8 {
            let trial = q + step;
            if trial.iter().all(|v| v.is_finite()) {
                let e = evaluate(&trial, with_gradient)?;
                if e.residual.amax() < last_residual {
                    accepted = Some((trial, e));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((trial, e)) = accepted else {
            if with_gradient {
                break;
            }
            with_gradient = true;
            current = evaluate(&q, true)?;
            continue;
        };
        q = trial;
        let previous = last_residual;
        last_residual = e.residual.amax();
        current = e;
        if last_residual < best.0 && physical(&q) {
            best = (last_residual, q);
        }
        if !with_gradient && last_residual > 0.5 * previous && last_residual >= CONTACT_TOLERANCE_M {
            // Slow progress: the ground under a wheel is steep; use its gradient from now on.
            with_gradient = true;
            current = evaluate(&q, true)?;
        }
    }
    // Fallback where Newton on the kinked contact function stalls: a fixed point that freezes the
    // contact heights under the wheels, solves the (smooth) linkage for them, and repeats as the
    // wheels' horizontal places move with the attitude.
    if best.0 >= CONTACT_TOLERANCE_M * 1e3 {
        let mut qf = if best.0.is_finite() { best.1 } else { q };
        for round in 0..FIXED_POINT_ROUNDS {
            let e = evaluate(&qf, false)?;
            let heights: Vec<f64> = (0..WHEELS).map(|i| -e.centres[i].z - e.residual[i]).collect();
            // Linkage Newton towards the frozen heights (smooth, converges in a few steps).
            let mut ql = qf;
            for _ in 0..12 {
                let c = centres_site(g, north, east, heading, &ql);
                let res = Vector6::from_fn(|i, _| -c[i].z - heights[i]);
                if res.amax() < 1e-10 {
                    break;
                }
                let jac = linkage_jacobian(g, north, east, heading, &ql, None);
                let Some(mut step) = jac.lu().solve(&(-res)) else { break };
                let max_angle = step.rows(1, 5).amax();
                if max_angle > 0.2 {
                    step *= 0.2 / max_angle;
                }
                ql += step;
            }
            // Damp later rounds more and more, so that a wheel on an edge cannot make the iteration
            // cycle between resting on the edge and beside it.
            let damping = 4.0 / (4.0 + round as f64);
            qf += (ql - qf) * damping;
            if !qf.iter().all(|v| v.is_finite()) {
                break;
            }
            if !physical(&qf) {
                break;
            }
            let r = evaluate(&qf, false)?.residual.amax();
            if r < best.0 {
                best = (r, qf);
            }
            if r < CONTACT_TOLERANCE_M * 1e3 {
                break;
            }
        }
    }
    if best.0 < CONTACT_ACCEPT_M {
        let e = evaluate(&best.1, false)?;
        tracing::debug!(north, east, residual_m = best.0, "rocker-bogie contact accepted at its best residual");
        return Ok(state(&best.1, &e, MAX_ITERATIONS));
    }
    if warm.is_some() {
        // A warm start from the previous step can sit in the wrong basin (a wheel on one side of
        // a rock's edge when it belongs on the other): start once more from a level rover.
        return solve(g, ground, north, east, heading, steer_rad, None);
    }
    Err(RoverError::SuspensionNotConverged { north_m: north, east_m: east, residual_m: best.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Tilted {
        dn: f64,
        de: f64,
    }
    impl Ground for Tilted {
        fn elevation_m(&self, n: f64, e: f64) -> f64 {
            1.0 + self.dn * n + self.de * e
        }
        fn soil(&self, _: f64, _: f64) -> Soil {
            Soil::Hard
        }
    }

    #[test]
    fn level_rover_on_flat_ground_has_its_origin_on_the_ground() {
        let g = RoverGeometry::default();
        let ground = Tilted { dn: 0.0, de: 0.0 };
        let sg = SiteGround::new(&ground, [0.0, 0.0, 0.0]);
        let s = solve(&g, &sg, 3.0, -2.0, 0.7, &[0.0; 6], None).unwrap();
        assert!((s.z_m + 1.0).abs() < 1e-9);
        assert!(s.pitch_rad.abs() < 1e-9 && s.roll_rad.abs() < 1e-9 && s.rocker_rad.abs() < 1e-9);
        for c in s.wheel_centres_site_m {
            assert!((-c.z - 1.0 - g.wheel_radius_m).abs() < 1e-9);
        }
    }

    #[test]
    fn contact_height_on_a_slope_is_r_over_cos() {
        let ground = Tilted { dn: 0.3, de: 0.0 };
        let sg = SiteGround::new(&ground, [0.0, 0.0, 0.0]);
        let r = 0.125;
        let h = contact_height(&sg, 0.0, 0.0, &Vector2::new(1.0, 0.0), r);
        let alpha = 0.3f64.atan();
        assert!((h - (1.0 + r / alpha.cos())).abs() < 1e-8, "{}", h - (1.0 + r / alpha.cos()));
    }
}
