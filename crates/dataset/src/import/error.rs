//! The error of the importer: every variant names the file and, where there is one, the keyword.

use std::path::PathBuf;

use thiserror::Error;

/// What can be wrong with a product being imported.
#[derive(Debug, Error)]
pub enum ImportError {
    /// A file that cannot be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A label that does not parse.
    #[error("{file}, line {line}: {message}")]
    Syntax {
        /// The label.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A keyword (or group) that is needed and absent.
    #[error("{file}: {keyword} is missing")]
    Missing {
        /// The label or JSON file.
        file: String,
        /// The keyword, with its group (`GEOMETRIC_CAMERA_MODEL.MODEL_COMPONENT_3`).
        keyword: String,
    },
    /// A keyword whose value cannot be used.
    #[error("{file}: {keyword}: {message}")]
    BadValue {
        /// The label or JSON file.
        file: String,
        /// The keyword.
        keyword: String,
        /// What is wrong.
        message: String,
    },
    /// A camera model the camera crate rejects.
    #[error("{file}: {keyword}: {source}")]
    Camera {
        /// The label or JSON file.
        file: String,
        /// The keyword (the model group).
        keyword: String,
        /// Why.
        source: Box<camera::CameraError>,
    },
    /// A Mars 2020 model whose own numbers (scales, principal point) fit neither the
    /// full-resolution sensor grid nor the delivered image's grid, or fit both (see
    /// [`crate::import::ModelGrid`]): reported, not guessed.
    #[error("{file}: camera_model_component_list: {reason}")]
    ModelGridUnknown {
        /// The JSON file.
        file: String,
        /// The numbers and what they fit.
        reason: String,
    },
    /// The dataset could not be written or does not validate.
    #[error(transparent)]
    Dataset(Box<crate::DatasetError>),
    /// No product could be imported.
    #[error("no product could be imported: {}", .failures.join("; "))]
    NothingImported {
        /// Why each file failed (each message names its file).
        failures: Vec<String>,
    },
}

impl From<crate::DatasetError> for ImportError {
    fn from(e: crate::DatasetError) -> Self {
        Self::Dataset(Box::new(e))
    }
}

impl ImportError {
    pub(crate) fn missing(file: &str, keyword: impl Into<String>) -> Self {
        Self::Missing { file: file.to_owned(), keyword: keyword.into() }
    }

    pub(crate) fn bad(file: &str, keyword: impl Into<String>, message: impl Into<String>) -> Self {
        Self::BadValue { file: file.to_owned(), keyword: keyword.into(), message: message.into() }
    }
}
