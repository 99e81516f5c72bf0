//! `radio-nav`: the lander's position on Mars from radio tracking, and the first rover position
//! from landmarks shared with orbital images (Li et al. 2004, "Global Localization").
//!
//! - [`model`]: the observation model — tabulated ephemerides, Earth stations on the Earth
//!   rotation angle, Mars turned by the dataset's rotation model, two-way light time iterated on
//!   both legs, an approximate troposphere; two-way Doppler is differenced round-trip light time.
//! - [`solve`]: batch weighted least squares (Gauss–Newton) of the position with one Doppler bias per
//!   pass and one range bias (the Earth–Mars ephemeris error, prior σ from the dataset); the
//!   covariance from the noise alone (the "inertial" accuracy) and with the consider parameters —
//!   the rotation model's pole, prime meridian and rate, and the orbiter's ephemeris — which is how
//!   the paper's "conversion to the body-fixed frame" uncertainty is made explicit.
//! - [`resection`]: rover position and heading from orbital landmarks seen in the first panorama.
//!
//! Derivation and figures: `docs/notes/radio-nav.md`.
//!
//! # Conventions
//!
//! Positions are body-fixed (`mbf`, of the dataset's rotation model) metres; local covariances are
//! north, east, up; the orbital map frame is easting, northing, up in the georeference's tangent
//! plane. Observables are those of `dataset::radio` (Doppler in Hz, range in m); times are TDB
//! seconds past J2000. Every fix carries its covariance.
//!
//! # Example
//!
//! ```
//! use nalgebra::Vector3;
//! // The north/east/up axes at a point on the equator at 90° E: north is +Z, east is −X.
//! let r = radio_nav::solve::neu_rotation(&Vector3::new(0.0, 3_396_190.0, 0.0)).unwrap();
//! assert!((r.row(0)[2] - 1.0).abs() < 1e-12 && (r.row(1)[0] + 1.0).abs() < 1e-12);
//! ```

pub mod error;
pub mod model;
pub mod resection;
pub mod solve;

pub use error::{RadioNavError, Result};
pub use model::Geometry;
pub use resection::{Resection, resect};
pub use solve::{Fix, SolveConfig, fuse, solve};
