//! Pipeline stages, one module each.

pub mod tiepoints;
