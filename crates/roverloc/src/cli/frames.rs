//! `roverloc frames …`: coordinate conversions, the rotation of Mars, local frames and the sun, as
//! PROJ's `cs2cs` is for Earth.

use std::io::{BufRead, Write};

use anyhow::{Context, Result, bail};
use mars_frames::local::LocalFrame;
use mars_frames::rotation::RotationModel;
use mars_frames::shape::{Ellipsoid, Planetocentric, Planetographic};
use mars_frames::solar::{MarsSolarTime, sun_at};
use mars_frames::time::{parse_utc, tdb_seconds_past_j2000};
use nalgebra::Vector3;
use serde::Serialize;

/// A coordinate system of `frames convert`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CoordSystem {
    /// Planetocentric: lat_deg (of the point), lon_east_deg (0–360), radius_m.
    Ocentric,
    /// Planetographic: lat_deg (geodetic), lon_west_deg (0–360), height_m above the IAU ellipsoid.
    Ographic,
    /// Body-fixed Cartesian x, y, z in metres.
    Xyz,
}

impl std::str::FromStr for CoordSystem {
    type Err = mars_frames::FramesError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "ocentric" => Ok(Self::Ocentric),
            "ographic" => Ok(Self::Ographic),
            "xyz" => Ok(Self::Xyz),
            _ => Err(mars_frames::FramesError::UnknownName {
                kind: "coordinate system",
                name: s.to_string(),
                expected: "ocentric, ographic, xyz",
            }),
        }
    }
}

/// A local frame of `frames local`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LocalKind {
    /// The S frame: north, east, down.
    S,
    /// LSC: east, north, up.
    Lsc,
}

impl std::str::FromStr for LocalKind {
    type Err = mars_frames::FramesError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "s" => Ok(Self::S),
            "lsc" => Ok(Self::Lsc),
            _ => Err(mars_frames::FramesError::UnknownName {
                kind: "local frame",
                name: s.to_string(),
                expected: "s, lsc",
            }),
        }
    }
}

/// Reads three numbers separated by commas and/or white space.
pub fn parse_triple(line: &str) -> Result<[f64; 3]> {
    let fields: Vec<&str> = line.split(|c: char| c == ',' || c.is_whitespace()).filter(|f| !f.is_empty()).collect();
    if fields.len() != 3 {
        bail!("expected three numbers, found {} field(s)", fields.len());
    }
    let mut out = [0.0; 3];
    for (k, f) in fields.iter().enumerate() {
        let v: f64 = f.parse().with_context(|| format!("field {} ({f:?}) is not a number", k + 1))?;
        if !v.is_finite() {
            bail!("field {} ({f:?}) is not finite", k + 1);
        }
        out[k] = v;
    }
    Ok(out)
}

/// Converts one triple between coordinate systems (IAU ellipsoid for `ographic`).
pub fn convert_triple(from: CoordSystem, to: CoordSystem, v: [f64; 3]) -> Result<[f64; 3]> {
    let e = Ellipsoid::mars_iau();
    let xyz = match from {
        CoordSystem::Ocentric => Planetocentric::from_degrees(v[0], v[1], v[2])?.to_xyz(),
        CoordSystem::Ographic => e.to_xyz(&Planetographic::from_degrees(v[0], v[1], v[2])?),
        CoordSystem::Xyz => Vector3::new(v[0], v[1], v[2]),
    };
    Ok(match to {
        CoordSystem::Ocentric => {
            let c = Planetocentric::from_xyz(&xyz)?;
            [c.lat_rad.to_degrees(), c.lon_east_rad.to_degrees(), c.radius_m]
        }
        CoordSystem::Ographic => {
            let g = e.to_planetographic(&xyz)?;
            [g.lat_rad.to_degrees(), g.lon_west_rad.to_degrees(), g.height_m]
        }
        CoordSystem::Xyz => [xyz.x, xyz.y, xyz.z],
    })
}

/// What a line-by-line filter did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FilterSummary {
    /// Lines converted.
    pub converted: usize,
    /// Lines rejected (each reported on the error stream).
    pub rejected: usize,
}

/// Runs a per-line conversion over `input`: blank lines and lines starting with `#` are skipped,
/// each good line gives one output line (full precision, space-separated), each bad line a message
/// naming its line number on `errors` (the line filter of `roverloc camera` with three numbers).
pub fn filter_lines(
    input: impl BufRead,
    output: impl Write,
    errors: impl Write,
    mut convert: impl FnMut([f64; 3]) -> Result<[f64; 3]>,
) -> Result<FilterSummary> {
    super::camera::filter_numbers::<3>(input, output, errors, |v| convert(v).map(|a| a.to_vec()))
}

/// The JSON of `frames rotation`.
#[derive(Debug, Clone, Serialize)]
pub struct RotationReport {
    /// The epoch, TDB seconds past J2000.0 TDB.
    pub tdb_seconds_past_j2000: f64,
    /// `M`, row-major: `v_mbf = M · v_icrf`.
    pub icrf_to_mbf: [[f64; 3]; 3],
    /// The rotation model used.
    pub model: String,
    /// Angular velocity of the body-fixed frame relative to ICRF, in body-fixed axes, rad/s.
    pub angular_velocity_mbf_rad_s: [f64; 3],
    /// `dM/dt`, row-major, 1/s.
    pub icrf_to_mbf_rate_per_s: [[f64; 3]; 3],
}

/// `frames rotation`.
pub fn rotation_report(utc: &str, model: &RotationModel) -> Result<RotationReport> {
    let epoch = parse_utc(utc).with_context(|| format!("--utc {utc:?}"))?;
    let att = model.attitude(epoch);
    let rows = |m: &nalgebra::Matrix3<f64>| {
        [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
    };
    Ok(RotationReport {
        tdb_seconds_past_j2000: tdb_seconds_past_j2000(epoch),
        icrf_to_mbf: rows(&att.m_mbf_icrf),
        model: model.name.clone(),
        angular_velocity_mbf_rad_s: att.omega_mbf_rad_s.into(),
        icrf_to_mbf_rate_per_s: rows(&att.m_dot),
    })
}

/// The JSON of `frames sun`.
#[derive(Debug, Clone, Serialize)]
pub struct SunReport {
    /// TDB seconds past J2000.0 TDB.
    pub tdb_seconds_past_j2000: f64,
    /// Areocentric solar longitude, degrees.
    pub ls_deg: f64,
    /// Planetocentric latitude of the subsolar point (on the IAU ellipsoid), degrees.
    pub subsolar_lat_deg: f64,
    /// Planetographic latitude of the subsolar point = the Sun's declination in the body frame, degrees.
    pub subsolar_lat_ographic_deg: f64,
    /// East longitude of the subsolar point, degrees 0–360.
    pub subsolar_lon_deg: f64,
    /// Local mean solar time at the site, hours.
    pub lmst_hours: f64,
    /// Local true solar time at the site, hours.
    pub ltst_hours: f64,
    /// Coordinated Mars Time (mean solar time at the prime meridian), hours.
    pub mtc_hours: f64,
    /// Equation of time, degrees (÷15 for hours).
    pub eot_deg: f64,
    /// Mars Sol Date.
    pub mars_sol_date: f64,
    /// Heliocentric distance of Mars, AU.
    pub heliocentric_distance_au: f64,
    /// Sun azimuth at the site, from north, clockwise, degrees.
    pub azimuth_deg: f64,
    /// Sun elevation above the site's geodetic horizon, degrees.
    pub elevation_deg: f64,
    /// Unit vector from Mars' centre to the sun, body-fixed.
    pub sun_direction_mbf: [f64; 3],
}

/// `frames sun`: the site is at planetocentric `lat_deg`, `lon_east_deg`, and `radius_m` (on the
/// IAU ellipsoid when `None`).
pub fn sun_report(utc: &str, lat_deg: f64, lon_east_deg: f64, radius_m: Option<f64>) -> Result<SunReport> {
    let epoch = parse_utc(utc).with_context(|| format!("--utc {utc:?}"))?;
    let e = Ellipsoid::mars_iau();
    let lat_checked = Planetocentric::from_degrees(lat_deg, lon_east_deg, 0.0).context("--lat/--lon")?;
    let radius = match radius_m {
        Some(r) => r,
        None => e.radius_at_planetocentric_lat(lat_checked.lat_rad),
    };
    let site = Planetocentric::from_degrees(lat_deg, lon_east_deg, radius).context("--radius")?;
    let frame = LocalFrame::at(site.to_xyz()).context("site")?;
    let solar = MarsSolarTime::at(epoch);
    let sun = sun_at(&solar, &frame);
    let lon = site.lon_east_rad.to_degrees();
    Ok(SunReport {
        tdb_seconds_past_j2000: tdb_seconds_past_j2000(epoch),
        ls_deg: solar.ls_deg,
        subsolar_lat_deg: solar.subsolar_planetocentric_lat_deg(),
        subsolar_lat_ographic_deg: solar.declination_deg,
        subsolar_lon_deg: solar.subsolar_lon_east_deg,
        lmst_hours: solar.lmst_hours(lon),
        ltst_hours: solar.ltst_hours(lon),
        mtc_hours: solar.mtc_hours,
        eot_deg: solar.eot_deg,
        mars_sol_date: solar.mars_sol_date,
        heliocentric_distance_au: solar.heliocentric_distance_au,
        azimuth_deg: sun.azimuth_deg,
        elevation_deg: sun.elevation_deg,
        sun_direction_mbf: solar.sun_direction_mbf().into(),
    })
}

/// The origin of `frames local`: body-fixed XYZ or planetocentric lat, lon, radius.
pub fn local_frame(origin_xyz: Option<&str>, origin_ocentric: Option<&str>) -> Result<LocalFrame> {
    let origin = match (origin_xyz, origin_ocentric) {
        (Some(text), None) => {
            let v = parse_triple(text).with_context(|| format!("--origin-xyz {text:?}"))?;
            Vector3::new(v[0], v[1], v[2])
        }
        (None, Some(text)) => {
            let v = parse_triple(text).with_context(|| format!("--origin-ocentric {text:?}"))?;
            Planetocentric::from_degrees(v[0], v[1], v[2])
                .with_context(|| format!("--origin-ocentric {text:?}"))?
                .to_xyz()
        }
        _ => bail!("give exactly one of --origin-xyz X,Y,Z and --origin-ocentric LAT,LON,RADIUS"),
    };
    LocalFrame::at(origin).context("local-frame origin")
}

/// Converts one triple to (or, with `inverse`, from) a local frame.
pub fn local_triple(frame: &LocalFrame, kind: LocalKind, inverse: bool, v: [f64; 3]) -> [f64; 3] {
    let p = Vector3::new(v[0], v[1], v[2]);
    let out = match (kind, inverse) {
        (LocalKind::S, false) => frame.mbf_to_s(&p),
        (LocalKind::Lsc, false) => frame.mbf_to_lsc(&p),
        (LocalKind::S, true) => frame.s_to_mbf(&p),
        (LocalKind::Lsc, true) => frame.lsc_to_mbf(&p),
    };
    [out.x, out.y, out.z]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_lines_are_named_and_good_lines_converted() {
        let input = "0 0 3396190\nfoo bar\n\n# comment\n10,20,3390000\n95 0 1\n1 2\n";
        let mut out = Vec::new();
        let mut err = Vec::new();
        let s = filter_lines(input.as_bytes(), &mut out, &mut err, |v| {
            convert_triple(CoordSystem::Ocentric, CoordSystem::Xyz, v)
        })
        .unwrap();
        assert_eq!(s, FilterSummary { converted: 2, rejected: 3 });
        let out = String::from_utf8(out).unwrap();
        assert_eq!(out.lines().count(), 2);
        assert!(out.starts_with("3396190 0 0"));
        let err = String::from_utf8(err).unwrap();
        assert!(err.contains("line 2:") && err.contains("line 6:") && err.contains("line 7:"), "{err}");
        assert!(err.contains("latitude 95"), "{err}");
    }

    #[test]
    fn unknown_names_are_rejected() {
        assert!("geodetic".parse::<CoordSystem>().is_err());
        assert!("enu".parse::<LocalKind>().is_err());
        assert!(local_frame(None, None).is_err());
        assert!(sun_report("2004-01-04T25:00:00", 0.0, 0.0, None).is_err());
        assert!(sun_report("2004-01-04T04:00:00", 91.0, 0.0, None).is_err());
    }
}
