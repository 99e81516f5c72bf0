//! Least-squares matching (Gruen 1985, restricted to a rectified pair) that refines the subpixel
//! part of a dense disparity map.
//!
//! Around left pixel `(x, y)` a `(2r+1)²` window is fitted to the right image with an affine
//! disparity and a linear radiometry:
//! `g_L(x+u, y+v) = r₀ + r₁ · g_R(x + u − (d + a·u + b·v), y + v)`,
//! solved by Gauss–Newton with Gaussian weights. Along a rectified line only `x` is interpolated
//! (Keys cubic, with its analytic derivative). Two models:
//! - the default, three unknowns `(d, r₀, r₁)` with `a = 0` and `b` held at the SGM map's slope
//!   across the lines: every sample of a window row then shares one interpolation fraction (one
//!   set of Keys weights per row), a 5 × 5 window and one Gauss–Newton step from the SGM value —
//!   on Teddy as accurate as the full model (MAE of good pixels 0.187 against 0.184 px) at a
//!   tenth of its cost;
//! - [`LsmConfig::affine`]: all five unknowns `(d, a, b, r₀, r₁)`, iterated.
//!
//! The refined `d` replaces the SGM value only when the fit stays inside the SGM pixel (|Δd| ≤
//! [`LsmConfig::max_shift_px`]) with a positive contrast and its last update is small; otherwise
//! the SGM value stays. Derivation: `docs/notes/mapping.md` §2.
//!
//! # Conventions
//! Disparity `d = x_left − x_right`, pixels, JPL pixel centres; images as `f32` samples.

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
    /// After the last iteration the estimate is still kept when its last update is below this,
    /// pixels.
    pub final_tolerance_px: f64,
    /// Largest accepted change of the SGM disparity, pixels.
    pub max_shift_px: f64,
    /// Standard deviation of the Gaussian window weights, pixels.
    pub weight_sigma_px: f64,
    /// Estimate the disparity's slopes `a`, `b` (five unknowns); otherwise `a = 0`, `b` is held at
    /// the SGM map's local slope and only `d`, `r₀`, `r₁` are estimated.
    pub affine: bool,
}

impl Default for LsmConfig {
    fn default() -> Self {
        Self {
            half_window_px: 2,
            max_iterations: 1,
            tolerance_px: 0.01,
            final_tolerance_px: 0.75,
            max_shift_px: 0.75,
            weight_sigma_px: 2.5,
            affine: false,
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

/// The refined disparity of one pixel with the window unsheared along the line and the slope
/// across it held (three unknowns `d, r₀, r₁`), or `None` when the fit fails. All samples of a
/// window row then share one interpolation fraction, so the Keys weights are computed once per
/// row. The 3 × 3 normal equations are solved by Cholesky.
fn refine_pixel_held(
    (left, right): (&GrayImage, &GrayImage),
    (x, y): (usize, usize),
    d0: f64,
    slope_y: f64,
    weights: &[f64],
    config: &LsmConfig,
) -> Option<f64> {
    let (w, h) = (left.width(), left.height());
    let r = config.half_window_px;
    let n = 2 * r + 1;
    if x < r || y < r || x + r >= w || y + r >= h {
        return None;
    }
    let (ld, rd) = (left.data(), right.data());
    let (mut d, mut r0, mut r1) = (d0, 0.0f64, 1.0f64);
    for it in 0..config.max_iterations {
        // Sums of the normal equations: J = (r₁ g', −1, −g).
        let (mut s_aa, mut s_a, mut s_ag, mut s_w, mut s_g, mut s_gg) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut t_a, mut t_1, mut t_g) = (0.0, 0.0, 0.0);
        for (v, wrow) in weights.chunks_exact(n).enumerate() {
            let yy = y + v - r;
            // Right-image position of the row's first sample, its integer part and fraction.
            let xs = (x - r) as f64 - d - slope_y * (v as f64 - r as f64);
            let fx = xs.floor();
            if fx < 1.0 || fx + (n + 2) as f64 > w as f64 {
                return None;
            }
            let i0 = fx as usize;
            let (kw, kd) = keys(xs - fx);
            let rrow = &rd[yy * w + i0 - 1..yy * w + i0 + n + 2];
            let lrow = &ld[yy * w + x - r..yy * w + x + r + 1];
            for (k, (&gl, &wt)) in lrow.iter().zip(wrow).enumerate() {
                let s = [f64::from(rrow[k]), f64::from(rrow[k + 1]), f64::from(rrow[k + 2]), f64::from(rrow[k + 3])];
                let g = kw[0] * s[0] + kw[1] * s[1] + kw[2] * s[2] + kw[3] * s[3];
                let gx = kd[0] * s[0] + kd[1] * s[1] + kd[2] * s[2] + kd[3] * s[3];
                let e = f64::from(gl) - r0 - r1 * g;
                let ja = r1 * gx;
                let (wa, wg) = (wt * ja, wt * g);
                s_aa += wa * ja;
                s_a += wa;
                s_ag += wa * g;
                s_w += wt;
                s_g += wg;
                s_gg += wg * g;
                t_a += wa * e;
                t_1 += wt * e;
                t_g += wg * e;
            }
        }
        // N = [[s_aa, −s_a, −s_ag], [−s_a, s_w, s_g], [−s_ag, s_g, s_gg]], rhs t = (t_a, −t_1, −t_g);
        // the step solves N δ = −t (Cholesky, N = L Lᵀ).
        let delta = solve3_spd([[s_aa, -s_a, -s_ag], [-s_a, s_w, s_g], [-s_ag, s_g, s_gg]], [-t_a, t_1, t_g])?;
        d += delta[0];
        r0 += delta[1];
        r1 += delta[2];
        if (d - d0).abs() > config.max_shift_px || r1 <= 0.0 {
            return None;
        }
        if delta[0].abs() < config.tolerance_px
            || (it + 1 == config.max_iterations && delta[0].abs() < config.final_tolerance_px)
        {
            return Some(d);
        }
    }
    None
}

/// Solves `N x = b` for a symmetric positive-definite 3 × 3 `N` by Cholesky; `None` when `N` is
/// not (numerically) positive definite.
fn solve3_spd(n: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let scale = n[0][0].abs().max(n[1][1].abs()).max(n[2][2].abs()).max(1e-300);
    let eps = 1e-12 * scale;
    let q11 = n[0][0];
    if q11.is_nan() || q11 <= eps {
        return None;
    }
    let l11 = q11.sqrt();
    let (l21, l31) = (n[1][0] / l11, n[2][0] / l11);
    let q22 = n[1][1] - l21 * l21;
    if q22.is_nan() || q22 <= eps {
        return None;
    }
    let l22 = q22.sqrt();
    let l32 = (n[2][1] - l31 * l21) / l22;
    let q33 = n[2][2] - l31 * l31 - l32 * l32;
    if q33.is_nan() || q33 <= eps {
        return None;
    }
    let l33 = q33.sqrt();
    let z1 = b[0] / l11;
    let z2 = (b[1] - l21 * z1) / l22;
    let z3 = (b[2] - l31 * z1 - l32 * z2) / l33;
    let x3 = z3 / l33;
    let x2 = (z2 - l32 * x3) / l22;
    let x1 = (z1 - l21 * x2 - l31 * x3) / l11;
    (x1.is_finite() && x2.is_finite() && x3.is_finite()).then_some([x1, x2, x3])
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
    for it in 0..config.max_iterations {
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
        if delta[0].abs() < config.tolerance_px
            || (it + 1 == config.max_iterations && delta[0].abs() < config.final_tolerance_px)
        {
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
                let slope_y = grad(at(xi, yi - 2), at(xi, yi + 2));
                let fit = if config.affine {
                    let slope = (grad(at(xi - 2, yi), at(xi + 2, yi)), slope_y);
                    refine_pixel((left, right), (x, y), f64::from(d0), slope, &weights, config)
                } else {
                    refine_pixel_held((left, right), (x, y), f64::from(d0), slope_y, &weights, config)
                };
                if let Some(d) = fit {
                    *out = d as f32;
                    count += 1;
                }
            }
            count
        })
        .sum();
    refined
}
