//! Solar geometry on Mars: the Sun from the heliocentric orbit of Mars and the rotation model,
//! and the Mars24 algorithm (Allison & McEwen 2000, Planet. Space Sci. 48, 215–235, with the
//! revisions published on the Mars24 "Algorithm and Worked Examples" page of NASA GISS).
//!
//! # Two Suns
//!
//! - [`MarsSolarTime::at`] / [`MarsSolarTime::at_with`] — **the accurate Sun**, used by
//!   `roverloc frames sun`, sun finding and the simulator's shading: the heliocentric position of
//!   Mars from VSOP87A (Bretagnon & Francou 1988, the full series), rotated from the J2000
//!   ecliptic to ICRF, the Sun's direction `−r` corrected for stellar aberration by Mars' orbital
//!   velocity (≈ 0.005°; the light time of the Sun itself moves it by < 1e-7 rad), then carried to
//!   the body-fixed frame by the caller's rotation model (`li2004` by default, or `iau2015`).
//!   From that direction: the sub-solar point (its planetographic latitude is the Sun's
//!   declination in the body frame), Ls (the Sun's longitude from Mars' vernal equinox,
//!   `x = pole × orbit normal`, as SPICE's LSPCN), the equation of time (true minus Mars24 mean
//!   solar time) and so LTST. Against JPL DE421 with the IAU 2015 rotation every output is within
//!   0.001° (0.0001 h); see `docs/notes/sun.md` and `tests/reference/sun_de421.py`.
//! - [`MarsSolarTime::mars24`] / [`MarsSolarTime::from_days`] — Mars24 as published, kept for what
//!   Mars24 says (its worked examples are tests of it). Its declination formula lies up to 0.25°
//!   from the ephemeris Sun's, and its Ls up to 0.007°.
//!
//! Mean solar time (Mars Sol Date, MTC, LMST) is Mars24's definition in both.
//!
//! The sun's direction at a site ([`sun_at`]) accounts for the parallax of the site (up to
//! 0.0009°) and is about the ellipsoid normal (azimuth from north, clockwise; elevation above the
//! geodetic horizon).
//!
//! Mars24 counts time in TT; the ephemeris uses TDB.

use hifitime::Epoch;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::local::LocalFrame;
use crate::rotation::RotationModel;
use crate::shape::{Ellipsoid, wrap_two_pi};
use crate::time::{tdb_days_past_j2000, tt_days_past_j2000};

/// The astronomical unit, metres (IAU 2012 Resolution B2).
pub const AU_M: f64 = 149_597_870_700.0;

/// The speed of light, m/s.
pub const SPEED_OF_LIGHT_M_S: f64 = 299_792_458.0;

/// Seconds in a day.
const DAY_S: f64 = 86_400.0;

/// Julian date of J2000.0 (TDB).
const JD_J2000: f64 = 2_451_545.0;

/// VSOP87's ecliptic and equinox of J2000 → the equatorial FK5 J2000 frame (Bretagnon & Francou
/// 1988, the VSOP87 distribution's README): `v_icrf = VSOP87_TO_ICRF · v_vsop`. FK5 and ICRF
/// differ by ~0.02″, five hundred times less than the 0.01° this serves.
const VSOP87_TO_ICRF: [[f64; 3]; 3] = [
    [1.0, 0.000_000_440_360, -0.000_000_190_919],
    [-0.000_000_479_966, 0.917_482_137_087, -0.397_776_982_902],
    [0.0, 0.397_776_982_902, 0.917_482_137_087],
];

/// Step of the finite difference that gives Mars' orbital velocity, days (its error, ~ωh/2 of the
/// velocity, moves the aberration by < 1e-9 rad).
const VELOCITY_STEP_DAYS: f64 = 0.01;

/// Which Sun a [`MarsSolarTime`] carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SunSource {
    /// Mars24 as published (Ls, equation of time, declination, distance from its formulas).
    Mars24,
    /// The heliocentric orbit (VSOP87A) with aberration, in the body frame of the caller's
    /// rotation model.
    Ephemeris,
}

/// The Sun seen from the centre of Mars at one epoch, from the heliocentric orbit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EphemerisSun {
    /// Unit vector from Mars' centre toward the Sun as seen (aberration included), ICRF axes.
    pub direction_icrf: Vector3<f64>,
    /// The same, body-fixed axes.
    pub direction_mbf: Vector3<f64>,
    /// Distance of Mars from the Sun, AU.
    pub distance_au: f64,
    /// Areocentric solar longitude Ls, degrees 0–360.
    pub ls_deg: f64,
}

/// Heliocentric position of Mars, ICRF axes, AU, at `tdb_days` days of TDB past J2000 (VSOP87A).
pub fn mars_heliocentric_icrf_au(tdb_days: f64) -> Vector3<f64> {
    let r = vsop87::vsop87a::mars(JD_J2000 + tdb_days);
    let m = &VSOP87_TO_ICRF;
    Vector3::new(
        m[0][0] * r.x + m[0][1] * r.y + m[0][2] * r.z,
        m[1][0] * r.x + m[1][1] * r.y + m[1][2] * r.z,
        m[2][0] * r.x + m[2][1] * r.y + m[2][2] * r.z,
    )
}

impl EphemerisSun {
    /// The Sun at `epoch` in the body frame of `rotation`.
    pub fn at(epoch: Epoch, rotation: &RotationModel) -> Self {
        let d = tdb_days_past_j2000(epoch);
        let r = mars_heliocentric_icrf_au(d);
        let r_before = mars_heliocentric_icrf_au(d - VELOCITY_STEP_DAYS);
        // Mars' velocity about the Sun (the Sun's own ~12 m/s about the barycentre is 5e-4 of it).
        let v_m_s = (r - r_before) * (AU_M / (VELOCITY_STEP_DAYS * DAY_S));
        let distance_au = r.norm();
        let geometric = -r / distance_au;
        // Stellar aberration: an observer moving at v sees light from u arrive from u + v/c.
        let direction_icrf = (geometric + v_m_s / SPEED_OF_LIGHT_M_S).normalize();
        let m = rotation.m_mbf_icrf(epoch);
        let direction_mbf = m * direction_icrf;
        // Ls: longitude in the orbit plane from Mars' vernal equinox (x = pole × orbit normal).
        let pole = m.row(2).transpose();
        let normal = r.cross(&v_m_s).normalize();
        let x = pole.cross(&normal).normalize();
        let y = normal.cross(&x);
        let ls_deg = direction_icrf.dot(&y).atan2(direction_icrf.dot(&x)).to_degrees().rem_euclid(360.0);
        Self { direction_icrf, direction_mbf, distance_au, ls_deg }
    }
}

/// Ratio of the Mars solar day to the Earth day (Mars24 C-2).
pub const SOL_IN_DAYS: f64 = 1.027_491_251_7;

/// The solar quantities at one epoch (degrees and hours as Mars24 gives them). `source` says which
/// Sun the Ls, equation of time, sub-solar point and distance are; the mean-Sun quantities (M,
/// αFMS, PBS, ν − M, MSD, MTC) are Mars24's in both.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MarsSolarTime {
    /// ΔtJ2000: days of TT since J2000.0 TT.
    pub delta_t_j2000_days: f64,
    /// Mars mean anomaly M, degrees (B-1).
    pub mean_anomaly_deg: f64,
    /// Angle of the fictitious mean sun αFMS, degrees (B-2).
    pub alpha_fms_deg: f64,
    /// Perturbers PBS, degrees (B-3).
    pub perturbers_deg: f64,
    /// Equation of centre ν − M, degrees (B-4).
    pub equation_of_center_deg: f64,
    /// Areocentric solar longitude Ls, degrees, 0–360 (B-5).
    pub ls_deg: f64,
    /// Equation of time, degrees (C-1); hours = degrees / 15.
    pub eot_deg: f64,
    /// Mars Sol Date (C-2).
    pub mars_sol_date: f64,
    /// Coordinated Mars Time, mean solar time at the prime meridian, hours 0–24 (C-2).
    pub mtc_hours: f64,
    /// Subsolar longitude, degrees east, 0–360 (C-5, converted from west).
    pub subsolar_lon_east_deg: f64,
    /// Declination of the sun (planetographic subsolar latitude), degrees (D-1).
    pub declination_deg: f64,
    /// Heliocentric distance of Mars, AU (D-2).
    pub heliocentric_distance_au: f64,
    /// Which Sun: Mars24's formulas or the ephemeris.
    pub source: SunSource,
}

/// Perturbation terms of B-3: amplitude (deg), period τ (Julian years), phase φ (deg).
const PERTURBERS: [(f64, f64, f64); 7] = [
    (0.0071, 2.2353, 49.409),
    (0.0057, 2.7543, 168.173),
    (0.0039, 1.1177, 191.837),
    (0.0037, 15.7866, 21.736),
    (0.0021, 2.1354, 15.704),
    (0.0020, 2.4694, 95.528),
    (0.0018, 32.8493, 49.095),
];

fn sin_deg(x: f64) -> f64 {
    x.to_radians().sin()
}

fn cos_deg(x: f64) -> f64 {
    x.to_radians().cos()
}

impl MarsSolarTime {
    /// The accurate Sun at `epoch` in the body frame of the paper's rotation model (`li2004`).
    pub fn at(epoch: Epoch) -> Self {
        Self::at_with(epoch, &RotationModel::li2004())
    }

    /// The accurate Sun at `epoch` in the body frame of `rotation` (module docs): Ls, equation of
    /// time, sub-solar point and distance from [`EphemerisSun`]; mean solar time from Mars24.
    pub fn at_with(epoch: Epoch, rotation: &RotationModel) -> Self {
        let mut s = Self::mars24(epoch);
        let sun = EphemerisSun::at(epoch, rotation);
        let d = sun.direction_mbf;
        let lon_east = d.y.atan2(d.x).to_degrees().rem_euclid(360.0);
        s.ls_deg = sun.ls_deg;
        s.subsolar_lon_east_deg = lon_east;
        s.declination_deg = d.z.clamp(-1.0, 1.0).asin().to_degrees();
        s.heliocentric_distance_au = sun.distance_au;
        // LTST = LMST + EOT and LTST = 12 h at the sub-solar longitude.
        let eot = (360.0 - lon_east) - 180.0 - 15.0 * s.mtc_hours;
        s.eot_deg = (eot + 180.0).rem_euclid(360.0) - 180.0;
        s.source = SunSource::Ephemeris;
        s
    }

    /// The Mars24 quantities at `epoch` (Mars24 as published).
    pub fn mars24(epoch: Epoch) -> Self {
        Self::from_days(tt_days_past_j2000(epoch))
    }

    /// The Mars24 quantities at ΔtJ2000 days of TT past J2000.0 TT (Mars24 as published).
    pub fn from_days(dt: f64) -> Self {
        let m = 19.3871 + 0.524_020_73 * dt;
        let alpha_fms = 270.3871 + 0.524_038_496 * dt;
        let pbs: f64 = PERTURBERS.iter().map(|&(a, tau, phi)| a * cos_deg(0.985_626 * dt / tau + phi)).sum();
        let nu_m = (10.691 + 3.0e-7 * dt) * sin_deg(m)
            + 0.623 * sin_deg(2.0 * m)
            + 0.050 * sin_deg(3.0 * m)
            + 0.005 * sin_deg(4.0 * m)
            + 0.0005 * sin_deg(5.0 * m)
            + pbs;
        let ls = (alpha_fms + nu_m).rem_euclid(360.0);
        let eot = 2.861 * sin_deg(2.0 * ls) - 0.071 * sin_deg(4.0 * ls) + 0.002 * sin_deg(6.0 * ls) - nu_m;
        let msd = (dt - 4.5) / SOL_IN_DAYS + 44_796.0 - 0.000_962_6;
        let mtc = (24.0 * msd).rem_euclid(24.0);
        let subsolar_west = (mtc * 15.0 + eot + 180.0).rem_euclid(360.0);
        let declination = (0.42565 * sin_deg(ls)).asin().to_degrees() + 0.25 * sin_deg(ls);
        let r_au = 1.523_679_34
            * (1.004_36
                - 0.093_09 * cos_deg(m)
                - 0.004_336 * cos_deg(2.0 * m)
                - 0.000_31 * cos_deg(3.0 * m)
                - 0.000_03 * cos_deg(4.0 * m));
        Self {
            delta_t_j2000_days: dt,
            mean_anomaly_deg: m.rem_euclid(360.0),
            alpha_fms_deg: alpha_fms.rem_euclid(360.0),
            perturbers_deg: pbs,
            equation_of_center_deg: nu_m,
            ls_deg: ls,
            eot_deg: eot,
            mars_sol_date: msd,
            mtc_hours: mtc,
            subsolar_lon_east_deg: (360.0 - subsolar_west).rem_euclid(360.0),
            declination_deg: declination,
            heliocentric_distance_au: r_au,
            source: SunSource::Mars24,
        }
    }

    /// Local mean solar time at an east longitude, hours 0–24 (C-3).
    pub fn lmst_hours(&self, lon_east_deg: f64) -> f64 {
        (self.mtc_hours + lon_east_deg / 15.0).rem_euclid(24.0)
    }

    /// Local true solar time at an east longitude, hours 0–24 (C-4).
    pub fn ltst_hours(&self, lon_east_deg: f64) -> f64 {
        (self.lmst_hours(lon_east_deg) + self.eot_deg / 15.0).rem_euclid(24.0)
    }

    /// Unit vector from the centre of Mars to the sun, body-fixed axes.
    pub fn sun_direction_mbf(&self) -> Vector3<f64> {
        let (sd, cd) = self.declination_deg.to_radians().sin_cos();
        let (sl, cl) = self.subsolar_lon_east_deg.to_radians().sin_cos();
        Vector3::new(cd * cl, cd * sl, sd)
    }

    /// Position of the sun relative to the centre of Mars, body-fixed axes, metres.
    pub fn sun_position_mbf(&self) -> Vector3<f64> {
        self.sun_direction_mbf() * (self.heliocentric_distance_au * AU_M)
    }

    /// Planetocentric latitude of the subsolar point on the IAU ellipsoid, degrees. (The
    /// declination is its planetographic latitude: the normal there points at the sun.)
    pub fn subsolar_planetocentric_lat_deg(&self) -> f64 {
        Ellipsoid::mars_iau().planetocentric_lat(self.declination_deg.to_radians()).to_degrees()
    }
}

/// The sun as seen from a site.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SunAtSite {
    /// Azimuth from north, clockwise (toward east), degrees 0–360.
    pub azimuth_deg: f64,
    /// Elevation above the geodetic horizon, degrees.
    pub elevation_deg: f64,
    /// Unit vector toward the sun in the site's S frame (north, east, down).
    pub direction_s: Vector3<f64>,
}

/// The sun's azimuth and elevation at a local frame's origin.
pub fn sun_at(solar: &MarsSolarTime, site: &LocalFrame) -> SunAtSite {
    let to_sun_mbf = solar.sun_position_mbf() - site.origin_mbf;
    let d = site.r_mbf_s().transpose() * to_sun_mbf.normalize();
    let azimuth = wrap_two_pi(d.y.atan2(d.x)).to_degrees();
    let elevation = (-d.z).clamp(-1.0, 1.0).asin().to_degrees();
    SunAtSite { azimuth_deg: azimuth, elevation_deg: elevation, direction_s: d }
}

/// Convenience: the (accurate, `li2004`) sun at an epoch seen from a body-fixed site.
pub fn sun_at_epoch(epoch: Epoch, site_mbf: Vector3<f64>) -> Result<(MarsSolarTime, SunAtSite)> {
    let frame = LocalFrame::at(site_mbf)?;
    let solar = MarsSolarTime::at(epoch);
    let sun = sun_at(&solar, &frame);
    Ok((solar, sun))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shape::Planetocentric;

    #[test]
    fn sun_is_overhead_at_the_subsolar_point() {
        let solar = MarsSolarTime::from_days(1463.07471);
        let e = Ellipsoid::mars_iau();
        let p = e.to_xyz(&crate::shape::Planetographic {
            lat_rad: solar.declination_deg.to_radians(),
            lon_west_rad: wrap_two_pi(-solar.subsolar_lon_east_deg.to_radians()),
            height_m: 0.0,
        });
        let sun = sun_at(&solar, &LocalFrame::at(p).unwrap());
        assert!(sun.elevation_deg > 89.99, "{}", sun.elevation_deg);
        // LTST at the subsolar longitude is noon.
        let ltst = solar.ltst_hours(solar.subsolar_lon_east_deg);
        assert!((ltst - 12.0).abs() < 1e-9, "{ltst}");
    }

    #[test]
    fn ephemeris_sun_is_self_consistent() {
        // LTST is 12 h at the sub-solar longitude (EOT consistent with MTC), the sub-solar point
        // sees the Sun overhead, and the mean-time quantities are Mars24's.
        let epoch = crate::time::parse_utc("2021-09-15T06:30:00Z").unwrap_or_else(|_| Epoch::from_tdb_seconds(0.0));
        let s = MarsSolarTime::at_with(epoch, &RotationModel::iau2015());
        assert_eq!(s.source, SunSource::Ephemeris);
        assert!((s.ltst_hours(s.subsolar_lon_east_deg) - 12.0).abs() < 1e-9);
        let m = MarsSolarTime::mars24(epoch);
        assert_eq!((m.source, m.mtc_hours), (SunSource::Mars24, s.mtc_hours));
        let d = s.sun_direction_mbf();
        let sun = EphemerisSun::at(epoch, &RotationModel::iau2015());
        assert!((d - sun.direction_mbf).norm() < 1e-12);
        // Aberration: 20.5″·(1.52 AU / r)^½-ish, between 0.004° and 0.0055° for Mars.
        let geometric = -mars_heliocentric_icrf_au(tdb_days_past_j2000(epoch)).normalize();
        let ab = geometric.angle(&sun.direction_icrf).to_degrees();
        assert!(ab > 0.004 && ab < 0.0055, "{ab}");
    }

    #[test]
    fn sun_is_on_the_meridian_at_true_noon() {
        // At LTST 12:00 a site south of the subsolar point sees the sun due north.
        let solar = MarsSolarTime::from_days(5000.0);
        let lon = solar.subsolar_lon_east_deg;
        let site = Planetocentric {
            lat_rad: (solar.declination_deg - 30.0).to_radians(),
            lon_east_rad: lon.to_radians(),
            radius_m: 3_390_000.0,
        };
        let sun = sun_at(&solar, &LocalFrame::at(site.to_xyz()).unwrap());
        let az = sun.azimuth_deg.min(360.0 - sun.azimuth_deg);
        assert!(az < 1e-3, "{}", sun.azimuth_deg);
        assert!((sun.elevation_deg - 60.0).abs() < 0.3, "{}", sun.elevation_deg);
    }
}
