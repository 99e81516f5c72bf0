//! Scene parameters of a synthetic landing site and their validation.
//!
//! Every field carries its unit in its name. The defaults describe a Gusev-plains-like site
//! (rocky, cratered, hills on the horizon like the Columbia Hills from Spirit's lander);
//! [`WorldConfig::meridiani`] gives a flat, dark, sandy, texture-poor plain. The models and their
//! sources are described in `docs/notes/sim-world.md`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Everything that can be wrong with a [`WorldConfig`]. Each variant names the field at fault.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum WorldError {
    /// A parameter is NaN or infinite.
    #[error("world config field `{field}` is not finite ({value})")]
    NotFinite {
        /// The field, as a path in the config (`rocks.k_fraction`).
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// A parameter lies outside the range the models are valid for.
    #[error("world config field `{field}` = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The field, as a path in the config.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The smallest accepted value.
        min: f64,
        /// The largest accepted value.
        max: f64,
    },
    /// Two parameters that bound an interval are in the wrong order.
    #[error("world config field `{field_min}` = {min} must be smaller than `{field_max}` = {max}")]
    EmptyInterval {
        /// The field that holds the lower bound.
        field_min: &'static str,
        /// The lower bound given.
        min: f64,
        /// The field that holds the upper bound.
        field_max: &'static str,
        /// The upper bound given.
        max: f64,
    },
    /// The parameters ask for more objects (craters, rocks, grid cells) than the world holds.
    #[error("world config asks for about {count} {what} (limit {limit}); reduce `{field}`")]
    TooMany {
        /// What would be too many ("rocks", "craters", "grid cells").
        what: &'static str,
        /// The expected number.
        count: f64,
        /// The largest number accepted.
        limit: f64,
        /// The field most responsible.
        field: &'static str,
    },
}

/// Scene parameters of a synthetic landing site (noise and sensor parameters live elsewhere).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WorldConfig {
    /// North–south size of the cratered site, centred on the lander, metres.
    pub extent_north_m: f64,
    /// East–west size of the cratered site, centred on the lander, metres.
    pub extent_east_m: f64,
    /// Multi-scale relief.
    pub relief: ReliefConfig,
    /// Crater population.
    pub craters: CraterConfig,
    /// Distant hills (landmarks on the horizon).
    pub hills: HillConfig,
    /// Rock field (Golombek–Rapp).
    pub rocks: RockConfig,
    /// Sand patches and ripples.
    pub sand: SandConfig,
    /// Albedo and soil classes.
    pub surface: SurfaceConfig,
}

/// Fractal relief: an fBm whose RMS slope follows `s(L) = s(1 m) · L^(H−1)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReliefConfig {
    /// RMS slope at a 1 m baseline, degrees (Mars landing sites: 1–5°).
    pub rms_slope_1m_deg: f64,
    /// Hurst exponent of the relief (0.7–0.8 on Mars plains).
    pub hurst: f64,
    /// Longest wavelength of the relief, metres.
    pub max_wavelength_m: f64,
    /// Shortest wavelength of the relief, metres (about 1 cm).
    pub min_wavelength_m: f64,
}

/// Craters: cumulative size–frequency `N(>D) = n100 · (D / 100 m)^(−b)` per km².
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CraterConfig {
    /// Cumulative number of craters of diameter ≥ 100 m per km².
    pub density_per_km2_above_100m: f64,
    /// Slope `b` of the cumulative size–frequency distribution (≈ 2 near equilibrium).
    pub sfd_slope: f64,
    /// Smallest crater diameter, metres.
    pub min_diameter_m: f64,
    /// Largest crater diameter, metres.
    pub max_diameter_m: f64,
    /// Fraction of craters that are fresh (the rest are degraded to a random degree).
    pub fresh_fraction: f64,
    /// Depth (rim crest to floor) over diameter of a fresh crater (Pike 1977: ≈ 0.2).
    pub fresh_depth_to_diameter: f64,
    /// Rim height over diameter of a fresh crater (≈ 0.04).
    pub fresh_rim_to_diameter: f64,
    /// Radius of the ejecta blanket, in crater radii.
    pub ejecta_extent_radii: f64,
    /// Craters of 10 m or more keep their rim at least this far from the lander, metres.
    pub lander_clear_radius_m: f64,
}

/// A few hills or mounds far from the lander, reported as landmarks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HillConfig {
    /// How many hills.
    pub count: u32,
    /// Smallest hill height, metres.
    pub height_min_m: f64,
    /// Largest hill height, metres.
    pub height_max_m: f64,
    /// Smallest base radius, metres.
    pub radius_min_m: f64,
    /// Largest base radius, metres.
    pub radius_max_m: f64,
    /// Nearest distance of a summit from the lander, metres.
    pub distance_min_m: f64,
    /// Farthest distance of a summit from the lander, metres.
    pub distance_max_m: f64,
}

/// Rock field: cumulative fractional area `F_k(D) = k · exp(−q(k) · D)`, `q(k) = 1.79 + 0.152 / k`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RockConfig {
    /// Total fractional area covered by rocks, `k` (0.05–0.20 on Mars landing sites).
    pub k_fraction: f64,
    /// North of the centre of the rock field (the traverse region), metres.
    pub center_north_m: f64,
    /// East of the centre of the rock field, metres.
    pub center_east_m: f64,
    /// Radius of the inner disc where rocks down to `inner_min_diameter_m` are placed, metres.
    pub inner_radius_m: f64,
    /// Smallest rock diameter in the inner disc, metres.
    pub inner_min_diameter_m: f64,
    /// Radius of the whole rock field, metres.
    pub outer_radius_m: f64,
    /// Smallest rock diameter between the inner and the outer radius, metres.
    pub outer_min_diameter_m: f64,
    /// Largest rock diameter of the size–frequency model, metres.
    pub max_diameter_m: f64,
    /// Mean ratio of exposed height to diameter (≈ 0.5).
    pub height_ratio_mean: f64,
    /// Standard deviation of that ratio.
    pub height_ratio_sd: f64,
    /// Smallest ratio of the short to the long horizontal axis.
    pub aspect_min: f64,
    /// Largest tilt of a rock's axis from the vertical, degrees.
    pub max_tilt_deg: f64,
    /// Planar facets cut into each rock's ellipsoid, making an angular, broken block (0: smooth
    /// ellipsoids).
    pub facet_count: u32,
    /// Deepest facet cut, as a fraction of the semi-axis along its normal (each cut's depth is
    /// uniform in `[0.05, facet_depth_max]`).
    pub facet_depth_max: f64,
    /// Number of extra large rocks that serve as landmarks.
    pub landmark_count: u32,
    /// Smallest diameter of a landmark rock, metres.
    pub landmark_diameter_min_m: f64,
    /// Largest diameter of a landmark rock, metres.
    pub landmark_diameter_max_m: f64,
    /// Nearest distance of a landmark rock from the rock-field centre, metres.
    pub landmark_distance_min_m: f64,
    /// Farthest distance of a landmark rock from the rock-field centre, metres.
    pub landmark_distance_max_m: f64,
}

/// Sand patches (fraction of the area) with ripples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SandConfig {
    /// Fraction of the surface covered by sand (0: none, 1: a sand sheet everywhere).
    pub area_fraction: f64,
    /// Typical size of a sand patch, metres.
    pub patch_wavelength_m: f64,
    /// Ripple crest-to-crest spacing, metres.
    pub ripple_wavelength_m: f64,
    /// Ripple height (trough to crest), metres; 0 disables ripples.
    pub ripple_height_m: f64,
    /// Azimuth of the ripple crests' normal (the wind), degrees from north toward east.
    pub ripple_azimuth_deg: f64,
    /// How much sand smooths the relief finer than `smooth_below_m` (0: not, 1: flat).
    pub smoothing: f64,
    /// Wavelength below which sand smooths the relief, metres.
    pub smooth_below_m: f64,
}

/// Albedo (Lambert) and soil classes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SurfaceConfig {
    /// Albedo of ordinary soil (Mars ≈ 0.25).
    pub soil_albedo: f64,
    /// Albedo of dark sand.
    pub sand_albedo: f64,
    /// Albedo of bright dust (infilled crater floors, "hollows").
    pub dust_albedo: f64,
    /// Albedo of bright outcrop.
    pub outcrop_albedo: f64,
    /// Smallest base albedo of a rock.
    pub rock_albedo_min: f64,
    /// Largest base albedo of a rock.
    pub rock_albedo_max: f64,
    /// Relative RMS albedo variation of the multi-scale texture on soil and rocks.
    pub texture_contrast: f64,
    /// Relative RMS albedo variation on sand (texture-poor sand: small).
    pub sand_texture_contrast: f64,
    /// Shortest wavelength of the albedo texture, metres (must resolve at 1 cm for stereo).
    pub texture_min_wavelength_m: f64,
    /// Fraction of the surface that is outcrop (bedrock).
    pub outcrop_fraction: f64,
    /// Fraction of the non-sand, non-outcrop soil that is loose (the rest is hard).
    pub loose_fraction: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            extent_north_m: 2000.0,
            extent_east_m: 2000.0,
            relief: ReliefConfig::default(),
            craters: CraterConfig::default(),
            hills: HillConfig::default(),
            rocks: RockConfig::default(),
            sand: SandConfig::default(),
            surface: SurfaceConfig::default(),
        }
    }
}

impl Default for ReliefConfig {
    fn default() -> Self {
        Self { rms_slope_1m_deg: 3.0, hurst: 0.75, max_wavelength_m: 1000.0, min_wavelength_m: 0.01 }
    }
}

impl Default for CraterConfig {
    fn default() -> Self {
        Self {
            density_per_km2_above_100m: 2.0,
            sfd_slope: 2.0,
            min_diameter_m: 2.0,
            max_diameter_m: 400.0,
            fresh_fraction: 0.05,
            fresh_depth_to_diameter: 0.2,
            fresh_rim_to_diameter: 0.04,
            ejecta_extent_radii: 3.0,
            lander_clear_radius_m: 30.0,
        }
    }
}

impl Default for HillConfig {
    fn default() -> Self {
        Self {
            count: 3,
            height_min_m: 50.0,
            height_max_m: 150.0,
            radius_min_m: 400.0,
            radius_max_m: 900.0,
            distance_min_m: 2000.0,
            distance_max_m: 3000.0,
        }
    }
}

impl Default for RockConfig {
    fn default() -> Self {
        Self {
            k_fraction: 0.08,
            center_north_m: 0.0,
            center_east_m: 0.0,
            inner_radius_m: 40.0,
            inner_min_diameter_m: 0.05,
            outer_radius_m: 200.0,
            outer_min_diameter_m: 0.25,
            max_diameter_m: 2.0,
            height_ratio_mean: 0.5,
            height_ratio_sd: 0.1,
            aspect_min: 0.6,
            max_tilt_deg: 15.0,
            facet_count: 14,
            facet_depth_max: 0.5,
            landmark_count: 6,
            landmark_diameter_min_m: 2.5,
            landmark_diameter_max_m: 4.0,
            landmark_distance_min_m: 15.0,
            landmark_distance_max_m: 150.0,
        }
    }
}

impl Default for SandConfig {
    fn default() -> Self {
        Self {
            area_fraction: 0.12,
            patch_wavelength_m: 120.0,
            ripple_wavelength_m: 3.0,
            ripple_height_m: 0.08,
            ripple_azimuth_deg: 60.0,
            smoothing: 0.7,
            smooth_below_m: 1.0,
        }
    }
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        Self {
            soil_albedo: 0.24,
            sand_albedo: 0.19,
            dust_albedo: 0.29,
            outcrop_albedo: 0.30,
            rock_albedo_min: 0.18,
            rock_albedo_max: 0.34,
            texture_contrast: 0.15,
            sand_texture_contrast: 0.05,
            texture_min_wavelength_m: 0.004,
            outcrop_fraction: 0.04,
            loose_fraction: 0.5,
        }
    }
}

/// Largest number of craters or rocks a world holds.
pub(crate) const MAX_OBJECTS: f64 = 4.0e6;

impl WorldConfig {
    /// A Gusev-plains-like site: rocky, cratered, hills on the horizon (the default).
    #[must_use]
    pub fn gusev() -> Self {
        Self::default()
    }

    /// A Meridiani-Planum-like site: a flat plain of dark rippled sand, few rocks, few craters,
    /// a texture-poor surface with some bright outcrop, no hills.
    #[must_use]
    pub fn meridiani() -> Self {
        let mut c = Self::default();
        c.relief.rms_slope_1m_deg = 1.0;
        c.craters.density_per_km2_above_100m = 1.0;
        c.craters.fresh_fraction = 0.1;
        c.hills.count = 0;
        c.rocks.k_fraction = 0.01;
        c.rocks.landmark_count = 2;
        c.sand.area_fraction = 1.0;
        c.sand.ripple_wavelength_m = 4.0;
        c.sand.ripple_height_m = 0.1;
        c.sand.smoothing = 0.85;
        c.surface.sand_albedo = 0.15;
        c.surface.texture_contrast = 0.08;
        c.surface.sand_texture_contrast = 0.02;
        c.surface.outcrop_fraction = 0.03;
        c
    }

    /// Checks every field; the first bad one is named in the error.
    ///
    /// # Errors
    /// [`WorldError`] naming the first field that is not finite, out of range, or makes an empty
    /// interval, or when the config would create too many objects.
    pub fn validate(&self) -> Result<(), WorldError> {
        range("extent_north_m", self.extent_north_m, 10.0, 20_000.0)?;
        range("extent_east_m", self.extent_east_m, 10.0, 20_000.0)?;
        let r = &self.relief;
        range("relief.rms_slope_1m_deg", r.rms_slope_1m_deg, 0.0, 30.0)?;
        range("relief.hurst", r.hurst, 0.1, 1.0)?;
        range("relief.min_wavelength_m", r.min_wavelength_m, 0.001, 100.0)?;
        range("relief.max_wavelength_m", r.max_wavelength_m, 0.01, 20_000.0)?;
        ordered("relief.min_wavelength_m", r.min_wavelength_m, "relief.max_wavelength_m", r.max_wavelength_m)?;
        let c = &self.craters;
        range("craters.density_per_km2_above_100m", c.density_per_km2_above_100m, 0.0, 1000.0)?;
        range("craters.sfd_slope", c.sfd_slope, 0.5, 5.0)?;
        range("craters.min_diameter_m", c.min_diameter_m, 0.1, 10_000.0)?;
        range("craters.max_diameter_m", c.max_diameter_m, 0.1, 10_000.0)?;
        ordered("craters.min_diameter_m", c.min_diameter_m, "craters.max_diameter_m", c.max_diameter_m)?;
        range("craters.fresh_fraction", c.fresh_fraction, 0.0, 1.0)?;
        range("craters.fresh_depth_to_diameter", c.fresh_depth_to_diameter, 0.0, 0.5)?;
        range("craters.fresh_rim_to_diameter", c.fresh_rim_to_diameter, 0.0, 0.2)?;
        range("craters.ejecta_extent_radii", c.ejecta_extent_radii, 1.5, 10.0)?;
        range("craters.lander_clear_radius_m", c.lander_clear_radius_m, 0.0, 10_000.0)?;
        let h = &self.hills;
        range("hills.count", f64::from(h.count), 0.0, 64.0)?;
        range("hills.height_min_m", h.height_min_m, 0.0, 5000.0)?;
        range("hills.height_max_m", h.height_max_m, 0.0, 5000.0)?;
        ordered("hills.height_min_m", h.height_min_m, "hills.height_max_m", h.height_max_m)?;
        range("hills.radius_min_m", h.radius_min_m, 1.0, 50_000.0)?;
        range("hills.radius_max_m", h.radius_max_m, 1.0, 50_000.0)?;
        ordered("hills.radius_min_m", h.radius_min_m, "hills.radius_max_m", h.radius_max_m)?;
        range("hills.distance_min_m", h.distance_min_m, 0.0, 100_000.0)?;
        range("hills.distance_max_m", h.distance_max_m, 0.0, 100_000.0)?;
        ordered("hills.distance_min_m", h.distance_min_m, "hills.distance_max_m", h.distance_max_m)?;
        self.validate_rocks()?;
        let s = &self.sand;
        range("sand.area_fraction", s.area_fraction, 0.0, 1.0)?;
        range("sand.patch_wavelength_m", s.patch_wavelength_m, 1.0, 100_000.0)?;
        range("sand.ripple_wavelength_m", s.ripple_wavelength_m, 0.05, 1000.0)?;
        range("sand.ripple_height_m", s.ripple_height_m, 0.0, 10.0)?;
        range("sand.ripple_azimuth_deg", s.ripple_azimuth_deg, -360.0, 360.0)?;
        range("sand.smoothing", s.smoothing, 0.0, 1.0)?;
        range("sand.smooth_below_m", s.smooth_below_m, 0.0, 100_000.0)?;
        let a = &self.surface;
        for (field, v) in [
            ("surface.soil_albedo", a.soil_albedo),
            ("surface.sand_albedo", a.sand_albedo),
            ("surface.dust_albedo", a.dust_albedo),
            ("surface.outcrop_albedo", a.outcrop_albedo),
            ("surface.rock_albedo_min", a.rock_albedo_min),
            ("surface.rock_albedo_max", a.rock_albedo_max),
        ] {
            range(field, v, 0.01, 1.0)?;
        }
        ordered("surface.rock_albedo_min", a.rock_albedo_min, "surface.rock_albedo_max", a.rock_albedo_max)?;
        range("surface.texture_contrast", a.texture_contrast, 0.0, 0.5)?;
        range("surface.sand_texture_contrast", a.sand_texture_contrast, 0.0, 0.5)?;
        range("surface.texture_min_wavelength_m", a.texture_min_wavelength_m, 0.0005, 10.0)?;
        range("surface.outcrop_fraction", a.outcrop_fraction, 0.0, 1.0)?;
        range("surface.loose_fraction", a.loose_fraction, 0.0, 1.0)?;
        Ok(())
    }

    fn validate_rocks(&self) -> Result<(), WorldError> {
        let k = &self.rocks;
        range("rocks.k_fraction", k.k_fraction, 0.01, 0.5)?;
        range("rocks.center_north_m", k.center_north_m, -20_000.0, 20_000.0)?;
        range("rocks.center_east_m", k.center_east_m, -20_000.0, 20_000.0)?;
        range("rocks.inner_radius_m", k.inner_radius_m, 0.0, 5000.0)?;
        range("rocks.outer_radius_m", k.outer_radius_m, 0.0, 5000.0)?;
        if k.outer_radius_m < k.inner_radius_m {
            return Err(WorldError::EmptyInterval {
                field_min: "rocks.inner_radius_m",
                min: k.inner_radius_m,
                field_max: "rocks.outer_radius_m",
                max: k.outer_radius_m,
            });
        }
        range("rocks.inner_min_diameter_m", k.inner_min_diameter_m, 0.005, 10.0)?;
        range("rocks.outer_min_diameter_m", k.outer_min_diameter_m, 0.005, 10.0)?;
        range("rocks.max_diameter_m", k.max_diameter_m, 0.01, 20.0)?;
        ordered("rocks.inner_min_diameter_m", k.inner_min_diameter_m, "rocks.max_diameter_m", k.max_diameter_m)?;
        ordered("rocks.outer_min_diameter_m", k.outer_min_diameter_m, "rocks.max_diameter_m", k.max_diameter_m)?;
        range("rocks.height_ratio_mean", k.height_ratio_mean, 0.05, 2.0)?;
        range("rocks.height_ratio_sd", k.height_ratio_sd, 0.0, 1.0)?;
        range("rocks.aspect_min", k.aspect_min, 0.1, 1.0)?;
        range("rocks.max_tilt_deg", k.max_tilt_deg, 0.0, 60.0)?;
        range("rocks.facet_count", f64::from(k.facet_count), 0.0, 64.0)?;
        range("rocks.facet_depth_max", k.facet_depth_max, 0.05, 0.6)?;
        range("rocks.landmark_count", f64::from(k.landmark_count), 0.0, 1000.0)?;
        range("rocks.landmark_diameter_min_m", k.landmark_diameter_min_m, 0.1, 50.0)?;
        range("rocks.landmark_diameter_max_m", k.landmark_diameter_max_m, 0.1, 50.0)?;
        ordered(
            "rocks.landmark_diameter_min_m",
            k.landmark_diameter_min_m,
            "rocks.landmark_diameter_max_m",
            k.landmark_diameter_max_m,
        )?;
        range("rocks.landmark_distance_min_m", k.landmark_distance_min_m, 0.0, 5000.0)?;
        range("rocks.landmark_distance_max_m", k.landmark_distance_max_m, 0.0, 5000.0)?;
        ordered(
            "rocks.landmark_distance_min_m",
            k.landmark_distance_min_m,
            "rocks.landmark_distance_max_m",
            k.landmark_distance_max_m,
        )?;
        Ok(())
    }
}

/// `value` must be finite and within `[min, max]`.
pub(crate) fn range(field: &'static str, value: f64, min: f64, max: f64) -> Result<(), WorldError> {
    if !value.is_finite() {
        return Err(WorldError::NotFinite { field, value });
    }
    if value < min || value > max {
        return Err(WorldError::OutOfRange { field, value, min, max });
    }
    Ok(())
}

/// `min < max` (both already checked finite). Equal bounds are accepted (a degenerate interval).
fn ordered(field_min: &'static str, min: f64, field_max: &'static str, max: f64) -> Result<(), WorldError> {
    if min > max {
        return Err(WorldError::EmptyInterval { field_min, min, field_max, max });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_presets_are_valid_and_round_trip_ron() {
        for c in [WorldConfig::default(), WorldConfig::meridiani()] {
            c.validate().unwrap();
            let text = ron::to_string(&c).unwrap();
            let back: WorldConfig = ron::from_str(&text).unwrap();
            assert_eq!(back, c);
        }
        // A partial RON file takes the defaults for what it leaves out.
        let partial: WorldConfig = ron::from_str("(rocks: (k_fraction: 0.15))").unwrap();
        assert!((partial.rocks.k_fraction - 0.15).abs() < 1e-15);
        assert!((partial.extent_north_m - 2000.0).abs() < 1e-12);
    }

    #[test]
    fn bad_fields_are_named() {
        let mut c = WorldConfig::default();
        c.rocks.k_fraction = 0.7;
        assert!(matches!(c.validate(), Err(WorldError::OutOfRange { field: "rocks.k_fraction", .. })));
        c.rocks.k_fraction = 0.005;
        assert!(matches!(c.validate(), Err(WorldError::OutOfRange { field: "rocks.k_fraction", .. })));
        let mut c = WorldConfig::default();
        c.relief.hurst = f64::NAN;
        assert!(matches!(c.validate(), Err(WorldError::NotFinite { field: "relief.hurst", .. })));
        let mut c = WorldConfig::default();
        c.craters.min_diameter_m = -1.0;
        assert!(matches!(c.validate(), Err(WorldError::OutOfRange { field: "craters.min_diameter_m", .. })));
        let mut c = WorldConfig::default();
        c.hills.height_min_m = 200.0;
        assert!(matches!(c.validate(), Err(WorldError::EmptyInterval { field_min: "hills.height_min_m", .. })));
        let c = WorldConfig { extent_east_m: f64::INFINITY, ..WorldConfig::default() };
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains("extent_east_m"), "{e}");
        let mut c = WorldConfig::default();
        c.rocks.outer_radius_m = 10.0;
        assert!(matches!(c.validate(), Err(WorldError::EmptyInterval { field_max: "rocks.outer_radius_m", .. })));
    }
}
