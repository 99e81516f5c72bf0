//! Radio tracking: what a navigation team has after a few sols of tracking — the observables
//! (two-way X-band Doppler and range to Deep Space Network stations, two-way UHF Doppler to an
//! orbiter), the station coordinates, and the ephemerides of Earth, Mars and the orbiter as tables
//! of states (like an SPK). Never the simulator's truth, which goes to `truth/radio.ron`.
//!
//! The observables are defined once here (and in `docs/dataset.md`) so that a simulator and an
//! estimator agree on their meaning:
//!
//! - **Two-way Doppler** of a count ending at reception time `t` (TDB) with count time `T`:
//!   `doppler_hz = M·f_up·(τ(t) − τ(t − T)) / T`, where `τ(t)` is the round-trip light time of the
//!   signal received at `t`, `f_up` the (constant) transmitted frequency and `M` the transponder's
//!   turnaround ratio. Positive when the distance grows.
//! - **Two-way range** at reception time `t`: `range_m = c·τ(t)/2`.
//!
//! Earth stations are in an Earth-fixed frame whose axes are rotated from ICRF about ICRF +Z by the
//! Earth rotation angle (IERS 2003) of UT1, with UT1 = UTC + `ut1_minus_utc_s`: precession,
//! nutation and polar motion are outside this format's model (`docs/dataset.md`).

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};

/// Speed of light, m/s.
pub const C_M_S: f64 = 299_792_458.0;

/// The manifest's `radio` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadioTracking {
    /// The tracking observables (CSV, [`TRACKING_HEADER`]).
    pub tracking: String,
    /// Heliocentric ICRF states of Earth (CSV, [`EPHEMERIS_HEADER`]).
    pub earth_ephemeris: String,
    /// Heliocentric ICRF states of Mars (CSV, [`EPHEMERIS_HEADER`]).
    pub mars_ephemeris: String,
    /// 1-σ of the Earth–Mars distance the ephemeris leaves, metres (nearly constant over sols).
    pub ephemeris_range_sigma_m: f64,
    /// UT1 − UTC, seconds (for the Earth rotation angle).
    pub ut1_minus_utc_s: f64,
    /// The Earth stations.
    pub stations: Vec<StationRecord>,
    /// The orbiters.
    pub orbiters: Vec<OrbiterRecord>,
    /// The links' frequencies.
    pub links: Vec<LinkRecord>,
    /// The stated uncertainty of the Mars rotation model (`landing_site.rotation_model`).
    pub rotation_uncertainty: RotationUncertainty,
    /// The tracking passes.
    pub passes: Vec<PassRecord>,
}

/// An Earth station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationRecord {
    /// Id (`"DSS-14"`).
    pub id: String,
    /// Earth-fixed position, metres.
    pub position_m: [f64; 3],
    /// Lowest elevation it tracks at, degrees.
    pub min_elevation_deg: f64,
}

/// An orbiter whose states are tabulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrbiterRecord {
    /// Id (`"odyssey"`).
    pub id: String,
    /// Mars-centred ICRF states (CSV, [`EPHEMERIS_HEADER`]).
    pub ephemeris: String,
    /// 1-σ of the tabulated positions (3-D), metres.
    pub ephemeris_sigma_m: f64,
}

/// The kind of an observable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LinkKind {
    /// Two-way X-band Doppler, Earth station ↔ lander.
    XbandDoppler,
    /// Two-way X-band range, Earth station ↔ lander.
    XbandRange,
    /// Two-way UHF Doppler, orbiter ↔ lander.
    UhfDoppler,
}

impl LinkKind {
    /// The name used in the CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Self::XbandDoppler => "xband_doppler",
            Self::XbandRange => "xband_range",
            Self::UhfDoppler => "uhf_doppler",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Self::XbandDoppler, Self::XbandRange, Self::UhfDoppler].into_iter().find(|k| k.name() == s)
    }
}

/// The frequencies of a band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkRecord {
    /// `"xband"` or `"uhf"`.
    pub band: String,
    /// Transmitted (up/forward) frequency, Hz.
    pub uplink_hz: f64,
    /// Transponder turnaround ratio, numerator and denominator (880/749 for X-band).
    pub turnaround: [f64; 2],
}

impl LinkRecord {
    /// `M·f_up`: the frequency of the returned carrier, Hz.
    pub fn downlink_hz(&self) -> f64 {
        self.uplink_hz * self.turnaround[0] / self.turnaround[1]
    }
}

/// The published 1-σ of the rotation model's angles (see `mars_frames::rotation`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotationUncertainty {
    /// Right ascension of the pole, degrees.
    pub pole_ra_deg: f64,
    /// Declination of the pole, degrees.
    pub pole_dec_deg: f64,
    /// Prime meridian at J2000, degrees.
    pub prime_meridian_deg: f64,
    /// Rotation rate, degrees per day.
    pub rate_deg_per_day: f64,
}

/// A tracking pass: one link, one station or orbiter, one stretch of time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PassRecord {
    /// Pass id (unique), referred to by the tracking records.
    pub id: u32,
    /// Sol of the mission.
    pub sol: u32,
    /// `"xband"` or `"uhf"`.
    pub band: String,
    /// The Earth station or orbiter id.
    pub station: String,
    /// First and last reception time, TDB seconds past J2000.
    pub start_tdb_s: f64,
    /// Last reception time.
    pub end_tdb_s: f64,
}

/// One observable.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingRecord {
    /// Reception time at the station or orbiter (end of the count), TDB seconds past J2000.
    pub tdb_s: f64,
    /// Pass id.
    pub pass: u32,
    /// Kind.
    pub kind: LinkKind,
    /// Count time (Doppler), seconds; 0 for range.
    pub count_s: f64,
    /// Doppler in Hz or range in metres (definitions in the module docs).
    pub value: f64,
    /// Its stated 1-σ noise, same unit.
    pub sigma: f64,
}

/// A tabulated state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateRecord {
    /// TDB seconds past J2000.
    pub tdb_s: f64,
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Velocity, m/s.
    pub velocity_m_s: [f64; 3],
}

/// The simulator's radio truth (`truth/radio.ron`), for scoring only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RadioTruth {
    /// The true body-fixed position of the rover's antenna during each pass: (pass id, metres).
    pub antenna_mbf_m: Vec<(u32, [f64; 3])>,
    /// True rotation minus the model: pole RA, pole Dec, prime meridian at J2000 (deg), rate (deg/day).
    pub rotation_error: [f64; 4],
    /// True error of the tabulated Mars position (tabulated − true) at the first pass, metres.
    pub mars_ephemeris_error_m: [f64; 3],
}

/// Header of the tracking file.
pub const TRACKING_HEADER: &str = "tdb_s,pass,kind,count_s,value,sigma";
/// Header of an ephemeris file.
pub const EPHEMERIS_HEADER: &str = "tdb_s,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s";

/// The tracking file's text.
pub fn tracking_to_csv(records: &[TrackingRecord]) -> String {
    let mut out = format!("{TRACKING_HEADER}\n");
    for r in records {
        out.push_str(&format!("{},{},{},{},{},{}\n", r.tdb_s, r.pass, r.kind.name(), r.count_s, r.value, r.sigma));
    }
    out
}

/// An ephemeris file's text.
pub fn ephemeris_to_csv(states: &[StateRecord]) -> String {
    let mut out = format!("{EPHEMERIS_HEADER}\n");
    for s in states {
        let [x, y, z] = s.position_m;
        let [a, b, c] = s.velocity_m_s;
        out.push_str(&format!("{},{x},{y},{z},{a},{b},{c}\n", s.tdb_s));
    }
    out
}

fn rows<'a>(text: &'a str, file: &str, header: &str) -> Result<Vec<(usize, Vec<&'a str>)>> {
    // The same header, width and line-number checks as every other telemetry CSV.
    crate::telemetry::table(text, file, header).map(|t| t.rows)
}

fn number(file: &str, line: usize, header: &str, fields: &[&str], k: usize) -> Result<f64> {
    let name = header.split(',').nth(k).unwrap_or("?");
    let v: f64 = fields[k].parse().map_err(|_| DatasetError::Csv {
        file: file.into(),
        line,
        message: format!("{name} = {:?} is not a number", fields[k]),
    })?;
    if !v.is_finite() {
        return Err(DatasetError::Csv { file: file.into(), line, message: format!("{name} is not finite") });
    }
    Ok(v)
}

/// Reads the tracking file's text (`file` names it in errors). Times must not decrease.
pub fn tracking_from_csv(text: &str, file: &str) -> Result<Vec<TrackingRecord>> {
    let h = TRACKING_HEADER;
    let mut out = Vec::new();
    let mut previous: Option<f64> = None;
    for (line, f) in rows(text, file, h)? {
        let tdb_s = number(file, line, h, &f, 0)?;
        if let Some(p) = previous
            && tdb_s < p
        {
            return Err(DatasetError::TimeNotIncreasing {
                file: file.into(),
                record: format!("line {line}"),
                time_s: tdb_s,
                previous_s: p,
            });
        }
        previous = Some(tdb_s);
        let pass: u32 = f[1].parse().map_err(|_| DatasetError::Csv {
            file: file.into(),
            line,
            message: format!("pass = {:?} is not a pass id", f[1]),
        })?;
        let kind = LinkKind::parse(f[2]).ok_or_else(|| DatasetError::Csv {
            file: file.into(),
            line,
            message: format!("kind = {:?} is not xband_doppler, xband_range or uhf_doppler", f[2]),
        })?;
        let count_s = number(file, line, h, &f, 3)?;
        let value = number(file, line, h, &f, 4)?;
        let sigma = number(file, line, h, &f, 5)?;
        if sigma <= 0.0 {
            return Err(DatasetError::Csv {
                file: file.into(),
                line,
                message: format!("sigma = {sigma} is not positive"),
            });
        }
        if kind != LinkKind::XbandRange && count_s <= 0.0 {
            return Err(DatasetError::Csv {
                file: file.into(),
                line,
                message: format!("count_s = {count_s} is not positive for Doppler"),
            });
        }
        out.push(TrackingRecord { tdb_s, pass, kind, count_s, value, sigma });
    }
    Ok(out)
}

/// Reads an ephemeris file's text; times strictly increase.
pub fn ephemeris_from_csv(text: &str, file: &str) -> Result<Vec<StateRecord>> {
    let h = EPHEMERIS_HEADER;
    let mut out: Vec<StateRecord> = Vec::new();
    for (line, f) in rows(text, file, h)? {
        let v: Vec<f64> = (0..7).map(|k| number(file, line, h, &f, k)).collect::<Result<_>>()?;
        if let Some(p) = out.last()
            && v[0] <= p.tdb_s
        {
            return Err(DatasetError::TimeNotIncreasing {
                file: file.into(),
                record: format!("line {line}"),
                time_s: v[0],
                previous_s: p.tdb_s,
            });
        }
        out.push(StateRecord { tdb_s: v[0], position_m: [v[1], v[2], v[3]], velocity_m_s: [v[4], v[5], v[6]] });
    }
    Ok(out)
}

/// The loaded radio data of a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct RadioData {
    /// The manifest section.
    pub section: RadioTracking,
    /// The observables.
    pub tracking: Vec<TrackingRecord>,
    /// Earth, heliocentric.
    pub earth: Vec<StateRecord>,
    /// Mars, heliocentric.
    pub mars: Vec<StateRecord>,
    /// One table per orbiter of `section.orbiters`, Mars-centred.
    pub orbiters: Vec<Vec<StateRecord>>,
}

/// Checks the manifest section against itself (files are read by [`load_radio`]).
pub fn validate_section(file: &str, r: &RadioTracking) -> Result<()> {
    let bad = |record: String, field: &str, value: f64, expected: &'static str| DatasetError::BadNumber {
        file: file.into(),
        record,
        field: field.into(),
        value,
        expected,
    };
    let positive = |record: String, field: &str, value: f64| {
        if value.is_finite() && value > 0.0 { Ok(()) } else { Err(bad(record, field, value, "a positive number")) }
    };
    positive("radio".into(), "ephemeris_range_sigma_m", r.ephemeris_range_sigma_m)?;
    if !r.ut1_minus_utc_s.is_finite() {
        return Err(bad("radio".into(), "ut1_minus_utc_s", r.ut1_minus_utc_s, "a finite number"));
    }
    let u = r.rotation_uncertainty;
    for (name, v) in [
        ("pole_ra_deg", u.pole_ra_deg),
        ("pole_dec_deg", u.pole_dec_deg),
        ("prime_meridian_deg", u.prime_meridian_deg),
        ("rate_deg_per_day", u.rate_deg_per_day),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad("radio.rotation_uncertainty".into(), name, v, "a non-negative number"));
        }
    }
    for s in &r.stations {
        for (k, v) in s.position_m.iter().enumerate() {
            if !v.is_finite() {
                return Err(bad(format!("station {:?}", s.id), &format!("position_m[{k}]"), *v, "a finite number"));
            }
        }
    }
    for o in &r.orbiters {
        positive(format!("orbiter {:?}", o.id), "ephemeris_sigma_m", o.ephemeris_sigma_m)?;
    }
    for l in &r.links {
        positive(format!("link {:?}", l.band), "uplink_hz", l.uplink_hz)?;
        positive(format!("link {:?}", l.band), "turnaround[0]", l.turnaround[0])?;
        positive(format!("link {:?}", l.band), "turnaround[1]", l.turnaround[1])?;
    }
    let mut seen = std::collections::HashSet::new();
    for p in &r.passes {
        let record = format!("radio pass {}", p.id);
        if !seen.insert(p.id) {
            return Err(DatasetError::DuplicateId { file: file.into(), kind: "radio pass", id: p.id.to_string() });
        }
        let known = match p.band.as_str() {
            "xband" => r.stations.iter().any(|s| s.id == p.station),
            "uhf" => r.orbiters.iter().any(|o| o.id == p.station),
            _ => {
                return Err(DatasetError::Invalid {
                    file: file.into(),
                    record,
                    message: format!("band {:?} is not \"xband\" or \"uhf\"", p.band),
                });
            }
        };
        if !known {
            return Err(DatasetError::UnknownId {
                file: file.into(),
                record,
                kind: "station or orbiter",
                id: p.station.clone(),
            });
        }
        if !r.links.iter().any(|l| l.band == p.band) {
            return Err(DatasetError::UnknownId { file: file.into(), record, kind: "link band", id: p.band.clone() });
        }
        if !(p.start_tdb_s.is_finite() && p.end_tdb_s.is_finite() && p.start_tdb_s <= p.end_tdb_s) {
            return Err(bad(record, "end_tdb_s", p.end_tdb_s, "finite and not before start_tdb_s"));
        }
    }
    Ok(())
}

/// Reads the radio files of a dataset rooted at `root`, and checks that every record's pass exists
/// and has the record's band.
pub fn load_radio(root: &std::path::Path, section: &RadioTracking) -> Result<RadioData> {
    let read = |rel: &str| crate::telemetry::read_text(&root.join(rel));
    let tracking = tracking_from_csv(&read(&section.tracking)?, &section.tracking)?;
    for (i, t) in tracking.iter().enumerate() {
        let Some(p) = section.passes.iter().find(|p| p.id == t.pass) else {
            return Err(DatasetError::Csv {
                file: section.tracking.clone(),
                line: i + 2,
                message: format!("pass {} is not in the manifest's radio.passes", t.pass),
            });
        };
        let band = if t.kind == LinkKind::UhfDoppler { "uhf" } else { "xband" };
        if p.band != band {
            return Err(DatasetError::Csv {
                file: section.tracking.clone(),
                line: i + 2,
                message: format!("kind {} in pass {} whose band is {:?}", t.kind.name(), p.id, p.band),
            });
        }
    }
    let earth = ephemeris_from_csv(&read(&section.earth_ephemeris)?, &section.earth_ephemeris)?;
    let mars = ephemeris_from_csv(&read(&section.mars_ephemeris)?, &section.mars_ephemeris)?;
    let orbiters = section
        .orbiters
        .iter()
        .map(|o| ephemeris_from_csv(&read(&o.ephemeris)?, &o.ephemeris))
        .collect::<Result<_>>()?;
    Ok(RadioData { section: section.clone(), tracking, earth, mars, orbiters })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn csv_round_trips_and_errors_name_line_and_field() {
        let t = vec![
            TrackingRecord {
                tdb_s: 1.0e8,
                pass: 0,
                kind: LinkKind::XbandDoppler,
                count_s: 60.0,
                value: -1234.5678,
                sigma: 0.0056,
            },
            TrackingRecord {
                tdb_s: 1.0e8 + 60.0,
                pass: 0,
                kind: LinkKind::XbandRange,
                count_s: 0.0,
                value: 1.5e11,
                sigma: 1.0,
            },
        ];
        assert_eq!(tracking_from_csv(&tracking_to_csv(&t), "radio/tracking.csv").unwrap(), t);
        let s = vec![StateRecord { tdb_s: 5.0, position_m: [1.0, 2.0, 1.0 / 3.0], velocity_m_s: [0.1, 0.2, 0.3] }];
        assert_eq!(ephemeris_from_csv(&ephemeris_to_csv(&s), "e.csv").unwrap(), s);
        let text = format!("{TRACKING_HEADER}\n1,0,xband_doppler,60,1,0.1\n2,0,xband_doppler,60,NaN,0.1\n");
        let e = tracking_from_csv(&text, "radio/tracking.csv").unwrap_err().to_string();
        assert!(e.contains("radio/tracking.csv") && e.contains("line 3") && e.contains("value"), "{e}");
        let text = format!("{TRACKING_HEADER}\n1,0,sband,60,1,0.1\n");
        let e = tracking_from_csv(&text, "t.csv").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("kind"), "{e}");
        let text = format!("{EPHEMERIS_HEADER}\n2,0,0,0,0,0,0\n1,0,0,0,0,0,0\n");
        assert!(matches!(ephemeris_from_csv(&text, "e.csv").unwrap_err(), DatasetError::TimeNotIncreasing { .. }));
        let text = format!("{EPHEMERIS_HEADER}\n2,0,0,0,0,0\n");
        let e = ephemeris_from_csv(&text, "radio/mars.csv").unwrap_err().to_string();
        assert!(e.contains("radio/mars.csv") && e.contains("6 fields"), "{e}");
    }

    #[test]
    fn a_record_of_an_unknown_pass_is_named_with_its_line() {
        let dir = std::env::temp_dir().join(format!("dataset-radio-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("radio")).unwrap();
        let rec = |pass| TrackingRecord {
            tdb_s: 1.0,
            pass,
            kind: LinkKind::XbandDoppler,
            count_s: 60.0,
            value: 1.0,
            sigma: 0.1,
        };
        std::fs::write(dir.join("radio/t.csv"), tracking_to_csv(&[rec(0), rec(7)])).unwrap();
        let eph = ephemeris_to_csv(&[StateRecord { tdb_s: 0.0, position_m: [0.0; 3], velocity_m_s: [0.0; 3] }]);
        std::fs::write(dir.join("radio/e.csv"), &eph).unwrap();
        let section = RadioTracking {
            tracking: "radio/t.csv".into(),
            earth_ephemeris: "radio/e.csv".into(),
            mars_ephemeris: "radio/e.csv".into(),
            ephemeris_range_sigma_m: 15.0,
            ut1_minus_utc_s: 0.0,
            stations: vec![StationRecord { id: "DSS-14".into(), position_m: [1.0, 2.0, 3.0], min_elevation_deg: 15.0 }],
            orbiters: vec![],
            links: vec![LinkRecord { band: "xband".into(), uplink_hz: 7.2e9, turnaround: [880.0, 749.0] }],
            rotation_uncertainty: RotationUncertainty {
                pole_ra_deg: 0.0,
                pole_dec_deg: 0.0,
                prime_meridian_deg: 0.0,
                rate_deg_per_day: 0.0,
            },
            passes: vec![PassRecord {
                id: 0,
                sol: 1,
                band: "xband".into(),
                station: "DSS-14".into(),
                start_tdb_s: 0.0,
                end_tdb_s: 2.0,
            }],
        };
        validate_section("dataset.ron", &section).unwrap();
        let e = load_radio(&dir, &section).unwrap_err().to_string();
        assert!(e.contains("radio/t.csv") && e.contains("line 3") && e.contains("pass 7"), "{e}");
        let mut bad = section.clone();
        bad.passes[0].station = "DSS-99".into();
        let e = validate_section("dataset.ron", &bad).unwrap_err().to_string();
        assert!(e.contains("DSS-99"), "{e}");
        std::fs::remove_dir_all(dir).unwrap();
    }
}
