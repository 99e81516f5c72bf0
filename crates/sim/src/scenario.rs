//! Scenarios: a RON file with a top-level `seed` from which every random draw derives, the scene
//! (`scene`: the site, the world, the rover, the traverse, the imaging plan, the orbital product)
//! kept apart from the noise (`noise`: sensor and telemetry errors). Another seed gives another site
//! of the same kind.
//!
//! Scenario files live in `fixtures/scenarios/`; the built-in ones are embedded so that the
//! simulator does not depend on the working directory.

use std::path::Path;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::rover::{DriveCommand, RoverConfig, RoverNoiseConfig};
use crate::world::WorldConfig;

/// The built-in scenarios: (name, RON text).
pub const BUILT_IN: [(&str, &str); 4] = [
    ("quick", include_str!("../../../fixtures/scenarios/quick.ron")),
    ("gusev-1km", include_str!("../../../fixtures/scenarios/gusev-1km.ron")),
    ("meridiani-sand", include_str!("../../../fixtures/scenarios/meridiani-sand.ron")),
    ("fido-8m", include_str!("../../../fixtures/scenarios/fido-8m.ron")),
];

/// What can be wrong with a scenario; each variant names the file and the field.
#[derive(Debug, Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// RON that does not parse, or a missing, unknown or mistyped field (the message names it and
    /// its line:column).
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message.
        message: String,
    },
    /// A value out of its range.
    #[error("{file}: field `{field}` = {value}: {reason}")]
    Invalid {
        /// The file.
        file: String,
        /// The field, as a path (`scene.imaging.image_size_px`).
        field: String,
        /// Its value.
        value: String,
        /// Why it is refused.
        reason: String,
    },
    /// Neither a built-in name nor a readable file.
    #[error("no scenario {name:?}: not a built-in ({built_in}) and not a file")]
    Unknown {
        /// The name given.
        name: String,
        /// The built-in names.
        built_in: String,
    },
}

/// The landing site.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    /// A name for the dataset (`"Gusev crater plains (synthetic)"`).
    pub name: String,
    /// UTC of the landing, ISO 8601.
    pub landing_utc: String,
    /// Planetocentric latitude of the lander, degrees.
    pub lander_lat_deg: f64,
    /// East longitude of the lander, degrees.
    pub lander_lon_east_deg: f64,
    /// Height of the lander above the IAU ellipsoid, metres.
    pub lander_height_m: f64,
    /// Rotation model of Mars (`li2004` or `iau2015`).
    pub rotation_model: String,
    /// 1-σ of the a-priori lander position given to the estimators, metres.
    pub lander_prior_sigma_m: f64,
}

/// One leg: the drive from a site to the next, as MER commanded it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leg {
    /// The commands of the drive.
    pub commands: Vec<DriveCommand>,
    /// Visual-odometry imaging along the whole leg (front-Hazcam pairs every
    /// [`VoImagingConfig::spacing_m`]; needs `scene.imaging.visual_odometry`).
    #[serde(default)]
    pub vo: bool,
}

/// Visual-odometry imaging: front-Hazcam stereo pairs at short, regular steps along the legs that
/// ask for it and, when configured, wherever the ground is steep or sandy (MER took them every
/// 0.5–0.75 m on slopes and in sand).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VoImagingConfig {
    /// True path length between consecutive pairs, metres.
    pub spacing_m: f64,
    /// Also image wherever the rover is tilted by more than this, degrees (as the operators knew
    /// a slope from the orbital DTM).
    #[serde(default)]
    pub min_tilt_deg: Option<f64>,
    /// Also image wherever a wheel is on sand.
    #[serde(default)]
    pub in_sand: bool,
    /// Size of the Hazcam images (square), pixels, when it differs from `image_size_px` (every
    /// front-Hazcam image of the dataset then has this size).
    #[serde(default)]
    pub image_size_px: Option<usize>,
    /// Within a VO stretch, also take a pair whenever the heading has turned by this much since
    /// the last pair, degrees: MER's VO was commanded in steps of at most 75 cm *or 18° of turn*
    /// (Maimone et al. 2007), so that a turn in place keeps the views overlapping. `None`: path
    /// length alone.
    #[serde(default)]
    pub max_turn_deg: Option<f64>,
}

/// One sol of the traverse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolPlan {
    /// Sol number (landing is sol 1).
    pub sol: u32,
    /// Local true solar time at which the sol's activity starts, hours.
    pub start_ltst_hours: f64,
    /// The legs driven this sol; a panorama is taken at each arrival.
    pub legs: Vec<Leg>,
}

/// A panorama plan for one mast camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanoramaConfig {
    /// Mast elevations of the tiers, degrees (negative looks down).
    pub elevations_deg: Vec<f64>,
    /// Overlap between adjacent frames of a tier, as a fraction of the horizontal field (≥ 0.1).
    pub overlap_fraction: f64,
    /// Azimuth range covered, degrees (360 for a full panorama).
    pub azimuth_span_deg: f64,
}

/// The imaging plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImagingConfig {
    /// Size of every rendered image (square), pixels: 1024 is the MER size; smaller sizes scale the
    /// camera models (for fast tests).
    pub image_size_px: usize,
    /// Rays per pixel side: 2 renders 2×2 rays per pixel (anti-aliasing).
    pub rays_per_pixel_side: u32,
    /// Adaptive anti-aliasing: supersample only the pixels whose centre radiance differs from a
    /// neighbour's by more than this fraction (see `render::RenderSettings::adaptive_contrast`);
    /// absent, every pixel is supersampled.
    #[serde(default)]
    pub adaptive_contrast: Option<f64>,
    /// Adaptive anti-aliasing of geometric edges: supersample the pixels at silhouettes (sky,
    /// rocks) and shadow edges (see `render::RenderSettings::adaptive_edges`), alone or with
    /// `adaptive_contrast`.
    #[serde(default)]
    pub adaptive_edges: bool,
    /// Navcam stereo panorama at every site.
    pub navcam_panorama: PanoramaConfig,
    /// Optional Pancam partial panorama at every site.
    pub pancam_panorama: Option<PanoramaConfig>,
    /// Extra Navcam tiers (mast elevations, degrees) of the first panorama, at the landing site:
    /// the horizon, where the landmarks shared with orbital images are.
    #[serde(default)]
    pub landing_extra_tiers_deg: Vec<f64>,
    /// Forward- and backward-looking Navcam pairs linking sites farther apart than this, metres.
    pub link_min_distance_m: f64,
    /// Mast elevation of the link pairs, degrees.
    pub link_elevation_deg: f64,
    /// Front Hazcam stereo pairs every this many metres along drives (`None`: no pairs).
    pub hazcam_spacing_m: Option<f64>,
    /// Visual-odometry imaging (`None`: none).
    #[serde(default)]
    pub visual_odometry: Option<VoImagingConfig>,
    /// Write the true range image of every image (`truth/range/ID.exr`).
    #[serde(default)]
    pub truth_range_images: bool,
    /// Seconds between consecutive stereo pairs of a panorama.
    pub seconds_per_pair: f64,
    /// Farthest distance rendered, metres (beyond is sky).
    pub max_range_m: f64,
}

/// The orbital product.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbitalConfig {
    /// Ground sample distance, metres per pixel (HiRISE 0.25–0.5, MOC NA ~1.5).
    pub gsd_m: f64,
    /// Side of the square image, metres, centred on the lander.
    pub extent_m: f64,
    /// Local true solar time of the orbital image, hours (sets its shading).
    pub ltst_hours: f64,
    /// A wide context image too (MOC/CTX-like, reaching the hills on the horizon): its ground
    /// sample distance and side, metres.
    #[serde(default)]
    pub context_gsd_extent_m: Option<[f64; 2]>,
    /// A stereo DTM made from the high-resolution images too (HiRISE-like), on the same extent
    /// and tie (its errors: `noise.orbital.dtm`).
    #[serde(default)]
    pub dtm: Option<OrbitalDtmConfig>,
}

/// An orbital stereo DTM (`crate::orbital::orbital_dtm`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbitalDtmConfig {
    /// Post spacing, metres (HiRISE DTMs: 1 m).
    pub post_m: f64,
    /// Side of the square the stereo matcher averages each height over, metres (its effective
    /// resolution: 3–5 posts).
    pub footprint_m: f64,
}

/// The scene: everything that exists, without noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    /// The landing site.
    pub site: SiteConfig,
    /// The world.
    pub world: WorldConfig,
    /// The rover (its lander position fields are set from `site`).
    pub rover: RoverConfig,
    /// Heading of the rover at landing, degrees from north.
    pub initial_heading_deg: f64,
    /// The traverse, sol by sol.
    pub traverse: Vec<SolPlan>,
    /// The imaging plan.
    pub imaging: ImagingConfig,
    /// The orbital product.
    pub orbital: OrbitalConfig,
}

/// Camera noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraNoiseConfig {
    /// Read noise, 1-σ, in 12-bit DN.
    pub read_noise_dn: f64,
    /// Photo-electrons per DN (shot noise).
    pub electrons_per_dn: f64,
    /// Error of the camera models given in the dataset: 1-σ pointing error of each mast frame, mrad
    /// (the pan/tilt encoders and the calibration); the images are rendered with the true pointing.
    pub pointing_sigma_mrad: f64,
    /// Error of the geometric calibration behind the recorded camera models, drawn once per camera
    /// and dataset (absent: the recorded intrinsics are exact).
    #[serde(default)]
    pub calibration: Option<CalibrationErrorConfig>,
}

/// The error a real geometric calibration leaves (1-σ), drawn once per camera and dataset: the
/// images are rendered through the true cameras, the dataset's models carry these errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationErrorConfig {
    /// Relative error of each eye's focal length, parts per million.
    pub focal_sigma_ppm: f64,
    /// Error of each eye's principal point per axis, pixels of the full-size sensor (1024²).
    pub principal_point_sigma_px: f64,
    /// Error of each stereo pair's baseline length, millimetres.
    pub baseline_sigma_mm: f64,
    /// Error of the right eye's rotation relative to the left, per axis of the camera bar (it turns
    /// with the mast head), mrad.
    pub stereo_rotation_sigma_mrad: f64,
}

/// Orbital-product noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrbitalNoiseConfig {
    /// 1-σ error of the georeference (the MOLA tie), per axis, metres.
    pub georeference_sigma_m: f64,
    /// 1-σ of a person's landmark measurement in the orbital image, pixels.
    pub landmark_pick_sigma_px: f64,
    /// 1-σ of a landmark measurement in a surface image, pixels.
    pub surface_pick_sigma_px: f64,
    /// The orbital DTM's errors (used when `scene.orbital.dtm` asks for one).
    #[serde(default)]
    pub dtm: OrbitalDtmNoiseConfig,
}

/// The errors of an orbital stereo DTM, after Kirk et al. (2008) on HiRISE DTMs: matching noise
/// correlated over the footprint, the along-track ripples of uncorrected spacecraft jitter, a
/// residual tilt and a vertical offset from the tie to MOLA.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitalDtmNoiseConfig {
    /// 1-σ of each height's matching error (correlated over the footprint), metres.
    pub height_sigma_m: f64,
    /// Amplitude of the jitter ripples, metres.
    pub ripple_amplitude_m: f64,
    /// Their wavelength along the orbit's track (within 10° of north), metres.
    pub ripple_wavelength_m: f64,
    /// 1-σ of the residual tilt per axis, mrad.
    pub tilt_sigma_mrad: f64,
    /// 1-σ of the vertical datum's offset, metres.
    pub datum_sigma_m: f64,
}

impl Default for OrbitalDtmNoiseConfig {
    fn default() -> Self {
        Self {
            height_sigma_m: 0.2,
            ripple_amplitude_m: 0.25,
            ripple_wavelength_m: 500.0,
            tilt_sigma_mrad: 0.1,
            datum_sigma_m: 10.0,
        }
    }
}

/// Everything noisy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Rover telemetry: IMU, encoders, slip, sun sightings.
    pub rover: RoverNoiseConfig,
    /// Cameras.
    pub camera: CameraNoiseConfig,
    /// Orbital products.
    pub orbital: OrbitalNoiseConfig,
}

/// A scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name.
    pub name: String,
    /// The seed every random draw derives from.
    pub seed: u64,
    /// The scene.
    pub scene: SceneConfig,
    /// The noise.
    pub noise: NoiseConfig,
    /// Radio tracking (plan and error model), if any (`crate::radio`).
    #[serde(default)]
    pub radio: Option<crate::radio::RadioPlan>,
}

/// Derived seeds: one per purpose, so that one part does not shift when another draws more.
pub mod seeds {
    /// The world.
    pub const WORLD: u64 = 1;
    /// The rover's telemetry errors.
    pub const ROVER: u64 = 2;
    /// Camera noise.
    pub const CAMERA: u64 = 3;
    /// Orbital products.
    pub const ORBITAL: u64 = 4;
    /// Radio tracking.
    pub const RADIO: u64 = 5;
    /// The orbital DTM's errors.
    pub const ORBITAL_DTM: u64 = 6;
}

/// A seed for `purpose` derived from the scenario seed (SplitMix64 of both).
pub fn derive_seed(seed: u64, purpose: u64) -> u64 {
    let mut z = seed ^ purpose.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Scenario {
    /// Parses and validates a scenario from RON text; `file` names it in errors.
    pub fn from_ron_str(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let mut s: Self =
            ron::from_str(text).map_err(|e| ScenarioError::Parse { file: file.into(), message: e.to_string() })?;
        s.scene.rover.lander_lat_deg = s.scene.site.lander_lat_deg;
        s.scene.rover.lander_lon_east_deg = s.scene.site.lander_lon_east_deg;
        s.scene.rover.lander_height_m = s.scene.site.lander_height_m;
        s.scene.rover.initial_heading_deg = s.scene.initial_heading_deg;
        s.validate(file)?;
        Ok(s)
    }

    /// A built-in scenario by name, or a scenario file by path.
    pub fn load(name_or_path: &str) -> Result<Self, ScenarioError> {
        if let Some((name, text)) = BUILT_IN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_ron_str(text, &format!("fixtures/scenarios/{name}.ron"));
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            let text = std::fs::read_to_string(path)
                .map_err(|source| ScenarioError::Io { file: path.display().to_string(), source })?;
            return Self::from_ron_str(&text, &path.display().to_string());
        }
        Err(ScenarioError::Unknown {
            name: name_or_path.into(),
            built_in: BUILT_IN.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "),
        })
    }

    /// The same scenario with another seed (another site of the same kind).
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Checks every value the simulator relies on, naming the field.
    pub fn validate(&self, file: &str) -> Result<(), ScenarioError> {
        let bad = |field: &str, value: String, reason: &str| ScenarioError::Invalid {
            file: file.into(),
            field: field.into(),
            value,
            reason: reason.into(),
        };
        let finite =
            |field: &str, v: f64| if v.is_finite() { Ok(()) } else { Err(bad(field, v.to_string(), "not finite")) };
        let site = &self.scene.site;
        mars_frames::time::parse_utc(&site.landing_utc)
            .map_err(|e| bad("scene.site.landing_utc", site.landing_utc.clone(), &e.to_string()))?;
        mars_frames::shape::Planetocentric::from_degrees(site.lander_lat_deg, site.lander_lon_east_deg, 0.0)
            .map_err(|e| bad("scene.site.lander_lat_deg", site.lander_lat_deg.to_string(), &e.to_string()))?;
        finite("scene.site.lander_height_m", site.lander_height_m)?;
        mars_frames::rotation::RotationModel::by_name(&site.rotation_model)
            .map_err(|e| bad("scene.site.rotation_model", site.rotation_model.clone(), &e.to_string()))?;
        finite("scene.initial_heading_deg", self.scene.initial_heading_deg)?;
        self.scene.world.validate().map_err(|e| bad("scene.world", String::new(), &e.to_string()))?;
        self.scene.rover.validate().map_err(|e| bad("scene.rover", String::new(), &e.to_string()))?;
        self.noise.rover.validate().map_err(|e| bad("noise.rover", String::new(), &e.to_string()))?;
        let mut last_sol = 0;
        for (k, sol) in self.scene.traverse.iter().enumerate() {
            if sol.sol <= last_sol {
                return Err(bad(&format!("scene.traverse[{k}].sol"), sol.sol.to_string(), "sols must increase from 1"));
            }
            last_sol = sol.sol;
            if !(0.0..24.0).contains(&sol.start_ltst_hours) {
                return Err(bad(
                    &format!("scene.traverse[{k}].start_ltst_hours"),
                    sol.start_ltst_hours.to_string(),
                    "not in [0, 24)",
                ));
            }
        }
        let im = &self.scene.imaging;
        if !(32..=4096).contains(&im.image_size_px) {
            return Err(bad("scene.imaging.image_size_px", im.image_size_px.to_string(), "not in 32..=4096"));
        }
        if !(1..=4).contains(&im.rays_per_pixel_side) {
            return Err(bad("scene.imaging.rays_per_pixel_side", im.rays_per_pixel_side.to_string(), "not in 1..=4"));
        }
        if let Some(c) = im.adaptive_contrast
            && !(0.0..=1.0).contains(&c)
        {
            return Err(bad("scene.imaging.adaptive_contrast", c.to_string(), "not in [0, 1]"));
        }
        for (name, p) in
            [("navcam_panorama", Some(&im.navcam_panorama)), ("pancam_panorama", im.pancam_panorama.as_ref())]
        {
            let Some(p) = p else { continue };
            if !(0.1..0.9).contains(&p.overlap_fraction) {
                return Err(bad(
                    &format!("scene.imaging.{name}.overlap_fraction"),
                    p.overlap_fraction.to_string(),
                    "not in [0.1, 0.9)",
                ));
            }
            if !(p.azimuth_span_deg > 0.0 && p.azimuth_span_deg <= 360.0) {
                return Err(bad(
                    &format!("scene.imaging.{name}.azimuth_span_deg"),
                    p.azimuth_span_deg.to_string(),
                    "not in (0, 360]",
                ));
            }
            if p.elevations_deg.is_empty() || p.elevations_deg.iter().any(|e| !(-90.0..=90.0).contains(e)) {
                return Err(bad(
                    &format!("scene.imaging.{name}.elevations_deg"),
                    format!("{:?}", p.elevations_deg),
                    "needs tiers in [-90, 90]",
                ));
            }
        }
        for (field, v) in [
            ("scene.imaging.link_min_distance_m", im.link_min_distance_m),
            ("scene.imaging.seconds_per_pair", im.seconds_per_pair),
            ("scene.imaging.max_range_m", im.max_range_m),
            ("scene.orbital.gsd_m", self.scene.orbital.gsd_m),
            ("scene.orbital.extent_m", self.scene.orbital.extent_m),
            ("noise.camera.electrons_per_dn", self.noise.camera.electrons_per_dn),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, v.to_string(), "must be positive"));
            }
        }
        if let Some(s) = im.hazcam_spacing_m
            && !(s.is_finite() && s >= 0.1)
        {
            return Err(bad("scene.imaging.hazcam_spacing_m", s.to_string(), "must be at least 0.1 m"));
        }
        if let Some(vo) = &im.visual_odometry {
            if let Some(t) = vo.max_turn_deg
                && !(1.0..=90.0).contains(&t)
            {
                return Err(bad("scene.imaging.visual_odometry.max_turn_deg", t.to_string(), "must be 1–90°"));
            }
            if !(vo.spacing_m.is_finite() && vo.spacing_m >= 0.05) {
                return Err(bad(
                    "scene.imaging.visual_odometry.spacing_m",
                    vo.spacing_m.to_string(),
                    "must be at least 0.05 m",
                ));
            }
            if let Some(t) = vo.min_tilt_deg
                && !(t.is_finite() && (0.0..90.0).contains(&t))
            {
                return Err(bad("scene.imaging.visual_odometry.min_tilt_deg", t.to_string(), "must be in [0, 90)"));
            }
            if let Some(n) = vo.image_size_px
                && !(16..=4096).contains(&n)
            {
                return Err(bad("scene.imaging.visual_odometry.image_size_px", n.to_string(), "must be 16..4096"));
            }
        } else if self.scene.traverse.iter().any(|s| s.legs.iter().any(|l| l.vo)) {
            return Err(bad("scene.traverse", "a leg with vo: true".into(), "needs scene.imaging.visual_odometry"));
        }
        if let Some([gsd, extent]) = self.scene.orbital.context_gsd_extent_m
            && !(gsd.is_finite() && extent.is_finite() && gsd > 0.0 && extent / gsd <= 8192.0 && extent / gsd >= 2.0)
        {
            return Err(bad(
                "scene.orbital.context_gsd_extent_m",
                format!("[{gsd}, {extent}]"),
                "needs gsd > 0 and 2..8192 pixels across",
            ));
        }
        if let Some(d) = self.scene.orbital.dtm {
            for (field, v) in [
                ("scene.orbital.dtm.post_m", d.post_m),
                ("scene.orbital.dtm.footprint_m", d.footprint_m),
                ("noise.orbital.dtm.ripple_wavelength_m", self.noise.orbital.dtm.ripple_wavelength_m),
                ("noise.orbital.dtm.datum_sigma_m", self.noise.orbital.dtm.datum_sigma_m),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(bad(field, v.to_string(), "must be positive"));
                }
            }
            let n = self.noise.orbital.dtm;
            for (field, v) in [
                ("noise.orbital.dtm.height_sigma_m", n.height_sigma_m),
                ("noise.orbital.dtm.ripple_amplitude_m", n.ripple_amplitude_m),
                ("noise.orbital.dtm.tilt_sigma_mrad", n.tilt_sigma_mrad),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(field, v.to_string(), "must be zero or positive"));
                }
            }
            if self.scene.orbital.extent_m / d.post_m > 8192.0 {
                return Err(bad(
                    "scene.orbital.dtm.post_m",
                    d.post_m.to_string(),
                    "gives more than 8192 posts across scene.orbital.extent_m",
                ));
            }
        }
        if self.scene.orbital.extent_m / self.scene.orbital.gsd_m > 8192.0 {
            return Err(bad(
                "scene.orbital.extent_m",
                self.scene.orbital.extent_m.to_string(),
                "more than 8192 pixels across",
            ));
        }
        for (field, v) in [
            ("noise.camera.read_noise_dn", self.noise.camera.read_noise_dn),
            ("noise.camera.pointing_sigma_mrad", self.noise.camera.pointing_sigma_mrad),
            ("noise.orbital.georeference_sigma_m", self.noise.orbital.georeference_sigma_m),
            ("noise.orbital.landmark_pick_sigma_px", self.noise.orbital.landmark_pick_sigma_px),
            ("noise.orbital.surface_pick_sigma_px", self.noise.orbital.surface_pick_sigma_px),
        ]
        .into_iter()
        .chain(self.noise.camera.calibration.iter().flat_map(|c| {
            [
                ("noise.camera.calibration.focal_sigma_ppm", c.focal_sigma_ppm),
                ("noise.camera.calibration.principal_point_sigma_px", c.principal_point_sigma_px),
                ("noise.camera.calibration.baseline_sigma_mm", c.baseline_sigma_mm),
                ("noise.camera.calibration.stereo_rotation_sigma_mrad", c.stereo_rotation_sigma_mrad),
            ]
        })) {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, v.to_string(), "must be zero or positive"));
            }
        }
        Ok(())
    }
}
