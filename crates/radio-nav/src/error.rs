//! The error type of `radio-nav`: what is missing or degenerate, with the data that say so.

use thiserror::Error;

/// Why a fix could not be made.
#[derive(Debug, Error)]
pub enum RadioNavError {
    /// No observables of the kinds asked for.
    #[error("no tracking data for {what}")]
    NoTracking {
        /// Which selection was empty.
        what: String,
    },
    /// A pass too short to carry its signature.
    #[error(
        "pass {pass} is {duration_s:.0} s with {points} points; a {kind} pass needs at least {needed_s:.0} s and {needed_points} points"
    )]
    PassTooShort {
        /// Pass id.
        pass: u32,
        /// `xband` or `uhf`.
        kind: String,
        /// Its length, s.
        duration_s: f64,
        /// Its number of Doppler points.
        points: usize,
        /// The shortest accepted, s.
        needed_s: f64,
        /// The fewest points accepted.
        needed_points: usize,
    },
    /// A position component the data do not fix (its σ stays near the prior's).
    #[error("the tracking does not determine the {component}: σ {sigma_m:.1} m against a prior of {prior_m:.1} m")]
    Unobservable {
        /// Which component.
        component: &'static str,
        /// Its posterior σ, m.
        sigma_m: f64,
        /// Its prior σ, m.
        prior_m: f64,
    },
    /// A time outside an ephemeris table.
    #[error("{table}: no state near TDB {tdb_s:.1} s (the table covers {first_s:.1}–{last_s:.1} s with gaps)")]
    OutsideEphemeris {
        /// The table.
        table: String,
        /// The time asked for.
        tdb_s: f64,
        /// First time of the table.
        first_s: f64,
        /// Last time.
        last_s: f64,
    },
    /// A pass or station or orbiter the section does not define.
    #[error("radio section: {what} {id:?} is not defined")]
    Unknown {
        /// What kind.
        what: &'static str,
        /// Its id.
        id: String,
    },
    /// The normal equations are singular or not finite.
    #[error("the normal equations of the {what} are singular or not finite")]
    Singular {
        /// Which solution.
        what: &'static str,
    },
    /// Gauss–Newton did not converge.
    #[error("{what}: no convergence after {iterations} iterations (last step {step_m:.3e} m)")]
    NotConverged {
        /// Which solution.
        what: &'static str,
        /// Iterations done.
        iterations: usize,
        /// Size of the last position step, m.
        step_m: f64,
    },
    /// Too few landmarks for a resection.
    #[error(
        "resection needs sightings of at least {needed} landmarks with map coordinates in the first panorama; found {found}"
    )]
    TooFewLandmarks {
        /// Usable landmarks found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// A landmark that lies behind the camera that sighted it.
    #[error(
        "landmark {landmark:?} lies behind the camera of image {image:?} (the sighting or the map coordinates are wrong)"
    )]
    LandmarkBehindCamera {
        /// Landmark id.
        landmark: String,
        /// Image id.
        image: String,
    },
    /// No IMU samples at rest to level the rover.
    #[error("no IMU samples to find the rover's tilt at the first panorama ({tdb_s:.1} s)")]
    NoTilt {
        /// The time of the first panorama, TDB s.
        tdb_s: f64,
    },
    /// A camera model that cannot back-project.
    #[error("image {image:?}: {source}")]
    Camera {
        /// The image.
        image: String,
        /// The camera error.
        source: camera::CameraError,
    },
    /// A frames error (a position that is not on Mars, an epoch out of range).
    #[error(transparent)]
    Frames(#[from] mars_frames::FramesError),
}

/// Result alias.
pub type Result<T, E = RadioNavError> = std::result::Result<T, E>;
