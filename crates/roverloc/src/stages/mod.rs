//! Pipeline stages, one module each.

/// Visual odometry along drives.
pub mod vo;
