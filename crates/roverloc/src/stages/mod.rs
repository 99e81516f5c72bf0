//! The pipeline's stages, one file each.

pub mod ba;
pub mod mapping;
pub mod onboard;
pub mod orbital;
pub mod plan;
pub mod radio;
pub mod tiepoints;
/// Visual odometry along drives.
pub mod vo;
