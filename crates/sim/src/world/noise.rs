//! Gradient noise and fractal (fBm) sums over octaves, with the value and slope bounds the ray
//! caster needs.
//!
//! One octave is 2-D gradient ("Perlin") noise on a unit lattice with the quintic fade
//! `6t⁵ − 15t⁴ + 10t³` (C² continuous), unit gradients from a 16-direction table chosen by an
//! integer hash of the lattice point and a per-octave seed (no permutation table, so the lattice
//! is unbounded). Each octave of an [`Fbm`] is rotated and offset at random so that lattice axes
//! do not align between octaves.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Largest |value| of one octave of [`gradient_noise`]: the value is a convex combination of
/// `g·d` over the four corners with `|g·d| ≤ |d|`, whose maximum, 1/√2, is at a cell centre.
/// A margin is kept; `noise_bounds_hold` checks it.
pub(crate) const VALUE_BOUND: f64 = 0.75;
/// Largest |∇| of one octave of [`gradient_noise`] in lattice units. An exhaustive search over
/// all 16⁴ corner-gradient combinations on a 61 × 61 grid of cell positions gives 2.051; 2.2
/// keeps a 7 % margin (`noise_bounds_hold` checks 4 M random samples).
pub(crate) const GRADIENT_BOUND: f64 = 2.2;
/// RMS of one octave of [`gradient_noise`] over the plane (measured by `noise_rms_is_stated`).
pub(crate) const NOISE_RMS: f64 = 0.213;

const N_GRAD: usize = 16;

/// Unit gradient directions, `(cos, sin)` of `2π (i + 1/2) / 16`.
static GRADIENTS: [(f64, f64); N_GRAD] = {
    // `const` trigonometry is not available; the table is written out.
    [
        (0.980_785_280_403_230_4, 0.195_090_322_016_128_26),
        (0.831_469_612_302_545_2, 0.555_570_233_019_602_2),
        (0.555_570_233_019_602_2, 0.831_469_612_302_545_2),
        (0.195_090_322_016_128_26, 0.980_785_280_403_230_4),
        (-0.195_090_322_016_128_26, 0.980_785_280_403_230_4),
        (-0.555_570_233_019_602_2, 0.831_469_612_302_545_2),
        (-0.831_469_612_302_545_2, 0.555_570_233_019_602_2),
        (-0.980_785_280_403_230_4, 0.195_090_322_016_128_26),
        (-0.980_785_280_403_230_4, -0.195_090_322_016_128_26),
        (-0.831_469_612_302_545_2, -0.555_570_233_019_602_2),
        (-0.555_570_233_019_602_2, -0.831_469_612_302_545_2),
        (-0.195_090_322_016_128_26, -0.980_785_280_403_230_4),
        (0.195_090_322_016_128_26, -0.980_785_280_403_230_4),
        (0.555_570_233_019_602_2, -0.831_469_612_302_545_2),
        (0.831_469_612_302_545_2, -0.555_570_233_019_602_2),
        (0.980_785_280_403_230_4, -0.195_090_322_016_128_26),
    ]
};

#[inline]
fn hash(ix: i64, iy: i64, seed: u64) -> u64 {
    let mut h =
        seed ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 31;
    h = h.wrapping_mul(0xD6E8_FEB8_6659_FD93);
    h ^= h >> 29;
    h
}

#[inline]
fn grad(ix: i64, iy: i64, seed: u64) -> (f64, f64) {
    GRADIENTS[(hash(ix, iy, seed) >> 60) as usize & (N_GRAD - 1)]
}

#[inline]
fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

/// One octave of gradient noise at lattice coordinates `(x, y)`; zero at every lattice point,
/// |value| ≤ [`VALUE_BOUND`], |∇| ≤ [`GRADIENT_BOUND`]. Non-finite input gives a finite value.
#[inline]
pub(crate) fn gradient_noise(x: f64, y: f64, seed: u64) -> f64 {
    let xf = x.floor();
    let yf = y.floor();
    let (ix, iy) = (xf as i64, yf as i64);
    let (u, v) = (x - xf, y - yf);
    if !(u.is_finite() && v.is_finite()) {
        return 0.0;
    }
    let g00 = grad(ix, iy, seed);
    let g10 = grad(ix.wrapping_add(1), iy, seed);
    let g01 = grad(ix, iy.wrapping_add(1), seed);
    let g11 = grad(ix.wrapping_add(1), iy.wrapping_add(1), seed);
    let n00 = g00.0 * u + g00.1 * v;
    let n10 = g10.0 * (u - 1.0) + g10.1 * v;
    let n01 = g01.0 * u + g01.1 * (v - 1.0);
    let n11 = g11.0 * (u - 1.0) + g11.1 * (v - 1.0);
    let fu = fade(u);
    let fv = fade(v);
    let a = n00 + fu * (n10 - n00);
    let b = n01 + fu * (n11 - n01);
    a + fv * (b - a)
}

/// One octave of an [`Fbm`].
#[derive(Debug, Clone)]
pub(crate) struct Octave {
    /// Wavelength (lattice spacing), metres.
    pub wavelength_m: f64,
    /// Amplitude multiplying the unit noise, metres (or albedo units).
    pub amplitude: f64,
    /// Lattice frequency 1/λ times the rotation cos/sin.
    fc: f64,
    fs: f64,
    off_x: f64,
    off_y: f64,
    seed: u64,
}

impl Octave {
    #[inline]
    fn eval(&self, x: f64, y: f64) -> f64 {
        let u = self.fc * x - self.fs * y + self.off_x;
        let v = self.fs * x + self.fc * y + self.off_y;
        self.amplitude * gradient_noise(u, v, self.seed)
    }

    /// Upper bound of |value| of this octave.
    pub fn value_bound(&self) -> f64 {
        self.amplitude.abs() * VALUE_BOUND
    }

    /// Upper bound of |∇| of this octave (per metre).
    pub fn slope_bound(&self) -> f64 {
        self.amplitude.abs() * GRADIENT_BOUND / self.wavelength_m
    }
}

/// A fractal sum of octaves, coarsest first.
#[derive(Debug, Clone)]
pub(crate) struct Fbm {
    pub octaves: Vec<Octave>,
}

impl Fbm {
    /// Octaves of wavelength `max_wavelength_m / 2^i` down to `min_wavelength_m`, with
    /// amplitude `amplitude_at_1m · (λ / 1 m)^hurst` (so that the structure function grows as
    /// `L^(2H)`), random rotations, offsets and seeds drawn from `rng`.
    pub fn new(
        rng: &mut ChaCha8Rng,
        max_wavelength_m: f64,
        min_wavelength_m: f64,
        hurst: f64,
        amplitude_at_1m: f64,
    ) -> Self {
        let mut octaves = Vec::new();
        let mut lambda = max_wavelength_m;
        // Bounded by the config ranges: at most log2(20 km / 0.5 mm) ≈ 26 octaves.
        while lambda >= min_wavelength_m * (1.0 - 1e-9) && octaves.len() < 64 {
            let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let f = 1.0 / lambda;
            octaves.push(Octave {
                wavelength_m: lambda,
                amplitude: amplitude_at_1m * lambda.powf(hurst),
                fc: f * angle.cos(),
                fs: f * angle.sin(),
                off_x: rng.random_range(0.0..1024.0),
                off_y: rng.random_range(0.0..1024.0),
                seed: rng.random(),
            });
            lambda *= 0.5;
        }
        Self { octaves }
    }

    /// Multiplies every amplitude by `s`.
    pub fn scale(&mut self, s: f64) {
        for o in &mut self.octaves {
            o.amplitude *= s;
        }
    }

    /// Sum of all octaves.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> f64 {
        self.octaves.iter().map(|o| o.eval(x, y)).sum()
    }

    /// Sum of the octaves band-limited to wavelengths above `min_wavelength_m`: an octave of
    /// wavelength `λ` is weighted by `clamp(λ / min − 1, 0, 1)` (full from `2·min`, none at or
    /// below `min`), the prefilter of a pixel whose footprint is `min / 2` (its Nyquist limit).
    /// `min_wavelength_m` ≤ 0 sums every octave.
    #[inline]
    pub fn eval_band_limited(&self, x: f64, y: f64, min_wavelength_m: f64) -> f64 {
        let mut sum = 0.0;
        for o in &self.octaves {
            let w = (o.wavelength_m / min_wavelength_m - 1.0).clamp(0.0, 1.0);
            if min_wavelength_m > 0.0 && w <= 0.0 {
                break; // octaves are ordered coarsest first
            }
            let v = o.eval(x, y);
            sum += if min_wavelength_m > 0.0 { w * v } else { v };
        }
        sum
    }

    /// Sum of octaves `0..n`, octaves from `split` on multiplied by `fine_factor`.
    #[inline]
    pub fn eval_split(&self, x: f64, y: f64, n: usize, split: usize, fine_factor: f64) -> f64 {
        let n = n.min(self.octaves.len());
        let split = split.min(n);
        let coarse: f64 = self.octaves[..split].iter().map(|o| o.eval(x, y)).sum();
        if split == n {
            return coarse;
        }
        let fine: f64 = self.octaves[split..n].iter().map(|o| o.eval(x, y)).sum();
        coarse + fine_factor * fine
    }

    /// RMS of the sum over the plane (octaves are independent).
    pub fn rms(&self) -> f64 {
        NOISE_RMS * self.octaves.iter().map(|o| o.amplitude * o.amplitude).sum::<f64>().sqrt()
    }

    /// Upper bound of |value| of octaves `from..`.
    pub fn value_bound_from(&self, from: usize) -> f64 {
        self.octaves.iter().skip(from).map(Octave::value_bound).sum()
    }

    /// Upper bound of |∇| of octaves `..n`.
    pub fn slope_bound_to(&self, n: usize) -> f64 {
        self.octaves.iter().take(n).map(Octave::slope_bound).sum()
    }

    /// Number of octaves whose wavelength is at least `lambda_m`.
    pub fn count_at_least(&self, lambda_m: f64) -> usize {
        self.octaves.iter().take_while(|o| o.wavelength_m >= lambda_m * (1.0 - 1e-9)).count()
    }
}

/// A smooth indicator of where a low-frequency fBm exceeds its `1 − fraction` quantile, so
/// that about `fraction` of the plane has weight > 1/2.
#[derive(Debug, Clone)]
pub(crate) struct ThresholdMask {
    fbm: Fbm,
    threshold: f64,
    width: f64,
    /// `Some(w)`: the weight is `w` everywhere (fraction 0 or 1).
    constant: Option<f64>,
}

impl ThresholdMask {
    /// Four octaves from `wavelength_m` down, threshold from the values at `points`.
    pub fn new(rng: &mut ChaCha8Rng, wavelength_m: f64, fraction: f64, points: &[(f64, f64)]) -> Self {
        let fbm = Fbm::new(rng, wavelength_m, wavelength_m / 8.0, 1.0, 1.0);
        let width = 0.1 * fbm.rms().max(1e-12);
        let constant = if fraction <= 0.0 {
            Some(0.0)
        } else if fraction >= 1.0 {
            Some(1.0)
        } else {
            None
        };
        let mut values: Vec<f64> = points.iter().map(|&(n, e)| fbm.eval(n, e)).collect();
        values.sort_by(f64::total_cmp);
        let q = ((1.0 - fraction) * values.len() as f64) as usize;
        let threshold = values.get(q.min(values.len().saturating_sub(1))).copied().unwrap_or(0.0);
        Self { fbm, threshold, width, constant }
    }

    /// Weight in [0, 1].
    #[inline]
    pub fn weight(&self, n: f64, e: f64) -> f64 {
        self.weight_soft(n, e, 1.0)
    }

    /// Weight in [0, 1] over a transition `widen` times wider than [`ThresholdMask::weight`]'s,
    /// about the same threshold (the same 0.5 contour): a soft edge.
    #[inline]
    pub fn weight_soft(&self, n: f64, e: f64, widen: f64) -> f64 {
        match self.constant {
            Some(w) => w,
            None => {
                let w = self.width * widen.max(1.0);
                smoothstep(self.threshold - w, self.threshold + w, self.fbm.eval(n, e))
            }
        }
    }

    /// Upper bound of |∇ weight|.
    pub fn slope_bound(&self) -> f64 {
        match self.constant {
            Some(_) => 0.0,
            None => 1.5 / (2.0 * self.width) * self.fbm.slope_bound_to(usize::MAX),
        }
    }
}

/// `smoothstep` from 0 at `e0` to 1 at `e1` (C¹); its slope is at most `1.5 / (e1 − e0)`.
#[inline]
pub(crate) fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn gradient_table_is_unit() {
        for (i, g) in GRADIENTS.iter().enumerate() {
            let a = std::f64::consts::TAU * (i as f64 + 0.5) / 16.0;
            assert!((g.0 - a.cos()).abs() < 1e-15 && (g.1 - a.sin()).abs() < 1e-15, "{i}");
        }
    }

    #[test]
    fn noise_bounds_hold() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let h = 1e-6;
        let (mut vmax, mut gmax) = (0.0f64, 0.0f64);
        for _ in 0..4_000_000 {
            let x: f64 = rng.random_range(-1000.0..1000.0);
            let y: f64 = rng.random_range(-1000.0..1000.0);
            let v = gradient_noise(x, y, 99);
            let gx = (gradient_noise(x + h, y, 99) - gradient_noise(x - h, y, 99)) / (2.0 * h);
            let gy = (gradient_noise(x, y + h, 99) - gradient_noise(x, y - h, 99)) / (2.0 * h);
            vmax = vmax.max(v.abs());
            gmax = gmax.max(gx.hypot(gy));
        }
        assert!(vmax < VALUE_BOUND && vmax > 0.5, "max |n| = {vmax}");
        assert!(gmax < GRADIENT_BOUND / 1.05 && gmax > 1.0, "max |∇n| = {gmax}");
    }

    #[test]
    fn noise_rms_is_stated() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let n = 400_000;
        let mut s2 = 0.0;
        for _ in 0..n {
            let x: f64 = rng.random_range(-5000.0..5000.0);
            let y: f64 = rng.random_range(-5000.0..5000.0);
            s2 += gradient_noise(x, y, 5).powi(2);
        }
        let rms = (s2 / f64::from(n)).sqrt();
        assert!((rms / NOISE_RMS - 1.0).abs() < 0.02, "rms {rms}");
    }

    #[test]
    fn noise_is_continuous_and_finite() {
        assert!(gradient_noise(f64::NAN, 1.0, 1).is_finite());
        assert!(gradient_noise(f64::INFINITY, 1.0, 1).is_finite());
        assert!(gradient_noise(3.0, 4.0, 1).abs() < 1e-15);
        let a = gradient_noise(3.0 - 1e-9, 4.5, 2);
        let b = gradient_noise(3.0 + 1e-9, 4.5, 2);
        assert!((a - b).abs() < 1e-8);
    }

    #[test]
    fn fbm_octaves_follow_hurst() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let f = Fbm::new(&mut rng, 1024.0, 0.01, 0.75, 0.05);
        assert_eq!(f.octaves.len(), 17);
        for o in &f.octaves {
            assert!((o.amplitude - 0.05 * o.wavelength_m.powf(0.75)).abs() < 1e-12);
        }
        assert_eq!(f.count_at_least(1.0), 11);
        assert!(f.value_bound_from(0) > f.value_bound_from(5));
    }
}
