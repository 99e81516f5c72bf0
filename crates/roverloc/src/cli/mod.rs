//! The subcommands of the `roverloc` command line.

pub mod bundle;
pub mod camera;
pub mod frames;
pub mod import;
