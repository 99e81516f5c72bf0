//! `roverloc radio DATASET [--json]`: the fixes from a dataset's tracking (and landmarks), for
//! someone who has only the tracking data — no truth is read.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use dataset::Dataset;

use crate::stages::radio::{RadioReport, describe, fixes};

/// The fixes of the dataset at `dir`.
pub fn radio_fixes(dir: &Path) -> Result<(RadioReport, String)> {
    let ds = Dataset::load(dir).with_context(|| format!("loading dataset {}", dir.display()))?;
    Ok((fixes(&ds), describe(ds.radio.as_ref())))
}

/// The fixes as text: one line per fix.
pub fn radio_text(report: &RadioReport, what: &str) -> String {
    let mut out = format!("{what}\n");
    let _ = writeln!(
        out,
        "{:<20} {:>4} {:>12} {:>12} {:>12} {:>9} {:>9} {:>9} {:>9}",
        "method", "sol", "lat_deg", "lon_east_deg", "radius_m", "sigma_m", "sig_n_m", "sig_e_m", "sig_u_m"
    );
    for f in &report.fixes {
        let _ = writeln!(
            out,
            "{:<20} {:>4} {:>12.6} {:>12.6} {:>12.1} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            f.method,
            f.sol,
            f.lat_deg,
            f.lon_east_deg,
            f.radius_m,
            f.sigma_m,
            f.sigma_neu_m[0],
            f.sigma_neu_m[1],
            f.sigma_neu_m[2]
        );
    }
    for e in &report.failures {
        let _ = writeln!(out, "not computed: {e}");
    }
    out
}
