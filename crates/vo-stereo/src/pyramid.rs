//! Image pyramids for the coarse-to-fine tracking search: `tiepoints`' (`tiepoints::pyramid`),
//! shared with its cross-site matcher.

pub use tiepoints::pyramid::{Pyramid, from_level, to_level};
