//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in `mapping`; each variant names the input at fault.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    /// A file could not be read or decoded.
    #[error("{path}: cannot read: {reason}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A file could not be written.
    #[error("{path}: cannot write: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// Two rasters that must have the same size do not.
    #[error("{what}: {width}×{height} where {expected_width}×{expected_height} was expected")]
    SizeMismatch {
        /// Which raster.
        what: &'static str,
        /// Its width, pixels.
        width: usize,
        /// Its height, pixels.
        height: usize,
        /// The width it should have, pixels.
        expected_width: usize,
        /// The height it should have, pixels.
        expected_height: usize,
    },
    /// A raster too small for the operation.
    #[error("{what}: {width}×{height} is smaller than the {min_width}×{min_height} needed")]
    TooSmall {
        /// Which raster.
        what: &'static str,
        /// Its width, pixels.
        width: usize,
        /// Its height, pixels.
        height: usize,
        /// Minimum width, pixels.
        min_width: usize,
        /// Minimum height, pixels.
        min_height: usize,
    },
    /// A parameter outside its valid range.
    #[error("{name} = {value} is out of range ({range})")]
    BadParameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The accepted range, in words.
        range: &'static str,
    },
    /// A sample that is NaN or infinite where a finite one is needed.
    #[error("{what}: non-finite sample at ({i}, {j})")]
    NonFinite {
        /// Which raster.
        what: &'static str,
        /// Sample index.
        i: usize,
        /// Line index.
        j: usize,
    },
    /// The two cameras of a pair are not rectified: corresponding points do not share a line.
    #[error("pair {pair}: not rectified (a point {range_m} m ahead lands {line_offset_px} px apart in line)")]
    NotRectified {
        /// Which pair.
        pair: String,
        /// The test range, metres.
        range_m: f64,
        /// The line offset found, pixels.
        line_offset_px: f64,
    },
    /// The two images of a pair see nothing in common.
    #[error("pair {pair}: no overlap ({reason})")]
    NoOverlap {
        /// Which pair.
        pair: String,
        /// Why.
        reason: &'static str,
    },
    /// An image of a pair is missing.
    #[error("pair {pair}: the {eye} image is missing")]
    ImageMissing {
        /// Which pair.
        pair: String,
        /// `left` or `right`.
        eye: &'static str,
    },
    /// Too few points or matches for a product.
    #[error("{what}: {found} found, at least {needed} needed")]
    TooFew {
        /// What was counted.
        what: &'static str,
        /// How many were found.
        found: usize,
        /// How many are needed.
        needed: usize,
    },
    /// A GeoTIFF without the georeference tags this crate writes.
    #[error("{path}: no georeference ({missing})")]
    NoGeoreference {
        /// The file.
        path: PathBuf,
        /// The missing tag.
        missing: &'static str,
    },
    /// A registration that found no reliable match.
    #[error("{what}")]
    NoMatch {
        /// What was not found, and why.
        what: String,
    },
    /// A camera-model failure.
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
}

/// The crate's result type.
pub type Result<T, E = MappingError> = std::result::Result<T, E>;
