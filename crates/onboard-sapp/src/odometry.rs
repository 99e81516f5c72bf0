//! Six-wheel odometry: the rover's planar motion over one sample from the wheels' arc lengths and
//! steering angles, and MER's straight/turn blend for the turning angle.
//!
//! Each wheel `i` at `(x_i, y_i)` in the rover frame rolls an arc `s_i` (encoder counts × 2πr / N)
//! along its steering direction `δ_i` (0 for the middle wheels). A rigid planar motion
//! `(dx, dy, dψ)` of the rover origin moves the wheel by `(dx − dψ·y_i, dy + dψ·x_i)`; the six
//! wheels give six 2-vectors `s_i (cos δ_i, sin δ_i)` and the motion is their least-squares fit
//! (twelve equations, three unknowns), so `dψ` is the turning angle of all six wheels together.
//! Derivation and the blend: `docs/notes/onboard-sapp.md`.

use nalgebra::{Matrix3, Vector3};

/// Index of each corner wheel's steering angle in the encoder record (LF, LR, RF, RR) by wheel
/// (LF, LM, LR, RF, RM, RR); `None` for the middle wheels, which do not steer.
pub const STEER_INDEX: [Option<usize>; 6] = [Some(0), None, Some(1), Some(2), None, Some(3)];

/// The planar motion of the rover origin over one sample, rover axes at the sample's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarMotion {
    /// Forward arc of the origin, metres (the `dx` of the fit).
    pub dx_m: f64,
    /// Rightward arc of the origin, metres.
    pub dy_m: f64,
    /// Turning angle of the six wheels, radians, positive to the right (about +Z down).
    pub dpsi_rad: f64,
}

/// The least-squares rigid motion of six wheels at `wheels_xy_m` rolling `arc_m` along `steer_rad`
/// (per wheel, order LF, LM, LR, RF, RM, RR). `None` when the wheel layout is degenerate (all
/// wheels on one point).
pub fn six_wheel_motion(wheels_xy_m: &[[f64; 2]; 6], steer_rad: &[f64; 6], arc_m: &[f64; 6]) -> Option<PlanarMotion> {
    let mut ata = Matrix3::zeros();
    let mut atu = Vector3::zeros();
    for i in 0..6 {
        let [x, y] = wheels_xy_m[i];
        let (s, c) = steer_rad[i].sin_cos();
        let (ux, uy) = (arc_m[i] * c, arc_m[i] * s);
        // Rows: [1, 0, −y]·m = ux and [0, 1, x]·m = uy.
        ata += Matrix3::new(1.0, 0.0, -y, 0.0, 1.0, x, -y, x, x * x + y * y);
        atu += Vector3::new(ux, uy, -y * ux + x * uy);
    }
    let m = ata.cholesky()?.solve(&atu);
    Some(PlanarMotion { dx_m: m.x, dy_m: m.y, dpsi_rad: m.z })
}

/// Curvature (|turn| per metre of arc) below which a motion is driven "straight": the turning
/// angle is the wheels', 1/m.
pub const STRAIGHT_CURVATURE_PER_M: f64 = 0.05;
/// Curvature above which a motion is a "tight turn": the turning angle is the gyro's, 1/m.
pub const TIGHT_CURVATURE_PER_M: f64 = 0.5;

/// MER's blend of the turning angle: the wheels' in nearly straight driving, the gyro's in tight
/// turns (and turns in place), linear in curvature between [`STRAIGHT_CURVATURE_PER_M`] and
/// [`TIGHT_CURVATURE_PER_M`]. Returns the blended angle and the gyro's weight.
pub fn blended_turn(motion: &PlanarMotion, gyro_dpsi_rad: f64) -> (f64, f64) {
    let arc = motion.dx_m.hypot(motion.dy_m);
    let curvature = if arc > 1e-12 { motion.dpsi_rad.abs().max(gyro_dpsi_rad.abs()) / arc } else { f64::INFINITY };
    let w =
        ((curvature - STRAIGHT_CURVATURE_PER_M) / (TIGHT_CURVATURE_PER_M - STRAIGHT_CURVATURE_PER_M)).clamp(0.0, 1.0);
    ((1.0 - w) * motion.dpsi_rad + w * gyro_dpsi_rad, w)
}

/// The chord of a constant-curvature motion, rover axes at the motion's *middle*: a body velocity
/// `(dx, dy)` held while turning by `dψ` moves the origin by `sinc(dψ/2)·(dx, dy)` rotated by
/// `dψ/2` from the start axes; this returns `sinc(dψ/2)·(dx, dy)` (the caller applies the
/// mid-sample attitude).
pub fn chord_mid_axes(motion: &PlanarMotion, dpsi_rad: f64) -> [f64; 2] {
    let h = 0.5 * dpsi_rad;
    let sinc = if h.abs() < 1e-6 { 1.0 - h * h / 6.0 } else { h.sin() / h };
    [sinc * motion.dx_m, sinc * motion.dy_m]
}

#[cfg(test)]
mod tests {
    use super::*;

    const WHEELS: [[f64; 2]; 6] = [[0.7, -0.58], [0.0, -0.58], [-0.65, -0.58], [0.7, 0.58], [0.0, 0.58], [-0.65, 0.58]];

    #[test]
    fn a_turn_in_place_is_all_turn() {
        // Each wheel steered perpendicular to its radius, rolling ρ_i·a: a pure rotation by a.
        let a = 0.01;
        let mut steer = [0.0; 6];
        let mut arc = [0.0; 6];
        for i in 0..6 {
            let [x, y] = WHEELS[i];
            // Velocity of the wheel point for a unit yaw rate: (−y, x).
            let (vx, vy) = (-y, x);
            let mut d = vy.atan2(vx);
            let mut sign = 1.0;
            if d > std::f64::consts::FRAC_PI_2 {
                d -= std::f64::consts::PI;
                sign = -1.0;
            } else if d < -std::f64::consts::FRAC_PI_2 {
                d += std::f64::consts::PI;
                sign = -1.0;
            }
            steer[i] = d;
            arc[i] = sign * a * vx.hypot(vy);
        }
        // The middle wheels cannot steer: they skid; the fit still finds the rotation from the
        // corners (middle wheels at x = 0 roll ∓y·a straight ahead, exactly what the turn asks).
        let m = six_wheel_motion(&WHEELS, &steer, &arc).unwrap();
        assert!(m.dx_m.abs() < 1e-15 && m.dy_m.abs() < 1e-15, "{m:?}");
        assert!((m.dpsi_rad - a).abs() < 1e-15, "{m:?}");
        let (t, w) = blended_turn(&m, 0.0123);
        assert_eq!(w, 1.0);
        assert_eq!(t, 0.0123);
    }

    #[test]
    fn straight_driving_uses_the_wheels() {
        let m = six_wheel_motion(&WHEELS, &[0.0; 6], &[0.01; 6]).unwrap();
        assert!((m.dx_m - 0.01).abs() < 1e-16 && m.dy_m.abs() < 1e-16 && m.dpsi_rad.abs() < 1e-16);
        let (t, w) = blended_turn(&m, 1e-5);
        assert_eq!(w, 0.0);
        assert!(t.abs() < 1e-16);
        let c = chord_mid_axes(&m, 0.0);
        assert!((c[0] - m.dx_m).abs() < 1e-18 && c[1].abs() < 1e-18);
    }
}
