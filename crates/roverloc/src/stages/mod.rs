//! The pipeline's stages, one file each.

pub mod mapping;
pub mod onboard;
pub mod radio;
