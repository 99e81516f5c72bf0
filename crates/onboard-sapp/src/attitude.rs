//! Attitude acquisition: tilt from the accelerometers, heading from the sun, and the rotation of
//! Mars that the gyros see.
//!
//! Attitude is `r_s_rover = Rz(ψ) Ry(θ) Rx(φ)`: heading ψ from north toward east, pitch θ nose
//! up, roll φ right side down (the MER convention, rover +X forward, +Y right, +Z down, S frame
//! +X north, +Y east, +Z down). Derivations: `docs/notes/onboard-sapp.md`.

use mars_frames::Epoch;
use mars_frames::local::LocalFrame;
use mars_frames::rotation::RotationModel;
use mars_frames::solar::{MarsSolarTime, sun_at};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// Roll and pitch, radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tilt {
    /// Roll φ, right side down positive.
    pub roll_rad: f64,
    /// Pitch θ, nose up positive.
    pub pitch_rad: f64,
}

/// The attitude `Rz(ψ) Ry(θ) Rx(φ)`.
pub fn attitude(heading_rad: f64, tilt: Tilt) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(tilt.roll_rad, tilt.pitch_rad, heading_rad)
}

/// Heading of an attitude: the azimuth of the rover's +X axis projected on the S-frame horizon.
pub fn heading_of(r_s_rover: &UnitQuaternion<f64>) -> f64 {
    let m = r_s_rover.to_rotation_matrix();
    m[(1, 0)].atan2(m[(0, 0)])
}

/// Roll and pitch of an attitude.
pub fn tilt_of(r_s_rover: &UnitQuaternion<f64>) -> Tilt {
    let (roll_rad, pitch_rad, _) = r_s_rover.euler_angles();
    Tilt { roll_rad, pitch_rad }
}

/// Roll and pitch from the S-frame down direction seen in rover axes, `d = R_s_roverᵀ ẑ =
/// (−sin θ, sin φ cos θ, cos φ cos θ)`. `None` when `d` is zero or not finite.
pub fn tilt_from_down(down_rover: &Vector3<f64>) -> Option<Tilt> {
    let n = down_rover.norm();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    let d = down_rover / n;
    Some(Tilt { roll_rad: d.y.atan2(d.z), pitch_rad: (-d.x).atan2(d.y.hypot(d.z)) })
}

/// The heading that turns the sun's rover-frame direction `sun_rover` into its S-frame direction
/// `sun_s`, given the rover's tilt: with `u = Ry(θ) Rx(φ) sun_rover` (the direction in levelled
/// rover axes), `ψ = atan2(sun_s.y, sun_s.x) − atan2(u.y, u.x)`. `None` when either horizontal
/// projection vanishes (the sun at the zenith).
pub fn heading_from_sun(sun_rover: &Vector3<f64>, sun_s: &Vector3<f64>, tilt: Tilt) -> Option<f64> {
    let level = attitude(0.0, tilt) * sun_rover;
    if level.x.hypot(level.y) < 1e-9 || sun_s.x.hypot(sun_s.y) < 1e-9 {
        return None;
    }
    Some(wrap_pi(sun_s.y.atan2(sun_s.x) - level.y.atan2(level.x)))
}

/// 1-σ of a sun heading: the sighting's error across the line of sight, `σ / cos(el)` in azimuth,
/// with the tilt's error carried into azimuth by `tan(el)`.
pub fn sun_heading_sigma(sigma_sun_rad: f64, elevation_rad: f64, sigma_tilt_rad: f64) -> f64 {
    let c = elevation_rad.cos().max(1e-6);
    ((sigma_sun_rad / c).powi(2) + (sigma_tilt_rad * elevation_rad.tan()).powi(2)).sqrt()
}

/// The sun at the landing site through `mars-frames`' solar geometry (Mars24): its unit direction
/// in S axes. Across a site of a few hundred metres the sun's direction in the S axes changes by
/// its parallax only (< 10⁻⁸ rad), so the S-frame origin stands for the rover's place.
pub fn sun_direction_s(epoch: Epoch, site: &LocalFrame) -> Vector3<f64> {
    sun_at(&MarsSolarTime::at(epoch), site).direction_s
}

/// The rotation rate of Mars (body-fixed frame against inertial space) in S axes, rad/s. A
/// navigation-grade gyro senses it (≈ 7.088·10⁻⁵ rad/s, 15 °/h of the 1 °/h class bias); the
/// estimator removes it from every increment.
pub fn mars_rate_s(model: &RotationModel, epoch: Epoch, site: &LocalFrame) -> Vector3<f64> {
    site.r_mbf_s().transpose() * model.attitude(epoch).omega_mbf_rad_s
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI { w + std::f64::consts::TAU } else { w }
}

/// The rotation of a gyro increment (rotation vector in rover axes) as a quaternion.
pub fn rotation_of(delta_angle_rad: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*delta_angle_rad)
}

/// The horizontal-plane projector `I − ẑẑᵀ` (S axes).
pub fn horizontal() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tilt_and_sun_heading_invert_the_attitude() {
        let tilt = Tilt { roll_rad: 0.12, pitch_rad: -0.21 };
        let heading = 2.4;
        let r = attitude(heading, tilt);
        let down = r.inverse() * Vector3::z();
        let t = tilt_from_down(&(down * 3.71)).unwrap();
        assert!((t.roll_rad - tilt.roll_rad).abs() < 1e-14 && (t.pitch_rad - tilt.pitch_rad).abs() < 1e-14);
        let sun_s = Vector3::new(0.3, -0.5, -0.6).normalize();
        let sun_rover = r.inverse() * sun_s;
        let h = heading_from_sun(&sun_rover, &sun_s, t).unwrap();
        assert!((wrap_pi(h - heading)).abs() < 1e-13, "{h}");
        assert!((heading_of(&r) - heading).abs() < 1e-14);
        let back = tilt_of(&r);
        assert!((back.roll_rad - tilt.roll_rad).abs() < 1e-14);
        assert!(tilt_from_down(&Vector3::zeros()).is_none());
        assert!(heading_from_sun(&Vector3::z(), &sun_s, Tilt { roll_rad: 0.0, pitch_rad: 0.0 }).is_none());
    }

    #[test]
    fn mars_rate_has_its_magnitude_and_tilts_with_latitude() {
        let p = mars_frames::shape::Planetocentric::from_degrees(-14.5692, 175.4729, 3_394_000.0).unwrap();
        let frame = LocalFrame::at(p.to_xyz()).unwrap();
        let epoch = mars_frames::time::parse_utc("2004-01-10T12:00:00Z").unwrap();
        let w = mars_rate_s(&RotationModel::li2004(), epoch, &frame);
        // 360°/sidereal day of 88642.66 s.
        assert!((w.norm() - std::f64::consts::TAU / 88_642.66).abs() < 1e-8, "{}", w.norm());
        // Down component: −|ω| sin(geodetic latitude) (the spin axis points up-north at the equator;
        // in the southern hemisphere it points into the ground: +Z down positive).
        assert!(w.z > 0.0 && (w.z / w.norm() - 14.5692f64.to_radians().sin()).abs() < 0.01, "{w}");
        assert!(w.y.abs() < 1e-6 * w.norm(), "{w}");
    }
}
