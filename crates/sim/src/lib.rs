//! `sim`: a synthetic Mars site and rover with ground truth.
//!
//! The simulator models the world more finely than any estimator of roverloc assumes: terrain to
//! about a centimetre near the rover, craters and a Golombek–Rapp rock field, albedo at every scale,
//! shading with cast shadows, cameras rendered through their own (distorted) models, rover drives
//! with slip, IMU, encoder and sun-sensor errors, and radio tracking (`radio`: X-band Doppler and
//! range to the DSN, UHF Doppler to an orbiter, with light time, troposphere, plasma, ephemeris and
//! rotation-model errors). Everything derives from one seed.
//!
//! # Conventions
//!
//! - **World frame**: the landing-site S frame of `mars-frames` — origin at the lander, X north,
//!   Y east, Z down along the ellipsoid normal at the origin; metres. Heights (`elevation_m`) are
//!   positive up, so a surface point is `(north, east, -elevation)`.
//! - Randomness: every generator is a `rand_chacha::ChaCha8Rng` seeded from the scenario's seed and a
//!   fixed per-purpose stream number, so that one part of the world does not shift when another
//!   draws more numbers.
//!
//! Architecture invariant: `sim` depends on `mars-frames`, `camera` and `dataset` only, never on
//! an estimator crate.

pub mod ground_cache;
pub mod orbital;
pub mod radio;
pub mod render;
pub mod rover;
pub mod scenario;
pub mod scene_cache;
pub mod simulate;
pub mod world;

pub use scenario::Scenario;
pub use simulate::{Progress, SimError, SimSummary, simulate};

/// Soil classes that set how much a wheel slips.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Soil {
    /// Outcrop or bedrock: hard, little slip.
    Bedrock,
    /// Packed soil with pebbles.
    Hard,
    /// Loose soil / drift.
    Loose,
    /// Fine sand (ripples, Meridiani-like): high slip on slopes.
    Sand,
}

/// The simulated ground as the rover and the cameras see it (world = S frame, see the crate docs).
pub trait Ground: Send + Sync {
    /// Elevation of the surface, rocks included, at (north, east), metres, positive up.
    fn elevation_m(&self, north_m: f64, east_m: f64) -> f64;
    /// The soil at (north, east).
    fn soil(&self, north_m: f64, east_m: f64) -> Soil;
}
