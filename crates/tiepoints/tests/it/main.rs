//! Integration tests of `tiepoints`: analytic scenes (a textured plane seen through linear cameras,
//! where every correspondence is known in closed form) and rendered scenes of the simulator.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

mod analytic;
mod rendered;
mod xsite;
