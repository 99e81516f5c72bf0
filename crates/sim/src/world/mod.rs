//! The simulated world: a procedural Mars landing site that can be sampled anywhere.
//!
//! [`World::generate`] builds, from a [`WorldConfig`] and a seed, a site made of
//! - multi-scale fractal relief (km down to ~1 cm) with a Mars-like roughness spectrum,
//! - craters with a power-law size–frequency distribution, fresh and degraded profiles,
//! - distant hills (landmarks on the horizon),
//! - sand patches with ripples,
//! - a Golombek–Rapp rock field of faceted rocks (ellipsoids cut by planes) near the traverse, and large landmark rocks,
//! - albedo with texture at every scale, and soil classes.
//!
//! Every query is a pure function of position: [`World::elevation_m`](Ground::elevation_m),
//! [`World::normal`], [`World::albedo`], [`World::cast_ray`] (exact to the procedural surface to
//! < 1 mm), [`World::occluded`], [`World::sample_dem`]. The models, their parameters and
//! sources are described in `docs/notes/sim-world.md`.
//!
//! # Conventions
//!
//! World frame = the landing-site S frame: X north, Y east, Z down, metres, origin at the lander
//! (whose ground is near elevation 0 only up to the relief). Elevations are positive up, so a
//! surface point is `(north, east, −elevation)`; normals point up (negative Z).
//!
//! Randomness: one `ChaCha8Rng::seed_from_u64(seed)` per purpose, on its own stream
//! (`STREAM_*` below), so that drawing more craters does not move a rock.
//!
//! # Example
//!
//! ```
//! use nalgebra::Vector3;
//! use sim::Ground;
//! use sim::world::{World, WorldConfig};
//!
//! let mut config = WorldConfig::default();
//! config.extent_north_m = 200.0;
//! config.extent_east_m = 200.0;
//! config.rocks.inner_radius_m = 10.0;
//! config.rocks.outer_radius_m = 30.0;
//! let world = World::generate(&config, 42).unwrap();
//! let h = world.elevation_m(3.0, 4.0);
//! // Look straight down from 2 m above that point.
//! let hit = world
//!     .cast_ray(Vector3::new(3.0, 4.0, -(h + 2.0)), Vector3::new(0.0, 0.0, 1.0), 10.0)
//!     .unwrap();
//! assert!((hit.point.z + h).abs() < 1e-3);
//! ```

mod albedo;
mod config;
mod craters;
mod grid;
mod noise;
mod raycast;
mod rocks;
mod terrain;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Ground, Soil};

pub use config::{
    CraterConfig, HillConfig, ReliefConfig, RockConfig, SandConfig, SurfaceConfig, WorldConfig, WorldError,
};
pub use craters::Crater;
pub use raycast::Hit;
pub use rocks::{Facet, Rock, golombek_rapp_area_fraction, golombek_rapp_number_density, golombek_rapp_q};
pub use terrain::Hill;

use albedo::{SoilMix, Surface};
use craters::CraterField;
use rocks::RockField;
use terrain::{Terrain, TerrainRngs};

/// RNG stream of the relief octaves.
pub const STREAM_RELIEF: u64 = 1;
/// RNG stream of the sand mask and ripples.
pub const STREAM_SAND: u64 = 2;
/// RNG stream of the hills.
pub const STREAM_HILLS: u64 = 3;
/// RNG stream of the calibration samples (relief amplitude, sand threshold).
pub const STREAM_CALIBRATION: u64 = 4;
/// RNG stream of the craters.
pub const STREAM_CRATERS: u64 = 5;
/// RNG stream of the rock field.
pub const STREAM_ROCKS: u64 = 6;
/// RNG stream of the landmark rocks.
pub const STREAM_LANDMARK_ROCKS: u64 = 7;
/// RNG stream of the albedo texture and soil masks.
pub const STREAM_SURFACE: u64 = 8;
/// RNG stream of the rocks' facets.
pub const STREAM_ROCK_FACETS: u64 = 9;

/// Largest number of crater-rim landmarks reported.
const MAX_CRATER_LANDMARKS: usize = 20;
/// Smallest crater reported as a landmark, metres.
const CRATER_LANDMARK_MIN_DIAMETER_M: f64 = 20.0;

/// What a landmark is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum LandmarkKind {
    /// The rim of a crater: position at the crater centre, elevation of the mean rim crest.
    CraterRim,
    /// The summit of a hill.
    HillTop,
    /// The top of a large rock.
    LargeRock,
}

/// A feature recognisable from the ground and from orbit (truth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Landmark {
    /// Index, unique within the world.
    pub id: u32,
    /// What it is.
    pub kind: LandmarkKind,
    /// Position, world (S) frame, metres.
    pub position: Vector3<f64>,
    /// Size: crater or rock diameter, or hill base diameter (major axis), metres.
    pub size_m: f64,
}

/// A generated landing site.
#[derive(Debug, Clone)]
pub struct World {
    config: WorldConfig,
    seed: u64,
    terrain: Terrain,
    rocks: RockField,
    surface: Surface,
    landmarks: Vec<Landmark>,
}

fn stream(seed: u64, s: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(s);
    r
}

impl World {
    /// Generates the site of `config` from `seed`: the same seed gives a bit-identical world.
    ///
    /// # Errors
    /// [`WorldError`] naming the config field that is invalid or asks for too many objects.
    pub fn generate(config: &WorldConfig, seed: u64) -> Result<Self, WorldError> {
        config.validate()?;
        let started = std::time::Instant::now();
        let craters = CraterField::generate(config, &mut stream(seed, STREAM_CRATERS))?;
        let terrain = Terrain::new(
            config,
            TerrainRngs {
                relief: &mut stream(seed, STREAM_RELIEF),
                sand: &mut stream(seed, STREAM_SAND),
                hills: &mut stream(seed, STREAM_HILLS),
                calibration: &mut stream(seed, STREAM_CALIBRATION),
            },
            craters,
        );
        let rocks = RockField::generate(
            &config.rocks,
            &config.surface,
            &|n, e| terrain.height(n, e),
            &mut stream(seed, STREAM_ROCKS),
            &mut stream(seed, STREAM_LANDMARK_ROCKS),
            &mut stream(seed, STREAM_ROCK_FACETS),
        )?;
        let surface = Surface::new(config, &mut stream(seed, STREAM_SURFACE));
        let mut world = Self { config: config.clone(), seed, terrain, rocks, surface, landmarks: Vec::new() };
        world.landmarks = world.find_landmarks();
        tracing::info!(
            seed,
            craters = world.terrain.craters.craters.len(),
            rocks = world.rocks.rocks.len(),
            seconds = started.elapsed().as_secs_f64(),
            "generated world"
        );
        Ok(world)
    }

    fn find_landmarks(&self) -> Vec<Landmark> {
        let mut out = Vec::new();
        for h in &self.terrain.hills {
            out.push((
                LandmarkKind::HillTop,
                Vector3::new(h.north_m, h.east_m, -self.terrain.height(h.north_m, h.east_m)),
                2.0 * h.radius_major_m,
            ));
        }
        let mut big: Vec<&Crater> =
            self.terrain.craters.craters.iter().filter(|c| c.diameter_m >= CRATER_LANDMARK_MIN_DIAMETER_M).collect();
        big.sort_by(|a, b| b.diameter_m.total_cmp(&a.diameter_m));
        for c in big.into_iter().take(MAX_CRATER_LANDMARKS) {
            let r = 0.5 * c.diameter_m;
            let rim = (0..16)
                .map(|i| {
                    let a = std::f64::consts::TAU * f64::from(i) / 16.0;
                    self.terrain.height(c.north_m + r * a.cos(), c.east_m + r * a.sin())
                })
                .sum::<f64>()
                / 16.0;
            out.push((LandmarkKind::CraterRim, Vector3::new(c.north_m, c.east_m, -rim), c.diameter_m));
        }
        for r in self.rocks.rocks.iter().filter(|r| r.is_landmark) {
            out.push((LandmarkKind::LargeRock, r.top, r.diameter_m));
        }
        out.into_iter()
            .enumerate()
            .map(|(i, (kind, position, size_m))| Landmark { id: i as u32, kind, position, size_m })
            .collect()
    }

    /// The config the world was generated from.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The seed the world was generated from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Landmarks: hill tops, the rims of the largest craters, the large rocks.
    pub fn landmarks(&self) -> Vec<Landmark> {
        self.landmarks.clone()
    }

    /// Every rock (truth), landmark rocks last.
    pub fn rocks(&self) -> &[Rock] {
        &self.rocks.rocks
    }

    /// Every crater (truth).
    pub fn craters(&self) -> &[Crater] {
        &self.terrain.craters.craters
    }

    /// The hills (truth).
    pub fn hills(&self) -> &[Hill] {
        &self.terrain.hills
    }

    /// Elevation of the bare terrain (rocks excluded) at `(north, east)`, metres, up.
    pub fn terrain_elevation_m(&self, north_m: f64, east_m: f64) -> f64 {
        self.terrain.height(north_m, east_m)
    }

    /// The rock whose surface is highest above `(north, east)`, if it is above the terrain:
    /// `(rock index, elevation of its surface there)`.
    fn rock_above(&self, north_m: f64, east_m: f64) -> Option<(usize, f64)> {
        let (top, k) = self.rocks.top_elevation(north_m, east_m)?;
        (top > self.terrain.height(north_m, east_m)).then_some((k, top))
    }

    /// The soil's tone at a point, for its albedo: the sand's dark tone fades out softly.
    fn tone_mix(&self, north_m: f64, east_m: f64) -> SoilMix {
        SoilMix {
            sand: self.terrain.sand_tone_weight(north_m, east_m),
            infill: self.terrain.craters.infill(north_m, east_m),
        }
    }

    fn soil_mix(&self, north_m: f64, east_m: f64) -> SoilMix {
        SoilMix {
            sand: self.terrain.sand_weight(north_m, east_m),
            infill: self.terrain.craters.infill(north_m, east_m),
        }
    }

    /// Upward unit normal of the terrain (rocks excluded), world frame.
    fn terrain_normal(&self, north_m: f64, east_m: f64) -> Vector3<f64> {
        let (gn, ge) = self.terrain.gradient(north_m, east_m);
        Vector3::new(-gn, -ge, -1.0).normalize()
    }

    /// The surface as a pixel of ground footprint `footprint_m` sees it at `(north, east)`: the
    /// upward unit normal (world frame) and the Lambert albedo, both prefiltered over the
    /// footprint (the terrain's slope averaged over it, the albedo texture band-limited to twice
    /// it), so that detail finer than a pixel is averaged as the pixel would, not aliased. Rock
    /// surfaces are smooth at that scale and keep their exact normal. `footprint_m` = 0 gives
    /// [`World::normal`] and [`World::albedo`].
    pub fn surface_seen(&self, north_m: f64, east_m: f64, footprint_m: f64) -> (Vector3<f64>, f64) {
        let footprint_m = if footprint_m.is_finite() { footprint_m.max(0.0) } else { 0.0 };
        match self.rock_above(north_m, east_m) {
            Some((k, top)) => self.rock_face(k, &Vector3::new(north_m, east_m, -top), footprint_m),
            None => self.terrain_seen(north_m, east_m, footprint_m),
        }
    }

    /// The bare terrain (rocks excluded) as a pixel of ground footprint `footprint_m` sees it at
    /// `(north, east)`: upward unit normal and albedo, prefiltered as in [`World::surface_seen`].
    /// For ground a ray reached beside or beneath a rock.
    pub fn terrain_seen(&self, north_m: f64, east_m: f64, footprint_m: f64) -> (Vector3<f64>, f64) {
        let footprint_m = if footprint_m.is_finite() { footprint_m.max(0.0) } else { 0.0 };
        let (gn, ge) = self.terrain.gradient_over(north_m, east_m, footprint_m);
        let normal = Vector3::new(-gn, -ge, -1.0).normalize();
        let albedo = self.surface.soil_albedo_filtered(north_m, east_m, self.tone_mix(north_m, east_m), footprint_m);
        (normal, albedo)
    }

    /// The nearest point where `origin + t · dir` (`dir` unit) enters a rock, for
    /// `t ∈ [t_min, t_max]` (at `t_min` when it starts inside one): `(t, rock index)`. The rocks are
    /// the exact 3-D shapes (faceted ellipsoids, overhangs included), not a height field.
    pub fn cast_rocks(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, usize)> {
        self.rocks.cast(origin, dir, t_min, t_max).map(|h| (h.t, h.index))
    }

    /// Rock `index` as a pixel of footprint `footprint_m` sees it at `point` (on its surface):
    /// the outward unit normal of the face there (exact) and the albedo (its texture band-limited
    /// to the footprint). `None` for an index that is not a rock.
    pub fn rock_seen(&self, index: usize, point: &Vector3<f64>, footprint_m: f64) -> Option<(Vector3<f64>, f64)> {
        (index < self.rocks.rocks.len()).then(|| {
            let footprint_m = if footprint_m.is_finite() { footprint_m.max(0.0) } else { 0.0 };
            self.rock_face(index, point, footprint_m)
        })
    }

    /// Normal and albedo of rock `k` (an index of a rock) at `point` on its face, seen over
    /// `footprint_m` (finite, non-negative).
    fn rock_face(&self, k: usize, point: &Vector3<f64>, footprint_m: f64) -> (Vector3<f64>, f64) {
        (self.rocks.normal(k, point), self.surface.rock_albedo_filtered(self.rocks.rocks[k].albedo, point, footprint_m))
    }

    /// Upward unit normal of the surface (rocks included) at `(north, east)`, world frame.
    pub fn normal(&self, north_m: f64, east_m: f64) -> Vector3<f64> {
        match self.rock_above(north_m, east_m) {
            Some((k, top)) => self.rocks.normal(k, &Vector3::new(north_m, east_m, -top)),
            None => self.terrain_normal(north_m, east_m),
        }
    }

    /// Lambert albedo of the surface (rocks included) at `(north, east)`.
    pub fn albedo(&self, north_m: f64, east_m: f64) -> f64 {
        match self.rock_above(north_m, east_m) {
            Some((k, top)) => {
                self.surface.rock_albedo(self.rocks.rocks[k].albedo, &Vector3::new(north_m, east_m, -top))
            }
            None => self.surface.soil_albedo(north_m, east_m, self.tone_mix(north_m, east_m)),
        }
    }

    /// Elevations (rocks included) on a grid, row-major as `f32`: row `r` at north
    /// `north_min_m + r · spacing_m`, column `c` at east `east_min_m + c · spacing_m`.
    pub fn sample_dem(&self, north_min_m: f64, east_min_m: f64, spacing_m: f64, rows: usize, cols: usize) -> Vec<f32> {
        (0..rows)
            .into_par_iter()
            .flat_map_iter(|r| {
                let n = north_min_m + r as f64 * spacing_m;
                (0..cols).map(move |c| self.elevation_m(n, east_min_m + c as f64 * spacing_m) as f32)
            })
            .collect()
    }
}

impl Ground for World {
    fn elevation_m(&self, north_m: f64, east_m: f64) -> f64 {
        let h = self.terrain.height(north_m, east_m);
        match self.rocks.top_elevation(north_m, east_m) {
            Some((top, _)) => h.max(top),
            None => h,
        }
    }

    fn soil(&self, north_m: f64, east_m: f64) -> Soil {
        if self.rock_above(north_m, east_m).is_some() {
            return Soil::Bedrock;
        }
        let mix = self.soil_mix(north_m, east_m);
        if mix.sand > 0.5 || mix.infill > 0.5 {
            Soil::Sand
        } else if self.surface.outcrop(north_m, east_m) > 0.5 {
            Soil::Bedrock
        } else if self.surface.loose(north_m, east_m) > 0.5 {
            Soil::Loose
        } else {
            Soil::Hard
        }
    }
}

#[cfg(test)]
mod tests;
