//! Integration tests of `camera`, one binary (`tests/it`).

// Helpers outside `#[test]` functions are test code too (clippy.toml allows these in tests).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stdout)]

mod axis_as_given;
mod bad_inputs;
mod common;
mod image_io;
mod jacobians;
mod linearize;
mod mer_specs;
mod photogrammetric;
mod rectify;
mod round_trip;
