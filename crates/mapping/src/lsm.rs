//! Least-squares matching (Gruen 1985, restricted to a rectified pair) that refines the subpixel
//! part of a dense disparity map.
//!
//! Around left pixel `(x, y)` a `(2r+1)²` window is fitted to the right image with an affine
//! disparity and a linear radiometry:
//! `g_L(x+u, y+v) = r₀ + r₁ · g_R(x + u − (d + a·u + b·v), y + v)`,
//! five unknowns `(d, a, b, r₀, r₁)`, solved by Gauss–Newton with Gaussian weights. Along a
//! rectified line only `x` is interpolated (Keys cubic, with its analytic derivative). The refined
//! `d` replaces the SGM value only when the fit converges inside the SGM pixel (|Δd| ≤
//! [`LsmConfig::max_shift_px`]) with a positive contrast; otherwise the SGM value stays.
//! Derivation: `docs/notes/mapping.md` §2.

use camera::GrayImage;
use nalgebra::{Matrix5, Vector5};
use rayon::prelude::*;

use crate::sgm::DisparityMap;

/// Options of [`refine`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LsmConfig {
    /// Half-size of the window, pixels (the window is `2r + 1` square).
    pub half_window_px: usize,
    /// Gauss–Newton iterations at most.
    pub max_iterations: usize,
    /// Converged when the disparity update is below this, pixels.
    pub tolerance_px: f64,
    /// Largest accepted change of the SGM disparity, pixels.
    pub max_shift_px: f64,
    /// Standard deviation of the Gaussian window weights, pixels.
    pub weight_sigma_px: f64,
    /// Estimate the disparity's slopes `a`, `b` (five unknowns); otherwise they are held at the
    /// SGM map's local slopes and only `d`, `r₀`, `r₁` are estimated.
    pub affine: bool,
}

impl Default for LsmConfig {
    fn default() -> Self {
        Self {
            half_window_px: 3,
            max_iterations: 4,
            tolerance_px: 0.01,
            max_shift_px: 0.75,
            weight_sigma_px: 2.5,
            affine: true,
        }
    }
}

/// Keys cubic (a = −½) weights and their derivatives at fraction `t ∈ [0, 1)` for the taps
/// `−1, 0, 1, 2`.
#[inline(always)]
fn keys(t: f64) -> ([f64; 4], [f64; 4]) {
    let t2 = t * t;
    let t3 = t2 * t;
    let w = [-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2];
    let dw = [-1.5 * t2 + 2.0 * t - 0.5, 4.5 * t2 - 5.0 * t, -4.5 * t2 + 4.0 * t + 0.5, 1.5 * t2 - t];
    (w, dw)
}

/// Value and derivative along the row at `x` (needs `1 ≤ ⌊x⌋ ≤ w − 3`).
#[inline(always)]
fn sample_row(row: &[f32], x: f64) -> Option<(f64, f64)> {
    let fx = x.floor();
    let i = fx as isize;
    if i < 1 || i + 2 >= row.len() as isize {
        return None;
    }
    let i = i as usize;
    let (w, dw) = keys(x - fx);
    let s = [f64::from(row[i - 1]), f64::from(row[i]), f64::from(row[i + 1]), f64::from(row[i + 2])];
    Some((
        w[0] * s[0] + w[1] * s[1] + w[2] * s[2] + w[3] * s[3],
        dw[0] * s[0] + dw[1] * s[1] + dw[2] * s[2] + dw[3] * s[3],
    ))
}

/// The refined disparity of one pixel, or `None` when the fit fails.
fn refine_pixel(
    (left, right): (&GrayImage, &GrayImage),
    (x, y): (usize, usize),
    d0: f64,
    slope: (f64, f64),
    weights: &[f64],
    config: &LsmConfig,
) -> Option<f64> {
    let (w, h) = (left.width(), left.height());
    let r = config.half_window_px;
    if x < r || y < r || x + r >= w || y + r >= h {
        return None;
    }
    let (ld, rd) = (left.data(), right.data());
    let mut p = Vector5::new(d0, slope.0, slope.1, 0.0, 1.0);
    for _ in 0..config.max_iterations {
        // Upper triangle of the normal matrix, row by row, and the right-hand side.
        let mut nn = [0.0f64; 15];
        let mut tt = [0.0f64; 5];
        let mut k = 0;
        for v in -(r as isize)..=(r as isize) {
            let yy = (y as isize + v) as usize;
            let rrow = &rd[yy * w..(yy + 1) * w];
            let lrow = &ld[yy * w..(yy + 1) * w];
            let vf = v as f64;
            let row_shift = x as f64 - p[0] - p[2] * vf;
            for u in -(r as isize)..=(r as isize) {
                let uf = u as f64;
                let gl = f64::from(lrow[(x as isize + u) as usize]);
                let xr = row_shift + uf * (1.0 - p[1]);
                let (g, gx) = sample_row(rrow, xr)?;
                let e = gl - p[3] - p[4] * g;
                let a = p[4] * gx;
                let j = [a, a * uf, a * vf, -1.0, -g];
                let wt = weights[k];
                k += 1;
                let mut q = 0;
                for i in 0..5 {
                    let wi = wt * j[i];
                    tt[i] += wi * e;
                    for jj in &j[i..] {
                        nn[q] += wi * jj;
                        q += 1;
                    }
                }
            }
        }
        let mut n = Matrix5::<f64>::zeros();
        let mut q = 0;
        for i in 0..5 {
            for jj in i..5 {
                n[(i, jj)] = nn[q];
                n[(jj, i)] = nn[q];
                q += 1;
            }
        }
        if !config.affine {
            // Hold a, b: their rows and columns become the identity with a zero right-hand side.
            for i in 1..3 {
                for jj in 0..5 {
                    n[(i, jj)] = 0.0;
                    n[(jj, i)] = 0.0;
                }
                n[(i, i)] = 1.0;
                tt[i] = 0.0;
            }
        }
        let t = Vector5::from(tt);
        let delta = -n.cholesky()?.solve(&t);
        if !delta.iter().all(|v| v.is_finite()) {
            return None;
        }
        p += delta;
        if (p[0] - d0).abs() > config.max_shift_px || p[4] <= 0.0 {
            return None;
        }
        if delta[0].abs() < config.tolerance_px {
            return Some(p[0]);
        }
    }
    None
}

/// Refines every valid disparity of `map` by least-squares matching; pixels whose fit fails keep
/// their value. Returns the number of pixels refined.
pub fn refine(left: &GrayImage, right: &GrayImage, map: &mut DisparityMap, config: &LsmConfig) -> usize {
    let (w, h) = (map.width, map.height);
    if left.width() != w || left.height() != h || right.width() != w || right.height() != h {
        return 0;
    }
    let r = config.half_window_px as isize;
    let s2 = 2.0 * config.weight_sigma_px.max(0.5).powi(2);
    let weights: Vec<f64> =
        (-r..=r).flat_map(|v| (-r..=r).map(move |u| (-((u * u + v * v) as f64) / s2).exp())).collect();
    let src = map.data.clone();
    let at = |i: isize, j: isize| -> Option<f64> {
        (i >= 0 && j >= 0 && (i as usize) < w && (j as usize) < h)
            .then(|| src[j as usize * w + i as usize])
            .filter(|v| v.is_finite())
            .map(f64::from)
    };
    let refined: usize = map
        .data
        .par_chunks_mut(w)
        .enumerate()
        .map(|(y, row)| {
            let mut count = 0;
            for (x, out) in row.iter_mut().enumerate() {
                let d0 = *out;
                if !d0.is_finite() {
                    continue;
                }
                let (xi, yi) = (x as isize, y as isize);
                // Initial disparity slopes from the SGM map (central differences where available).
                let grad = |a: Option<f64>, b: Option<f64>| match (a, b) {
                    (Some(a), Some(b)) if (a - b).abs() < 4.0 => (b - a) / 4.0,
                    _ => 0.0,
                };
                let slope = (grad(at(xi - 2, yi), at(xi + 2, yi)), grad(at(xi, yi - 2), at(xi, yi + 2)));
                if let Some(d) = refine_pixel((left, right), (x, y), f64::from(d0), slope, &weights, config) {
                    *out = d as f32;
                    count += 1;
                }
            }
            count
        })
        .sum();
    refined
}
