//! `roverloc disparity LEFT RIGHT --max-disparity N --out DISP.tif`: the dense matcher of
//! `mapping` on a rectified pair, writing the left view's disparity as a 32-bit float TIFF (NaN,
//! GDAL nodata `nan`, where no reliable match was found).

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use mapping::disparity::{DenseConfig, dense_disparity};
use mapping::lsm::LsmConfig;
use serde::Serialize;

/// The one-line summary `--json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct DisparitySummary {
    /// The left image.
    pub left: String,
    /// The right image.
    pub right: String,
    /// The output TIFF.
    pub out: String,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Disparities searched (`0 .. max_disparity`).
    pub max_disparity: usize,
    /// Share of pixels with a disparity.
    pub density: f64,
    /// Pixels refined by least-squares matching.
    pub lsm_refined_px: usize,
    /// Matching time (SGM + LSM, images in memory), seconds.
    pub match_s: f64,
    /// SGM time, seconds.
    pub sgm_s: f64,
    /// LSM time, seconds.
    pub lsm_s: f64,
    /// Whole command (reading, matching, writing), seconds.
    pub total_s: f64,
}

/// Matches `left` against `right` and writes the disparity to `out`.
pub fn run(left: &Path, right: &Path, max_disparity: usize, out: &Path, lsm: bool) -> Result<DisparitySummary> {
    let t0 = Instant::now();
    let l = mapping::raster::read_gray(left)?;
    let r = mapping::raster::read_gray(right)?;
    let mut config = DenseConfig { lsm: lsm.then(LsmConfig::default), ..DenseConfig::default() };
    config.sgm.num_disparities = max_disparity;
    let (map, stats) = dense_disparity(&l, &r, &config)
        .with_context(|| format!("matching {} with {}", left.display(), right.display()))?;
    mapping::writers::write_tiff_f32(out, map.width, map.height, &map.data)?;
    Ok(DisparitySummary {
        left: left.display().to_string(),
        right: right.display().to_string(),
        out: out.display().to_string(),
        width: map.width,
        height: map.height,
        max_disparity,
        density: stats.density,
        lsm_refined_px: stats.lsm_refined_px,
        match_s: stats.sgm_s + stats.lsm_s,
        sgm_s: stats.sgm_s,
        lsm_s: stats.lsm_s,
        total_s: t0.elapsed().as_secs_f64(),
    })
}
