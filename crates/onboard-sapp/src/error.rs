//! The errors of the onboard estimator: each names the input that is missing or wrong.

use thiserror::Error;

/// What can stop the onboard estimate. Every variant says which input, record or time is at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SappError {
    /// The manifest has no `rover` odometry constants.
    #[error("the manifest has no `rover` odometry constants (wheel radius, encoder counts, wheel positions)")]
    NoRoverConstants,
    /// An odometry constant out of range.
    #[error("rover constant {field} = {value}: {reason}")]
    BadRoverConstant {
        /// The field (`wheel_radius_m`).
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        reason: &'static str,
    },
    /// A drive needs IMU increments and the dataset has none for it.
    #[error("drive {drive} of site {site} ({start_tdb_s}..{end_tdb_s} s TDB) has no IMU samples")]
    NoImu {
        /// Drive id.
        drive: u32,
        /// Its site.
        site: u32,
        /// Start, TDB seconds.
        start_tdb_s: f64,
        /// End, TDB seconds.
        end_tdb_s: f64,
    },
    /// A drive has no wheel-encoder sample at or before its start (nothing to difference counts against).
    #[error("drive {drive} of site {site} has no wheel-encoder sample at or before its start ({start_tdb_s} s TDB)")]
    NoEncoders {
        /// Drive id.
        drive: u32,
        /// Its site.
        site: u32,
        /// Start, TDB seconds.
        start_tdb_s: f64,
    },
    /// A telemetry value is not finite or out of range.
    #[error("{stream} sample {index} (t = {tdb_s} s TDB): {field} = {value}: {reason}")]
    BadSample {
        /// `imu`, `encoders` or `sun`.
        stream: &'static str,
        /// Index in the stream.
        index: usize,
        /// Its time, TDB seconds.
        tdb_s: f64,
        /// The field.
        field: &'static str,
        /// The value.
        value: f64,
        /// What is wrong.
        reason: &'static str,
    },
    /// Telemetry times not strictly increasing.
    #[error("{stream} sample {index}: time {tdb_s} s TDB does not follow {previous_tdb_s} s")]
    TimeOrder {
        /// Stream.
        stream: &'static str,
        /// Index.
        index: usize,
        /// Its time.
        tdb_s: f64,
        /// The previous sample's time.
        previous_tdb_s: f64,
    },
    /// The accelerometers give no usable gravity direction at a drive start.
    #[error("drive {drive} of site {site}: no gravity direction from the accelerometers ({reason})")]
    NoTilt {
        /// Drive id.
        drive: u32,
        /// Its site.
        site: u32,
        /// Why.
        reason: &'static str,
    },
    /// No heading can be had at a drive: no usable sun sighting at rest before it, no earlier
    /// heading to carry by the gyros, and no configured initial heading.
    #[error(
        "drive {drive} of site {site} (start {start_tdb_s} s TDB): no heading — no usable sun sighting at rest before it, no earlier heading to propagate, and no configured initial heading"
    )]
    NoHeading {
        /// Drive id.
        drive: u32,
        /// Its site.
        site: u32,
        /// Start, TDB seconds.
        start_tdb_s: f64,
    },
    /// IMU samples missing inside a drive: the rotation over the gap is unknown.
    #[error(
        "drive {drive} of site {site}: IMU samples missing between {from_tdb_s} and {to_tdb_s} s TDB (the rotation over the gap is unknown)"
    )]
    ImuGap {
        /// Drive id.
        drive: u32,
        /// Its site.
        site: u32,
        /// End of the last sample before the gap, TDB seconds.
        from_tdb_s: f64,
        /// Start of the first sample after it, TDB seconds.
        to_tdb_s: f64,
    },
    /// The landing site could not be placed on Mars, or a time could not be converted.
    #[error("landing site / time: {0}")]
    Frames(#[from] mars_frames::FramesError),
}

/// The crate's result.
pub type Result<T> = std::result::Result<T, SappError>;
