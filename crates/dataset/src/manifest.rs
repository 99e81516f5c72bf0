//! The manifest `dataset.ron`: everything about a dataset except the high-rate telemetry streams
//! and the pixels, which live in the files it names.

use camera::CameraModel;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// The manifest's file name inside a dataset directory.
pub const MANIFEST_FILE: &str = "dataset.ron";

/// A rigid pose as stored on disk: the position of the child frame's origin in the parent frame
/// and a JPL (scalar-first, `[w, x, y, z]`) unit quaternion rotating child coordinates to parent
/// coordinates (`p_parent = R(q) p_child + position`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Origin of the child frame in the parent frame, metres.
    pub position_m: [f64; 3],
    /// Rotation child → parent, scalar first.
    pub quaternion_wxyz: [f64; 4],
}

impl PoseRecord {
    /// From an isometry.
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let q = iso.rotation;
        let t = iso.translation.vector;
        Self { position_m: [t.x, t.y, t.z], quaternion_wxyz: [q.w, q.i, q.j, q.k] }
    }

    /// To an isometry; the quaternion is normalised (its norm is checked on loading).
    pub fn to_isometry(&self) -> Isometry3<f64> {
        let [w, x, y, z] = self.quaternion_wxyz;
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let [px, py, pz] = self.position_m;
        Isometry3::from_parts(Translation3::from(Vector3::new(px, py, pz)), q)
    }

    /// All seven numbers, for validation.
    pub fn numbers(&self) -> [f64; 7] {
        let [a, b, c] = self.position_m;
        let [w, x, y, z] = self.quaternion_wxyz;
        [a, b, c, w, x, y, z]
    }
}

/// The instrument an image comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Instrument {
    /// Panoramic camera (mast).
    Pancam,
    /// Navigation camera (mast).
    Navcam,
    /// Front hazard-avoidance camera (body).
    FrontHazcam,
    /// Rear hazard-avoidance camera (body).
    RearHazcam,
    /// Microscopic imager (arm).
    MicroscopicImager,
    /// Another camera (real data of another rover).
    Other,
}

/// Which eye of a stereo pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Eye {
    /// Left camera.
    Left,
    /// Right camera.
    Right,
    /// Not part of a stereo pair.
    Mono,
}

/// A camera of the dataset: its identity and image format. The geometric model is per image (it
/// moves with the mast).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    /// Unique id (`"navcam_left"`).
    pub id: String,
    /// Instrument.
    pub instrument: Instrument,
    /// Eye.
    pub eye: Eye,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Significant bits per sample of its images (8 or 12 for MER; stored in 8- or 16-bit PNG).
    pub bits: u8,
}

/// Why an image was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ImagePurpose {
    /// Part of a site panorama.
    Panorama,
    /// Forward- or backward-looking pair linking two sites.
    SiteLink,
    /// Hazcam pair along a drive, for visual odometry.
    VisualOdometry,
    /// Sun image for heading.
    SunFinding,
    /// Anything else.
    Other,
}

/// One image of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRecord {
    /// Unique id.
    pub id: String,
    /// PNG file, relative to the dataset directory (normally under `images/`).
    pub file: String,
    /// The camera id.
    pub camera: String,
    /// The camera model in the ROVER frame at the time of the image (mast pointing included), as
    /// MER labels give it; carried into the site frame by the rover pose.
    pub model_rover: CameraModel,
    /// Sol of the mission.
    pub sol: u32,
    /// Time of the exposure, TDB seconds past J2000.0.
    pub tdb_s: f64,
    /// Site index (the site frame the rover pose is given in).
    pub site: u32,
    /// Drive index within the site (0 at the start of the site).
    pub drive: u32,
    /// Why it was taken.
    pub purpose: ImagePurpose,
    /// The rover pose `t_site_rover` as the rover's onboard estimate gave it (real labels carry
    /// it); `None` until an onboard solution fills it.
    pub telemetry_pose: Option<PoseRecord>,
    /// The id of the other image of the stereo pair.
    pub stereo_partner: Option<String>,
    /// Mast azimuth and elevation, degrees, for mast cameras.
    pub mast_az_el_deg: Option<[f64; 2]>,
}

/// One site (a panorama position; MER SITE frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SiteRecord {
    /// Site index.
    pub id: u32,
    /// Sol on which the rover reached it.
    pub sol: u32,
    /// The site whose frame the onboard estimate of this site's origin is given in (`None`: the S frame).
    pub parent: Option<u32>,
    /// Onboard estimate of `t_parent_site` (`None` until an onboard solution fills it).
    pub telemetry_pose: Option<PoseRecord>,
}

/// One drive: a commanded motion between two times.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DriveRecord {
    /// Drive index, unique within its site.
    pub id: u32,
    /// The site the drive starts from.
    pub site: u32,
    /// Sol.
    pub sol: u32,
    /// Start, TDB seconds past J2000.0.
    pub start_tdb_s: f64,
    /// End, TDB seconds past J2000.0.
    pub end_tdb_s: f64,
    /// Commanded path length, metres.
    pub commanded_length_m: f64,
}

/// The landing site and the S frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandingSite {
    /// A name (`"Gusev crater (synthetic)"`).
    pub name: String,
    /// The nominal (a priori) lander position, planetocentric: latitude deg, east longitude deg,
    /// radius m. The S frame's origin is the lander; radio navigation refines this.
    pub lander_ocentric_deg_deg_m: [f64; 3],
    /// 1-σ uncertainty of the a-priori lander position, metres (horizontal).
    pub lander_sigma_m: f64,
    /// The rotation model name (`mars_frames::rotation::RotationModel::by_name`).
    pub rotation_model: String,
    /// UTC of the landing, ISO 8601 (for people; times inside are TDB seconds).
    pub landing_utc: String,
}

/// Where the telemetry streams are (CSV files, relative to the dataset; see `docs/dataset.md`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TelemetryFiles {
    /// IMU increments.
    pub imu: Option<String>,
    /// Wheel encoder counts and steering angles.
    pub encoders: Option<String>,
    /// Sun observations.
    pub sun: Option<String>,
}

/// The rover's odometry constants as the flight software knows them (nominal, not the truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoverConstants {
    /// Nominal wheel radius, metres.
    pub wheel_radius_m: f64,
    /// Encoder counts per wheel revolution.
    pub encoder_counts_per_rev: f64,
    /// Wheel positions in the rover frame, metres, order LF, LM, LR, RF, RM, RR.
    pub wheel_positions_rover_m: [[f64; 3]; 6],
    /// IMU sample interval, seconds.
    pub imu_interval_s: f64,
}

/// A map georeference of an orbital image in the landing-site LSC plane as a map projection:
/// map easting/northing of pixel (sample, line) = origin + (sample·gsd, −line·gsd), and the map
/// plane is tied to Mars by the local tangent plane at `map_origin_ocentric` (orthographic).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Georeference {
    /// Tangent point of the map plane, planetocentric lat deg, east lon deg, radius m.
    pub map_origin_ocentric_deg_deg_m: [f64; 3],
    /// Map easting of the centre of pixel (0, 0), metres.
    pub easting_of_first_pixel_m: f64,
    /// Map northing of the centre of pixel (0, 0), metres.
    pub northing_of_first_pixel_m: f64,
    /// Ground sample distance, metres per pixel.
    pub gsd_m: f64,
    /// Stated 1-σ horizontal accuracy of the georeference (the MOLA tie), metres.
    pub sigma_m: f64,
}

impl Georeference {
    /// Map (easting, northing) of a pixel (sample, line).
    pub fn map_of_pixel(&self, sample: f64, line: f64) -> [f64; 2] {
        [self.easting_of_first_pixel_m + sample * self.gsd_m, self.northing_of_first_pixel_m - line * self.gsd_m]
    }
}

/// An orthorectified orbital image of the site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrbitalImage {
    /// Unique id.
    pub id: String,
    /// PNG file, relative to the dataset.
    pub file: String,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Its georeference.
    pub georeference: Georeference,
}

/// An orbital stereo DTM of the site (HiRISE-like), as its producer delivers it: a grid of heights
/// on the map plane of its georeference (the centre of post `(0, 0)` at the georeference's first
/// pixel, `gsd_m` between posts), each height along the map's up axis above the product's own
/// vertical datum, whose offset from the map plane is unknown by `datum_sigma_m`. The file is a
/// single-channel float32 OpenEXR (channel `Z`, metres; NaN where the product has no height).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OrbitalDtm {
    /// Unique id.
    pub id: String,
    /// EXR file, relative to the dataset.
    pub file: String,
    /// Posts per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Its georeference (`gsd_m` is the post spacing).
    pub georeference: Georeference,
    /// The orthoimage it was made with and is co-registered to (the same tie to MOLA), if any.
    #[serde(default)]
    pub orthoimage: Option<String>,
    /// Stated 1-σ of a height relative to the others (the product's expected vertical precision,
    /// its noise and the ripples that spacecraft jitter leaves), metres.
    pub vertical_sigma_m: f64,
    /// Stated 1-σ of the vertical datum (the tie to MOLA in height), metres.
    pub datum_sigma_m: f64,
    /// The systematic part of the height errors as the producer's error analysis states it
    /// (jitter ripples along the track, a residual tilt), when it does: heights a few hundred
    /// metres apart then err alike, not independently. `vertical_sigma_m` still holds them.
    #[serde(default)]
    pub errors: Option<DtmErrorModel>,
}

/// The systematic height errors of an orbital DTM: spacecraft jitter leaves ripples of one
/// wavelength along the orbit's track, of unknown phase (`ripple_sigma_m` their RMS, the
/// amplitude over √2), and the DTM's control leaves a tilt. A height at map east–north `(e, n)`
/// errs by `a cos(2π s/λ) + b sin(2π s/λ) + t_n n + t_e e` (plus its noise and the datum), `s`
/// the distance along the track, `a` and `b` of σ `ripple_sigma_m`, `t_n` and `t_e` of σ
/// `tilt_sigma_mrad`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DtmErrorModel {
    /// RMS of the jitter ripples, metres.
    pub ripple_sigma_m: f64,
    /// Their wavelength along the track, metres.
    pub ripple_wavelength_m: f64,
    /// The track's azimuth, degrees clockwise from north.
    pub track_azimuth_deg: f64,
    /// 1-σ of the residual tilt about each horizontal axis, mrad.
    pub tilt_sigma_mrad: f64,
}

impl DtmErrorModel {
    /// The four error modes at map east–north `en_m`, each at its 1-σ (metres): the ripple's
    /// cosine and sine terms, the tilt to the north and to the east. `None` where a value is not
    /// finite, a σ is negative or the wavelength not positive.
    pub fn modes_at(&self, en_m: [f64; 2]) -> Option<[f64; 4]> {
        let ok = [self.ripple_sigma_m, self.ripple_wavelength_m, self.track_azimuth_deg, self.tilt_sigma_mrad]
            .iter()
            .all(|v| v.is_finite())
            && self.ripple_sigma_m >= 0.0
            && self.ripple_wavelength_m > 0.0
            && self.tilt_sigma_mrad >= 0.0
            && en_m.iter().all(|v| v.is_finite());
        if !ok {
            return None;
        }
        let (sa, ca) = self.track_azimuth_deg.to_radians().sin_cos();
        let along = en_m[1] * ca + en_m[0] * sa;
        let phase = std::f64::consts::TAU * along / self.ripple_wavelength_m;
        let t = self.tilt_sigma_mrad * 1e-3;
        Some([self.ripple_sigma_m * phase.cos(), self.ripple_sigma_m * phase.sin(), t * en_m[1], t * en_m[0]])
    }
}

/// A landmark as a person would identify it: in an orbital image and in surface images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// Unique id.
    pub id: String,
    /// What it is (`"crater rim"`, `"hill top"`, `"rock"`).
    pub kind: String,
    /// The orbital image it is measured in.
    pub orbital_image: String,
    /// Its pixel in that image (sample, line), as measured.
    pub orbital_pixel: [f64; 2],
    /// Its map coordinates from the georeference (easting, northing), metres.
    pub map_en_m: [f64; 2],
    /// Its elevation from the orbital DTM, metres above the S-frame origin's horizon plane, if known.
    pub elevation_m: Option<f64>,
    /// Measurements in surface images: (image id, sample, line).
    pub surface: Vec<LandmarkSighting>,
}

/// A landmark seen in a surface image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LandmarkSighting {
    /// Image id.
    pub image: String,
    /// Pixel (sample, line), as measured.
    pub pixel: [f64; 2],
}

/// Where the truth of a synthetic dataset is (never read by an estimator).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TruthFiles {
    /// Rover poses at every sample (CSV).
    pub rover_poses: Option<String>,
    /// The true rover pose of each image (CSV).
    pub image_poses: Option<String>,
    /// The rest (RON): sites, landmarks, the lander's true position, slip statistics.
    pub summary: Option<String>,
    /// Terrain DEM (raw little-endian f32 with an ENVI `.hdr` beside it).
    pub dem: Option<String>,
    /// The radio-tracking truth (RON, [`crate::radio::RadioTruth`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<String>,
    /// The true camera model of every image (RON, [`crate::truth::CameraModelTruth`]s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_models: Option<String>,
    /// Folder of true range images, one `ID.exr` per image ([`crate::range::RangeImage`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_images: Option<String>,
    /// Folder of fine terrain DEMs about each site, one `site_ID.f32` (with its `.hdr`) per site,
    /// in the form of [`TruthFiles::dem`]: the truth a DTM's near range is scored against.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub site_dems: Option<String>,
    /// Folder of true orthoimages about each site, `site_ID.png` with its `.pgw` world file and
    /// `.rocks.csv` ([`crate::truth::SiteOrtho`]): the truth an orthophoto is scored against.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub site_orthos: Option<String>,
}

/// The whole manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// Name of the dataset.
    pub name: String,
    /// Mission or `"synthetic"`.
    pub mission: String,
    /// The scenario it was simulated from, for synthetic data.
    pub scenario: Option<String>,
    /// The seed it was simulated with, for synthetic data.
    pub seed: Option<u64>,
    /// The landing site.
    pub landing_site: LandingSite,
    /// Cameras.
    pub cameras: Vec<CameraRecord>,
    /// Rover constants.
    pub rover: Option<RoverConstants>,
    /// Sites.
    pub sites: Vec<SiteRecord>,
    /// Drives.
    pub drives: Vec<DriveRecord>,
    /// Images, in time order.
    pub images: Vec<ImageRecord>,
    /// Telemetry streams.
    pub telemetry: TelemetryFiles,
    /// Orbital images.
    pub orbital_images: Vec<OrbitalImage>,
    /// Orbital DTMs.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub orbital_dtms: Vec<OrbitalDtm>,
    /// Landmarks.
    pub landmarks: Vec<Landmark>,
    /// Truth, for synthetic data.
    pub truth: Option<TruthFiles>,
    /// Radio tracking (`docs/dataset.md`, [`crate::radio`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radio: Option<crate::radio::RadioTracking>,
}
