//! The pipeline's stages, one file each.

pub mod ba;
pub mod onboard;
