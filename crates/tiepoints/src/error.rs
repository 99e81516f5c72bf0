//! The one error type of the crate.

use thiserror::Error;

/// What went wrong in `tiepoints`.
#[derive(Debug, Error)]
pub enum TiepointError {
    /// An image too small for the operator or the template.
    #[error("image {what} is {width}×{height} px, needs at least {needed}×{needed}")]
    ImageTooSmall {
        /// Which image.
        what: &'static str,
        /// Width, pixels.
        width: usize,
        /// Height, pixels.
        height: usize,
        /// The smallest side accepted, pixels.
        needed: usize,
    },
    /// A configuration value outside its range.
    #[error("configuration {name} = {value} is invalid: expected {expected}")]
    InvalidConfig {
        /// Field name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// An index of an image that is not in the list.
    #[error("pair refers to image {index}, but only {count} images were given")]
    UnknownImage {
        /// The index given.
        index: usize,
        /// Number of images.
        count: usize,
    },
    /// A pose or model with non-finite entries.
    #[error("image {image}: {what} is not finite")]
    NonFinite {
        /// Image id.
        image: String,
        /// What is not finite.
        what: &'static str,
    },
    /// A camera-model operation failed on a geometry that cannot be recovered.
    #[error("camera model of image {image}: {source}")]
    Camera {
        /// Image id.
        image: String,
        /// The cause.
        source: camera::CameraError,
    },
}

/// Result with [`TiepointError`].
pub type Result<T> = std::result::Result<T, TiepointError>;
