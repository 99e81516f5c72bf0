//! The error type of the `bundle` crate.

/// Everything that can go wrong in reading a BAL file, setting up or solving an adjustment.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// A file could not be opened or read.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        error: std::io::Error,
    },
    /// A BAL file is malformed at a line.
    #[error("{path}:{line}: {what}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        what: String,
    },
    /// An observation refers to a camera or point that does not exist.
    #[error("observation {observation}: {what} index {index} out of range (have {count})")]
    BadIndex {
        /// The observation's index.
        observation: usize,
        /// "camera", "point" or "sensor".
        what: &'static str,
        /// The index given.
        index: usize,
        /// How many exist.
        count: usize,
    },
    /// A value that must be finite (or positive) is not.
    #[error("{what} {index}: not a finite (or positive) value")]
    NotFinite {
        /// What holds it ("camera", "point", "observation", "sigma").
        what: &'static str,
        /// Its index.
        index: usize,
    },
    /// The datum is not fixed: no fixed camera, no camera prior and fewer than three control
    /// points, so the normal equations are singular in the gauge directions.
    #[error(
        "gauge freedom: no fixed camera, no camera prior and {control_points} control point(s) (3 needed); fix a camera, add a prior or allow a free gauge"
    )]
    GaugeFreedom {
        /// How many points carry a prior or are fixed.
        control_points: usize,
    },
    /// A matrix that must be positive definite is not (rank-deficient geometry or datum).
    #[error("singular {what} (index {index}): the geometry or the datum does not determine it")]
    Singular {
        /// Which matrix ("reduced camera system", "point block", "prior").
        what: &'static str,
        /// The camera or point index, or 0 for the whole system.
        index: usize,
    },
    /// The initial parameters give a non-finite cost.
    #[error("the initial cost is not finite ({invalid} observation(s) cannot be projected)")]
    BadStart {
        /// Observations whose projection failed.
        invalid: usize,
    },
    /// The camera model does not support a term of the problem.
    #[error("{what} (index {index}) are not supported by this camera model")]
    Unsupported {
        /// The term ("relative priors").
        what: &'static str,
        /// The index of the first such term.
        index: usize,
    },
    /// The sparse factorisation's symbolic step failed.
    #[error("sparse factorisation: {0}")]
    Sparse(String),
}

/// The `Result` of this crate.
pub type Result<T> = std::result::Result<T, BundleError>;
