//! Published reference values, with their sources, and a check of this crate against them.
//!
//! The same table drives the crate's tests and `cargo xtask validate`, so that the validation a
//! user runs is the one the tests enforce. Every expected value here was taken from the cited
//! publication, not computed by this crate.

use serde::Serialize;

use crate::rotation::RotationModel;
use crate::solar::MarsSolarTime;
use crate::time::{parse_utc, tdb_seconds_past_j2000, tt_days_past_j2000};

/// One published value and how close this crate comes to it.
#[derive(Debug, Clone, Serialize)]
pub struct ReferenceCheck {
    /// What is checked.
    pub name: String,
    /// Where the expected value is published.
    pub source: &'static str,
    /// The published value.
    pub expected: f64,
    /// This crate's value.
    pub computed: f64,
    /// |computed − expected| allowed (the published rounding, unless stated).
    pub tolerance: f64,
    /// Units of the three numbers.
    pub unit: &'static str,
}

impl ReferenceCheck {
    /// |computed − expected|.
    pub fn error(&self) -> f64 {
        (self.computed - self.expected).abs()
    }

    /// Whether the error is within tolerance.
    pub fn passed(&self) -> bool {
        self.error() <= self.tolerance
    }
}

/// Mars24 worked example A (NASA GISS, "Mars24 Sunclock — Algorithm and Worked Examples",
/// https://www.giss.nasa.gov/tools/mars24/help/algorithm.html, §III.A): 2000-01-06T00:00:00 UTC at
/// the prime meridian. Values are printed there to 5 decimals.
pub const MARS24_EXAMPLE_A: &str = "Mars24 Algorithm and Worked Examples, example A (2000-01-06T00:00:00 UTC)";
/// Mars24 worked example B (same page, §III.B): 2004-01-03T13:46:31 UTC, the Spirit landing, at
/// 184.702° W (175.298° E).
pub const MARS24_EXAMPLE_B: &str =
    "Mars24 Algorithm and Worked Examples, example B (2004-01-03T13:46:31 UTC, 184.702°W)";

/// Every reference check of the crate.
pub fn reference_checks() -> Vec<ReferenceCheck> {
    let mut out = Vec::new();
    let mut push =
        |name: &str, source: &'static str, expected: f64, computed: f64, tolerance: f64, unit: &'static str| {
            out.push(ReferenceCheck { name: name.to_string(), source, expected, computed, tolerance, unit });
        };
    // Each Mars24 value is printed to 5 decimals; allow 1.5 units of the last place.
    let tol5 = 1.5e-5;
    // (label, UTC, west longitude, [Δt, M, αFMS, PBS, ν−M, Ls, EOT, MTC, LMST, LTST])
    let examples: [(&str, &str, f64, [f64; 10], &'static str); 2] = [
        (
            "A",
            "2000-01-06T00:00:00Z",
            0.0,
            [4.50074, 21.74558, 272.74566, 0.00142, 4.44193, 277.18758, -5.18774, 23.99425, 23.99425, 23.64840],
            MARS24_EXAMPLE_A,
        ),
        (
            "B",
            "2004-01-03T13:46:31Z",
            184.702,
            [1463.07471, 66.06858, 317.09457, 0.01614, 10.22959, 327.32416, -12.77553, 13.16537, 0.85190, 0.00020],
            MARS24_EXAMPLE_B,
        ),
    ];
    for (label, utc, lon_west, v, source) in examples {
        let Ok(epoch) = parse_utc(utc) else { continue };
        let s = MarsSolarTime::mars24(epoch);
        let lon_east = 360.0 - lon_west;
        let names = [
            "ΔtJ2000 (A-6)",
            "M (B-1)",
            "αFMS (B-2)",
            "PBS (B-3)",
            "ν−M (B-4)",
            "Ls (B-5)",
            "EOT (C-1)",
            "MTC (C-2)",
            "LMST (C-3)",
            "LTST (C-4)",
        ];
        let units = ["day", "deg", "deg", "deg", "deg", "deg", "deg", "h", "h", "h"];
        let computed = [
            tt_days_past_j2000(epoch),
            s.mean_anomaly_deg,
            s.alpha_fms_deg,
            s.perturbers_deg,
            s.equation_of_center_deg,
            s.ls_deg,
            s.eot_deg,
            s.mtc_hours,
            s.lmst_hours(lon_east),
            s.ltst_hours(lon_east),
        ];
        for k in 0..10 {
            push(&format!("Mars24 {label}: {}", names[k]), source, v[k], computed[k], tol5, units[k]);
        }
    }
    // TDB: hifitime's value quoted in the project's dependency notes, which agrees with the
    // IERS/SOFA TT−UTC = 64.184 s in 2004 plus TDB−TT ≈ 0.000003 s at that date.
    if let Ok(e) = parse_utc("2004-01-04T04:35:00Z") {
        push(
            "TDB seconds past J2000 at 2004-01-04T04:35:00 UTC",
            "TT−UTC = 32.184 s + 32 leap seconds (IERS Bulletin C); TDB−TT from Fairhead & Bretagnon 1990",
            126_462_964.184_003,
            tdb_seconds_past_j2000(e),
            1e-5,
            "s",
        );
    }
    // The IAU 2015 pole at J2000 (Archinal et al. 2018, Table 2 evaluated at T = 0).
    let j2000 = crate::time::j2000_tdb();
    let o = RotationModel::iau2015().orientation(j2000);
    let archinal = "Archinal et al. 2018 (IAU WGCCRE 2015), Mars pole at J2000 with periodic terms";
    push("IAU 2015 pole right ascension at J2000", archinal, 317.680_86, o.pole_ra_rad.to_degrees(), 1e-5, "deg");
    push("IAU 2015 pole declination at J2000", archinal, 52.886_43, o.pole_dec_rad.to_degrees(), 1e-5, "deg");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_published_value_is_reproduced() {
        let checks = reference_checks();
        assert_eq!(checks.len(), 23);
        for c in &checks {
            assert!(
                c.passed(),
                "{}: expected {} {}, computed {} (error {:.2e}, tolerance {:.1e}) — {}",
                c.name,
                c.expected,
                c.unit,
                c.computed,
                c.error(),
                c.tolerance,
                c.source
            );
        }
    }
}
