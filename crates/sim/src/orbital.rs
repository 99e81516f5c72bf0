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

/// An orbital stereo DTM with its errors, on the grid of [`render_orthoimage`] at `post_m`.
#[derive(Debug, Clone)]
pub struct OrbitalDtmProduct {
    /// Posts per side.
    pub n: usize,
    /// Heights, row-major from the north-west post, metres up (NaN: no height).
    pub height_m: Vec<f32>,
    /// True map easting and northing (S-frame east, north) of post (0, 0), metres.
    pub true_east_first_m: f64,
    /// See `true_east_first_m`.
    pub true_north_first_m: f64,
    /// Post spacing, metres.
    pub post_m: f64,
    /// The vertical datum's true offset (a height minus the true up of its point, before the
    /// other errors), metres.
    pub datum_offset_m: f64,
    /// The 1-σ the product states for a height relative to the others, metres.
    pub stated_sigma_m: f64,
    /// The systematic errors the product states (ripples, tilt).
    pub stated_errors: dataset::manifest::DtmErrorModel,
}

/// The mean of each `k × k` box about every post (`k` odd), NaN where the box holds a NaN or
/// leaves the grid.
fn box_mean(v: &[f64], n: usize, k: usize) -> Vec<f64> {
    let r = k / 2;
    let pass = |src: &[f64], along_rows: bool| -> Vec<f64> {
        (0..n * n)
            .into_par_iter()
            .map(|idx| {
                let (i, j) = (idx % n, idx / n);
                let c = if along_rows { i } else { j };
                if c < r || c + r >= n {
                    return f64::NAN;
                }
                let mut s = 0.0;
                for d in 0..k {
                    let cc = c + d - r;
                    s += if along_rows { src[j * n + cc] } else { src[cc * n + i] };
                }
                s / k as f64
            })
            .collect()
    };
    pass(&pass(v, true), false)
}

/// An orbital stereo DTM of `extent_m` × `extent_m` about the S-frame origin, `post_m` between
/// posts: each height the terrain's (rocks included, 2 × 2 samples per post) averaged over the
/// matcher's `footprint_m`, plus the errors of `noise`, drawn from `rng`: the matching noise
/// correlated over the footprint, jitter ripples along a track within 10° of north, a tilt, and
/// the datum's offset.
pub fn orbital_dtm(
    world: &World,
    extent_m: f64,
    post_m: f64,
    footprint_m: f64,
    noise: &crate::scenario::OrbitalDtmNoiseConfig,
    rng: &mut ChaCha8Rng,
) -> OrbitalDtmProduct {
    let n = ((extent_m / post_m).round() as usize).max(2);
    let half = 0.5 * (n as f64 - 1.0) * post_m;
    let (east0, north0) = (-half, half);
    let at = |idx: usize| (north0 - (idx / n) as f64 * post_m, east0 + (idx % n) as f64 * post_m);
    let bare: Vec<f64> = (0..n * n)
        .into_par_iter()
        .map(|idx| {
            let (north, east) = at(idx);
            let q = 0.25 * post_m;
            [(-q, -q), (q, -q), (-q, q), (q, q)]
                .iter()
                .map(|(a, b)| world.elevation_m(north + b, east + a))
                .sum::<f64>()
                / 4.0
        })
        .collect();
    let k = ((footprint_m / post_m).round() as usize).max(1) | 1;
    let smooth = box_mean(&bare, n, k);
    let white: Vec<f64> = (0..n * n).map(|_| rng.sample::<f64, _>(StandardNormal)).collect();
    // The box mean of unit noise has σ 1/k: scaled back to height_sigma_m.
    let matching: Vec<f64> = box_mean(&white, n, k).into_iter().map(|v| v * k as f64 * noise.height_sigma_m).collect();
    let track = (rng.random::<f64>() * 2.0 - 1.0) * 10f64.to_radians();
    let phase = rng.random::<f64>() * std::f64::consts::TAU;
    let tilt = gaussian2(rng, noise.tilt_sigma_mrad * 1e-3);
    let datum_offset_m = rng.sample::<f64, _>(StandardNormal) * noise.datum_sigma_m;
    let height_m = (0..n * n)
        .map(|idx| {
            let (north, east) = at(idx);
            let along = north * track.cos() + east * track.sin();
            let ripple =
                noise.ripple_amplitude_m * (std::f64::consts::TAU * along / noise.ripple_wavelength_m + phase).sin();
            let h = smooth[idx] + matching[idx] + ripple + tilt[0] * north + tilt[1] * east + datum_offset_m;
            if h.is_finite() { h as f32 } else { f32::NAN }
        })
        .collect();
    let stated_sigma_m = noise.height_sigma_m.hypot(noise.ripple_amplitude_m * std::f64::consts::FRAC_1_SQRT_2);
    // What the producer states of the systematic part: the ripples' RMS and wavelength along a
    // track it knows only as near north, and the tilt's σ.
    let stated_errors = dataset::manifest::DtmErrorModel {
        ripple_sigma_m: noise.ripple_amplitude_m * std::f64::consts::FRAC_1_SQRT_2,
        ripple_wavelength_m: noise.ripple_wavelength_m,
        track_azimuth_deg: 0.0,
        tilt_sigma_mrad: noise.tilt_sigma_mrad,
    };
    OrbitalDtmProduct {
        n,
        height_m,
        true_east_first_m: east0,
        true_north_first_m: north0,
        post_m,
        datum_offset_m,
        stated_sigma_m,
        stated_errors,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use rand::SeedableRng;

    use super::*;
    use crate::scenario::OrbitalDtmNoiseConfig;
    use crate::world::WorldConfig;

    fn world() -> World {
        let mut c = WorldConfig { extent_north_m: 300.0, extent_east_m: 300.0, ..WorldConfig::default() };
        c.rocks.outer_radius_m = 40.0;
        World::generate(&c, 77).unwrap()
    }

    /// The terrain (rocks included) under a post, averaged as `orbital_dtm` averages it.
    fn footprint_mean(w: &World, north: f64, east: f64, post: f64, k: usize) -> f64 {
        let r = (k / 2) as f64;
        let mut s = 0.0;
        for a in 0..k {
            for b in 0..k {
                let (n, e) = (north - (b as f64 - r) * post, east + (a as f64 - r) * post);
                let q = 0.25 * post;
                s += [(-q, -q), (q, -q), (-q, q), (q, q)].iter().map(|(x, y)| w.elevation_m(n + y, e + x)).sum::<f64>()
                    / 4.0;
            }
        }
        s / (k * k) as f64
    }

    #[test]
    fn an_orbital_dtm_is_the_terrain_over_its_footprint_plus_its_stated_errors() {
        let w = world();
        let zero = OrbitalDtmNoiseConfig {
            height_sigma_m: 0.0,
            ripple_amplitude_m: 0.0,
            ripple_wavelength_m: 500.0,
            tilt_sigma_mrad: 0.0,
            datum_sigma_m: 10.0,
        };
        let (extent, post, footprint) = (120.0, 1.0, 3.0);
        let d = orbital_dtm(&w, extent, post, footprint, &zero, &mut ChaCha8Rng::seed_from_u64(5));
        assert_eq!(d.n, 120);
        assert!((d.true_east_first_m + 59.5).abs() < 1e-12 && (d.true_north_first_m - 59.5).abs() < 1e-12);
        // With the datum's offset alone, every height is the footprint's mean plus the offset;
        // the border a footprint does not fit in has none.
        assert!(d.datum_offset_m.abs() > 0.0);
        assert!(d.height_m[0].is_nan() && d.height_m[d.n * d.n - 1].is_nan());
        for &(i, j) in &[(1, 1), (60, 60), (7, 100), (118, 3)] {
            let (north, east) = (d.true_north_first_m - j as f64 * post, d.true_east_first_m + i as f64 * post);
            let want = footprint_mean(&w, north, east, post, 3) + d.datum_offset_m;
            let got = f64::from(d.height_m[j * d.n + i]);
            assert!((got - want).abs() < 1e-4, "post ({i}, {j}): {got} against {want}");
        }
        // The matching noise alone: its σ as configured (±10 %), correlated between neighbours
        // (a 3-post box: 2/3 between posts one apart, none three apart).
        let noisy = OrbitalDtmNoiseConfig { height_sigma_m: 0.2, ..zero };
        let e = orbital_dtm(&w, extent, post, footprint, &noisy, &mut ChaCha8Rng::seed_from_u64(5));
        let err: Vec<f64> = (0..d.n * d.n).map(|k| f64::from(e.height_m[k]) - f64::from(d.height_m[k])).collect();
        let pairs = |lag: usize| {
            let (mut sxy, mut sxx, mut c) = (0.0, 0.0, 0);
            for j in 1..d.n - 1 {
                for i in 1..d.n - 1 - lag {
                    let (a, b) = (err[j * d.n + i], err[j * d.n + i + lag]);
                    if a.is_finite() && b.is_finite() {
                        sxy += a * b;
                        sxx += a * a;
                        c += 1;
                    }
                }
            }
            ((sxx / c as f64).sqrt(), sxy / sxx)
        };
        let (sd, rho1) = pairs(1);
        let (_, rho3) = pairs(3);
        assert!((sd - 0.2).abs() < 0.02, "matching noise σ {sd} m");
        assert!((rho1 - 2.0 / 3.0).abs() < 0.05 && rho3.abs() < 0.05, "correlation {rho1} at 1 post, {rho3} at 3");
        // The ripples alone: amplitude as configured, and the stated σ covers them.
        let rippled = OrbitalDtmNoiseConfig { ripple_amplitude_m: 0.25, ripple_wavelength_m: 60.0, ..zero };
        let r = orbital_dtm(&w, extent, post, footprint, &rippled, &mut ChaCha8Rng::seed_from_u64(5));
        let amp = (0..d.n * d.n)
            .map(|k| f64::from(r.height_m[k]) - f64::from(d.height_m[k]))
            .filter(|v| v.is_finite())
            .fold(0.0, |m: f64, v| m.max(v.abs()));
        assert!((amp - 0.25).abs() < 0.01, "ripple amplitude {amp} m");
        assert!((r.stated_sigma_m - 0.25 * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        // Same seed, same product.
        let again = orbital_dtm(&w, extent, post, footprint, &noisy, &mut ChaCha8Rng::seed_from_u64(5));
        assert!(again.height_m.iter().zip(&e.height_m).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}
