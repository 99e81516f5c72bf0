//! Importing real rover products — PDS3 labels (attached or detached, with VICAR headers), VICAR
//! files, and the JSON metadata of the Mars 2020 raw-image service — into a roverloc dataset.
//!
//! See `docs/import.md` for the mapping from label keywords to the dataset.
//!
//! # Conventions
//!
//! - Quaternions in labels (`ORIGIN_ROTATION_QUATERNION`) are JPL's, **scalar first**
//!   `(w, x, y, z)`, rotating the child frame's coordinates into the reference frame: for
//!   `ROVER_COORDINATE_SYSTEM` in `SITE_FRAME`, `p_site = R(q)·p_rover + ORIGIN_OFFSET_VECTOR`,
//!   which is the dataset's `t_site_rover` as it stands.
//!   The same holds for every coordinate-system group (`RSM_COORD_SYSTEM_PARMS`, …).
//! - Camera models are carried to the rover frame (`ROVER_NAV_FRAME`, MER `ROVER_FRAME`) from any
//!   frame the label's coordinate-system groups tie to it (`SITE_FRAME`, `LOCAL_LEVEL_FRAME`,
//!   `RSM_HEAD_FRAME`, `PMA_FRAME`, …); a frame they do not is an error naming the keyword.
//! - Pixels: JPL `(sample, line)`, origin at the centre of the first pixel, as in labels.
//! - A subframed (`subframe_rect` = 1-based first sample, first line, width, height, in sensor
//!   pixels) and downsampled (`scale_factor` = s) image maps a full-frame pixel `p` to
//!   `p' = (p − off − (s − 1)/2)/s` with `off = first − 1`: a binned pixel `i` averages sensor
//!   pixels `off + s·i … off + s·i + s − 1`, centred at `off + s·i + (s − 1)/2`. For a
//!   CAHV-family model that is `H' = (H − k_x·A)/s`, `V' = (V − k_y·A)/s` with
//!   `k = off + (s − 1)/2`; `O`, `R`, `E` are unchanged.
//! - The raw-image service's model may already be in the delivered image's grid (its scales are
//!   then the full-resolution focal length over `s`, its principal point the sensor centre carried
//!   into the image). [`decide_model_grid`] tells the two from the model's own numbers against the
//!   camera's known focal length and sensor centre; the carriage above is applied only to a model
//!   in the sensor grid, and numbers that fit neither (or both) are an error.
//! - `A` and `O` are kept as printed (JPL's cmod uses them unnormalised).

mod error;
mod m2020;
mod pds3;
pub mod pvl;
mod raster;
mod write;

pub use error::ImportError;
pub use m2020::{GridDecision, ModelGrid, decide_model_grid, parse_component_list, read_m2020_json, subframe_model};
pub use pds3::{Pixels, read_pds3, read_pds3_with, read_vicar};
pub use raster::Raster;
pub use write::{ImportConfig, ImportReport, import_products, read_product, stereo_pairs};

use camera::CameraModel;

use crate::manifest::{Eye, Instrument, PoseRecord};

/// One image product, read: its pixels, its camera model in the rover frame and its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Product {
    /// The product id (`PRODUCT_ID`, or the M2020 `imageid`).
    pub id: String,
    /// The file the product was read from (the label or the JSON).
    pub source: String,
    /// `"MSL"`, `"M2020"`, `"MER-A"`, `"MER-B"`, or `INSTRUMENT_HOST_ID` as written.
    pub mission: String,
    /// `INSTRUMENT_ID` as written (`NAV_RIGHT_B`, `NAVCAM_LEFT`).
    pub instrument_id: String,
    /// The instrument class.
    pub instrument: Instrument,
    /// Left, right or mono.
    pub eye: Eye,
    /// The camera model, in the rover frame, for this image's pixels.
    pub model_rover: CameraModel,
    /// The model's frame as the source named it (`ROVER_NAV_FRAME`, `SITE_FRAME`, …).
    pub model_frame: String,
    /// `PLANET_DAY_NUMBER`.
    pub sol: u32,
    /// `START_TIME`, UTC as written.
    pub start_utc: String,
    /// `START_TIME` as TDB seconds past J2000.
    pub tdb_s: f64,
    /// `SPACECRAFT_CLOCK_START_COUNT` as written.
    pub sclk: Option<String>,
    /// Site index (`ROVER_MOTION_COUNTER[0]`).
    pub site: u32,
    /// Drive index (`ROVER_MOTION_COUNTER[1]`).
    pub drive: u32,
    /// The onboard `t_site_rover` (`ROVER_COORDINATE_SYSTEM`), when given.
    pub telemetry_pose: Option<PoseRecord>,
    /// `SITE_COORDINATE_SYSTEM`: the site's pose in its reference site, with that site's index.
    pub site_pose: Option<(u32, PoseRecord)>,
    /// Mast azimuth and elevation, degrees, when given.
    pub mast_az_el_deg: Option<[f64; 2]>,
    /// The pixels.
    pub raster: Raster,
    /// What the importer inferred rather than read (e.g. a downsampling factor).
    pub notes: Vec<String>,
    /// For a Mars 2020 JSON: which pixel grid the service's model was in, and why.
    pub model_grid: Option<GridDecision>,
}

/// Instrument class and eye from an instrument id such as `NAV_RIGHT_B`, `NAVCAM_LEFT`,
/// `FRONT_HAZCAM_LEFT_A`, `PANCAM_RIGHT`, `MI`.
pub fn classify_instrument(id: &str, frame_id: Option<&str>) -> (Instrument, Eye) {
    let u = id.to_ascii_uppercase();
    let instrument = if u.starts_with("NAV") || u.contains("NAVCAM") {
        Instrument::Navcam
    } else if u.contains("FRONT_HAZ") || u.contains("FHAZ") || u.starts_with("FRONT") {
        Instrument::FrontHazcam
    } else if u.contains("REAR_HAZ") || u.contains("RHAZ") || u.starts_with("REAR") {
        Instrument::RearHazcam
    } else if u.contains("PANCAM") {
        Instrument::Pancam
    } else if u == "MI" || u.contains("MICROSCOPIC") {
        Instrument::MicroscopicImager
    } else {
        Instrument::Other
    };
    let f = frame_id.map(str::to_ascii_uppercase).unwrap_or_default();
    let eye = if f == "LEFT" || (f.is_empty() && u.contains("LEFT")) {
        Eye::Left
    } else if f == "RIGHT" || (f.is_empty() && u.contains("RIGHT")) {
        Eye::Right
    } else {
        Eye::Mono
    };
    (instrument, eye)
}
