//! The `mapping` section of `report.json`, ready for the pipeline to fill.

use serde::{Deserialize, Serialize};

use crate::dtm::{DtmScore, RangeBand};

/// The mapping products of a run scored against truth (the `mapping` section of `report.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MappingReport {
    /// Sites mapped.
    pub sites: usize,
    /// DTM RMSE against the truth terrain over every cell with data, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtm_rmse_m: Option<f64>,
    /// DTM RMSE by range band from the rover (0–5, 5–15, 15–40, > 40 m).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dtm_rmse_by_range: Vec<RangeBand>,
    /// Share of the cells within the DTM's reach that have a height.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtm_coverage: Option<f64>,
    /// Offset of the orthophoto against truth, metres: the median plan-view shift of the rocks
    /// registered against the true orthoimage.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ortho_offset_m: Option<f64>,
    /// Rocks registered for [`Self::ortho_offset_m`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ortho_rocks: Option<usize>,
    /// Discrepancy across the seams of the panoramic mosaics, pixels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mosaic_seam_px: Option<f64>,
    /// Brightness step across the mosaics' seams after each view's gain: the RMS over the seams
    /// of the ratio of the two views' mean values over their overlap, less 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mosaic_brightness_step: Option<f64>,
    /// The same before the gains (what the images' own exposures left).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mosaic_brightness_step_raw: Option<f64>,
    /// Time to build the DTMs, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtm_build_s: Option<f64>,
}

impl MappingReport {
    /// The DTM figures of a score.
    pub fn with_dtm_score(mut self, score: &DtmScore) -> Self {
        self.dtm_rmse_m = Some(score.rmse_m);
        self.dtm_rmse_by_range = score.bands.clone();
        self.dtm_coverage = Some(score.coverage);
        self
    }
}
