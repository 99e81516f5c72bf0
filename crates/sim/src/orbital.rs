//! The orbital product: an orthographic image of the site, as HiRISE or MOC would give after
//! orthorectification, with a georeference that carries a realistic error (the tie to MOLA), and the
//! landmarks a person would pick in it.

use camera::GrayImage;
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use crate::Ground;
use crate::render::{Illumination, RayScene};
use crate::world::World;

/// A rendered orthoimage and its true georeference.
#[derive(Debug, Clone)]
pub struct Orthoimage {
    /// The image, [0, 1].
    pub image: GrayImage,
    /// True map easting (S-frame east) of the centre of pixel (0, 0), metres.
    pub true_east_first_m: f64,
    /// True map northing (S-frame north) of the centre of pixel (0, 0), metres.
    pub true_north_first_m: f64,
    /// Ground sample distance, metres.
    pub gsd_m: f64,
}

impl Orthoimage {
    /// The true pixel (sample, line) of a point at S-frame (north, east).
    pub fn true_pixel(&self, north_m: f64, east_m: f64) -> [f64; 2] {
        [(east_m - self.true_east_first_m) / self.gsd_m, (self.true_north_first_m - north_m) / self.gsd_m]
    }
}

/// Farthest a shadow caster is looked for, metres.
const SHADOW_RANGE_M: f64 = 500.0;

/// Renders an orthographic (straight-down) image of `extent_m` × `extent_m` centred on the S-frame
/// origin at `gsd_m`, with 2 × 2 samples per pixel and cast shadows (from `shadows`), scaled
/// linearly (twice the median radiance is full scale). Seen straight down, the surface point of a sample is the
/// world's elevation there: no ray needs marching.
pub fn render_orthoimage(
    world: &World,
    shadows: &dyn RayScene,
    extent_m: f64,
    gsd_m: f64,
    light: &Illumination,
) -> Orthoimage {
    render_orthoimage_about(world, shadows, (0.0, 0.0), extent_m, gsd_m, light)
}

/// [`render_orthoimage`] centred on S-frame `(north, east)`: the first pixel's centre is
/// `centre + (½(n − 1) gsd, −½(n − 1) gsd)` with `n = round(extent / gsd)`.
pub fn render_orthoimage_about(
    world: &World,
    shadows: &dyn RayScene,
    centre_ne_m: (f64, f64),
    extent_m: f64,
    gsd_m: f64,
    light: &Illumination,
) -> Orthoimage {
    let n = ((extent_m / gsd_m).round() as usize).max(2);
    let half = 0.5 * (n as f64 - 1.0) * gsd_m;
    let (east0, north0) = (centre_ne_m.1 - half, centre_ne_m.0 + half);
    let rows: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map(|line| {
            (0..n)
                .map(|sample| {
                    let mut sum = 0.0;
                    for (a, b) in [(-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25)] {
                        let east = east0 + (sample as f64 + a) * gsd_m;
                        let north = north0 - (line as f64 + b) * gsd_m;
                        let up = world.elevation_m(north, east);
                        if up.is_finite() {
                            let point = Vector3::new(north, east, -up);
                            // Each of the 2 × 2 samples stands for a quarter of the pixel.
                            let (normal, albedo) = world.surface_seen(north, east, 0.5 * gsd_m);
                            let lit = normal.dot(&light.sun_dir_s) > 0.0
                                && !shadows.occluded(&(point + normal * 1e-3), &light.sun_dir_s, SHADOW_RANGE_M);
                            sum += light.surface_radiance(albedo, &normal, lit);
                        }
                    }
                    (sum / 4.0) as f32
                })
                .collect()
        })
        .collect();
    let flat: Vec<f32> = rows.into_iter().flatten().collect();
    // A linear scale, as a calibrated product keeps it: twice the median radiance is full scale,
    // so albedo and shading keep their natural contrast.
    let mut sorted = flat.clone();
    sorted.sort_by(f32::total_cmp);
    let full = (2.0 * sorted[sorted.len() / 2]).max(1e-12);
    let image = GrayImage::from_fn(n, n, |i, j| (flat[j * n + i] / full).clamp(0.0, 1.0));
    Orthoimage { image, true_east_first_m: east0, true_north_first_m: north0, gsd_m }
}

/// A 2-D Gaussian draw, metres or pixels.
pub fn gaussian2(rng: &mut ChaCha8Rng, sigma: f64) -> [f64; 2] {
    [rng.sample::<f64, _>(StandardNormal) * sigma, rng.sample::<f64, _>(StandardNormal) * sigma]
}
