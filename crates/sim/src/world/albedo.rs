//! Albedo and soil classes of the surface.
//!
//! The base albedo blends soil, bright dust (infilled crater floors), bright outcrop and dark
//! sand by their smooth masks; a multi-scale texture multiplies it:
//! `A = A_base · (1 + c · T(n, e))`, `T` an fBm of unit RMS with octaves from 16 m down to
//! `texture_min_wavelength_m` (a spectrum rising slowly toward fine scales, Hurst −0.1: every
//! scale down to a few millimetres carries contrast for stereo matching, while from orbit, where
//! a pixel averages the fine octaves away, the albedo is quiet and the relief's shading shows, as
//! on Mars), `c` the texture contrast (lower on sand). Rocks use their own base albedo and the
//! same texture evaluated at a point mixed with its depth, so that their sides are textured too.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::config::{SurfaceConfig, WorldConfig};
use super::noise::{Fbm, ThresholdMask};

/// Albedo is kept within this range whatever the texture draws.
pub(crate) const ALBEDO_RANGE: (f64, f64) = (0.05, 0.5);
/// Longest texture wavelength, metres.
const TEXTURE_MAX_WAVELENGTH_M: f64 = 16.0;
/// Hurst exponent of the texture spectrum.
const TEXTURE_HURST: f64 = -0.1;
const CALIBRATION_SAMPLES: usize = 4096;

/// Masks and texture of the surface.
#[derive(Debug, Clone)]
pub(crate) struct Surface {
    cfg: SurfaceConfig,
    /// Unit-RMS texture.
    texture: Fbm,
    outcrop: ThresholdMask,
    loose: ThresholdMask,
}

/// What the soil looks like at a point, before texture.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SoilMix {
    /// Sand weight in [0, 1].
    pub sand: f64,
    /// Crater infill weight in [0, 1].
    pub infill: f64,
}

impl Surface {
    pub fn new(config: &WorldConfig, rng: &mut ChaCha8Rng) -> Self {
        let cfg = config.surface.clone();
        let mut texture = Fbm::new(
            rng,
            TEXTURE_MAX_WAVELENGTH_M.max(cfg.texture_min_wavelength_m),
            cfg.texture_min_wavelength_m,
            TEXTURE_HURST,
            1.0,
        );
        let rms = texture.rms();
        if rms > 0.0 {
            texture.scale(1.0 / rms);
        }
        let (half_n, half_e) = (0.5 * config.extent_north_m, 0.5 * config.extent_east_m);
        let points: Vec<(f64, f64)> = (0..CALIBRATION_SAMPLES)
            .map(|_| (rng.random_range(-half_n..=half_n), rng.random_range(-half_e..=half_e)))
            .collect();
        let outcrop = ThresholdMask::new(rng, 60.0, cfg.outcrop_fraction, &points);
        let loose = ThresholdMask::new(rng, 20.0, cfg.loose_fraction, &points);
        Self { cfg, texture, outcrop, loose }
    }

    /// Outcrop weight in [0, 1].
    #[inline]
    pub fn outcrop(&self, n: f64, e: f64) -> f64 {
        self.outcrop.weight(n, e)
    }

    /// Loose-soil weight in [0, 1].
    #[inline]
    pub fn loose(&self, n: f64, e: f64) -> f64 {
        self.loose.weight(n, e)
    }

    /// Albedo of the soil (no rock) at `(n, e)`.
    pub fn soil_albedo(&self, n: f64, e: f64, mix: SoilMix) -> f64 {
        self.soil_albedo_filtered(n, e, mix, 0.0)
    }

    /// Albedo of the soil averaged over a footprint of `footprint_m` (its texture band-limited
    /// to wavelengths above twice the footprint; 0: every octave).
    pub fn soil_albedo_filtered(&self, n: f64, e: f64, mix: SoilMix, footprint_m: f64) -> f64 {
        let c = &self.cfg;
        let out = self.outcrop(n, e) * (1.0 - mix.sand) * (1.0 - mix.infill);
        let mut base = c.soil_albedo;
        base += (c.outcrop_albedo - base) * out;
        base += (c.sand_albedo - base) * mix.sand * (1.0 - mix.infill);
        base += (c.dust_albedo - base) * mix.infill;
        let contrast = c.texture_contrast + (c.sand_texture_contrast - c.texture_contrast) * mix.sand;
        clamp_albedo(base * (1.0 + contrast * self.texture.eval_band_limited(n, e, 2.0 * footprint_m)))
    }

    /// Albedo of a rock of base albedo `base` at world point `p` on its surface.
    pub fn rock_albedo(&self, base: f64, p: &Vector3<f64>) -> f64 {
        self.rock_albedo_filtered(base, p, 0.0)
    }

    /// [`Surface::rock_albedo`] averaged over a footprint of `footprint_m`.
    pub fn rock_albedo_filtered(&self, base: f64, p: &Vector3<f64>, footprint_m: f64) -> f64 {
        // Fold depth into the plane coordinates so that vertical faces are textured as well.
        let t = self.texture.eval_band_limited(p.x + 0.6 * p.z, p.y - 0.8 * p.z, 2.0 * footprint_m);
        clamp_albedo(base * (1.0 + self.cfg.texture_contrast * t))
    }
}

fn clamp_albedo(a: f64) -> f64 {
    if a.is_finite() { a.clamp(ALBEDO_RANGE.0, ALBEDO_RANGE.1) } else { ALBEDO_RANGE.0 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn stats(s: &Surface, mix: SoilMix, spacing: f64) -> (f64, f64) {
        let mut v = Vec::new();
        for i in 0..200 {
            for j in 0..200 {
                v.push(s.soil_albedo(i as f64 * spacing + 0.37, j as f64 * spacing - 0.21, mix));
            }
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        (m, sd)
    }

    #[test]
    fn albedo_has_texture_at_every_scale_and_darker_sand() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut config = WorldConfig::default();
        config.surface.outcrop_fraction = 0.0;
        let s = Surface::new(&config, &mut rng);
        let soil = SoilMix { sand: 0.0, infill: 0.0 };
        let sand = SoilMix { sand: 1.0, infill: 0.0 };
        // Over metres: mean near the soil albedo, relative RMS near the contrast.
        let (m, sd) = stats(&s, soil, 0.7);
        assert!((m - 0.24).abs() < 0.02 && (0.1..=0.35).contains(&m), "mean {m}");
        assert!(sd / m > 0.05 && sd / m < 0.25, "relative sd {}", sd / m);
        // Over a 2 cm patch (1 mm spacing): still textured (stereo needs it).
        let (m1, sd1) = stats(&s, soil, 1e-4);
        assert!(sd1 / m1 > 0.01, "no centimetre texture: {}", sd1 / m1);
        // Sand: darker and texture-poor.
        let (ms, sds) = stats(&s, sand, 0.7);
        let darker = 0.5 * (config.surface.soil_albedo - config.surface.sand_albedo);
        assert!(ms < m - darker && sds / ms < sd / m, "sand {ms} ± {sds}");
        for a in [m, ms] {
            assert!((0.1..=0.35).contains(&a));
        }
    }

    #[test]
    fn masks_cover_their_fractions() {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut config = WorldConfig::default();
        config.surface.outcrop_fraction = 0.2;
        let s = Surface::new(&config, &mut rng);
        let mut r = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let (mut o, mut l) = (0, 0);
        for _ in 0..n {
            let (a, b) = (r.random_range(-1000.0..1000.0), r.random_range(-1000.0..1000.0));
            o += usize::from(s.outcrop(a, b) > 0.5);
            l += usize::from(s.loose(a, b) > 0.5);
        }
        assert!((o as f64 / n as f64 - 0.2).abs() < 0.04);
        assert!((l as f64 / n as f64 - 0.5).abs() < 0.04);
    }
}
