//! Semi-global matching (Hirschmüller 2008) of a rectified pair on a census cost, with parabolic
//! subpixel interpolation, a uniqueness test, a left–right check and a speckle filter.
//!
//! The cost of matching left pixel `(x, y)` with right pixel `(x − d, y)` is the Hamming distance of
//! their 9 × 7 census signatures (62 bits). Eight paths are aggregated,
//! `L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + P1, min_k L_r(p−r, k) + P2) − min_k L_r(p−r, k)`,
//! in two sweeps over the rows (top-down: the three downward paths and left-to-right; bottom-up:
//! the three upward paths and right-to-left), each of which keeps only one row of path costs.
//! Derivation and choices: `docs/notes/mapping.md` §1.

use camera::GrayImage;
use rayon::prelude::*;

use crate::error::{MappingError, Result};

/// Census window width, pixels.
pub const CENSUS_WIDTH: usize = 9;
/// Census window height, pixels.
pub const CENSUS_HEIGHT: usize = 7;
/// Largest census cost (bits in a signature).
pub const CENSUS_BITS: u16 = (CENSUS_WIDTH * CENSUS_HEIGHT - 1) as u16;
/// Path-cost sentinel outside the disparity range (large, but far from overflowing `i16`).
const BIG: i16 = 0x3000;

/// Options of [`sgm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmConfig {
    /// Number of disparities searched: `0 .. num_disparities`, pixels.
    pub num_disparities: usize,
    /// Penalty of a one-pixel disparity step along a path, census bits.
    pub p1: u16,
    /// Penalty of a larger disparity jump, census bits.
    pub p2: u16,
    /// A match is kept only when its cost is below `(1 − uniqueness)` times the best cost at a
    /// disparity more than one pixel away (0 disables the test).
    pub uniqueness: f32,
    /// Largest accepted difference between the left and the right disparity, pixels.
    pub lr_max_diff_px: f32,
    /// Connected regions of fewer pixels than this are dropped as speckles (0 disables).
    pub speckle_max_size_px: usize,
    /// Largest disparity step inside a connected region, pixels.
    pub speckle_range_px: f32,
}

impl Default for SgmConfig {
    fn default() -> Self {
        Self {
            num_disparities: 64,
            p1: 7,
            p2: 100,
            uniqueness: 0.05,
            lr_max_diff_px: 1.0,
            speckle_max_size_px: 100,
            speckle_range_px: 2.0,
        }
    }
}

/// A dense disparity map of the left view: `x_left − x_right`, pixels; NaN where unreliable.
#[derive(Debug, Clone, PartialEq)]
pub struct DisparityMap {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Row-major disparities, pixels (NaN: no reliable match).
    pub data: Vec<f32>,
}

impl DisparityMap {
    /// The disparity at `(i, j)`, `None` outside the map or where there is no match.
    pub fn get(&self, i: usize, j: usize) -> Option<f32> {
        if i >= self.width || j >= self.height {
            return None;
        }
        let v = self.data[j * self.width + i];
        v.is_finite().then_some(v)
    }

    /// Share of pixels with a disparity.
    pub fn density(&self) -> f64 {
        let n = self.data.iter().filter(|v| v.is_finite()).count();
        n as f64 / self.data.len().max(1) as f64
    }
}

/// Checks a pair's sizes and samples and the disparity range.
pub(crate) fn check_pair(left: &GrayImage, right: &GrayImage, num_disparities: usize) -> Result<()> {
    let (w, h) = (left.width(), left.height());
    if right.width() != w || right.height() != h {
        return Err(MappingError::SizeMismatch {
            what: "right image",
            width: right.width(),
            height: right.height(),
            expected_width: w,
            expected_height: h,
        });
    }
    if w < CENSUS_WIDTH || h < CENSUS_HEIGHT {
        return Err(MappingError::TooSmall {
            what: "stereo pair",
            width: w,
            height: h,
            min_width: CENSUS_WIDTH,
            min_height: CENSUS_HEIGHT,
        });
    }
    if num_disparities < 2 || num_disparities > w || num_disparities > 1024 {
        return Err(MappingError::BadParameter {
            name: "number of disparities",
            value: num_disparities as f64,
            range: "2 ..= min(image width, 1024)",
        });
    }
    for (what, img) in [("left image", left), ("right image", right)] {
        if let Some(k) = img.data().iter().position(|v| !v.is_finite()) {
            return Err(MappingError::NonFinite { what, i: k % w, j: k / w });
        }
    }
    Ok(())
}

/// The 9 × 7 census signatures (bit set where the neighbour is darker than the centre), borders
/// replicated.
pub fn census(img: &GrayImage) -> Vec<u64> {
    let (w, h) = (img.width(), img.height());
    let data = img.data();
    let (rx, ry) = ((CENSUS_WIDTH / 2) as isize, (CENSUS_HEIGHT / 2) as isize);
    let mut out = vec![0u64; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, sig) in row.iter_mut().enumerate() {
            let c = data[y * w + x];
            let mut bits = 0u64;
            for dy in -ry..=ry {
                let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                for dx in -rx..=rx {
                    if dx == 0 && dy == 0 {
                        continue;
                    }
                    let xx = (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    bits = (bits << 1) | u64::from(data[yy * w + xx] < c);
                }
            }
            *sig = bits;
        }
    });
    out
}

/// The cost volume `C[(y·w + x)·D + d]`, census bits; `x − d < 0` gets the mid cost.
fn cost_volume(cl: &[u64], cr: &[u64], w: usize, h: usize, nd: usize) -> Vec<u8> {
    let mut cost = vec![0u8; w * h * nd];
    let mid = (CENSUS_BITS / 2) as u8;
    cost.par_chunks_mut(w * nd).enumerate().for_each(|(y, row)| {
        let (l, r) = (&cl[y * w..(y + 1) * w], &cr[y * w..(y + 1) * w]);
        for x in 0..w {
            let c = &mut row[x * nd..(x + 1) * nd];
            let lx = l[x];
            for (d, v) in c.iter_mut().enumerate() {
                *v = if d <= x { (lx ^ r[x - d]).count_ones() as u8 } else { mid };
            }
        }
    });
    cost
}

/// One path step: `out[1..=D]` ← the new path costs from `prev` (padded with [`BIG`] at both ends),
/// added into `acc`; returns their minimum. Signed 16-bit lanes, so that the minima vectorise
/// with baseline SSE2 (`pminsw`).
#[inline(always)]
fn step(cost: &[u8], prev: &[i16], prev_min: i16, p1: i16, p2: i16, out: &mut [i16], acc: &mut [i16]) -> i16 {
    let nd = cost.len();
    let base = prev_min + p2;
    let (lo, mid, hi) = (&prev[0..nd], &prev[1..nd + 1], &prev[2..nd + 2]);
    let out = &mut out[1..nd + 1];
    let acc = &mut acc[..nd];
    let mut m = i16::MAX;
    for d in 0..nd {
        let v = mid[d].min(lo[d] + p1).min(hi[d] + p1).min(base);
        let l = i16::from(cost[d]) + v - prev_min;
        out[d] = l;
        acc[d] += l;
        m = m.min(l);
    }
    m
}

/// A path's first pixel: its costs are the matching costs.
#[inline(always)]
fn start(cost: &[u8], out: &mut [i16], acc: &mut [i16]) -> i16 {
    let nd = cost.len();
    let out = &mut out[1..nd + 1];
    let acc = &mut acc[..nd];
    let mut m = i16::MAX;
    for d in 0..nd {
        let l = i16::from(cost[d]);
        out[d] = l;
        acc[d] += l;
        m = m.min(l);
    }
    m
}

/// One sweep over the rows (`down`: top to bottom with the left-to-right path; otherwise bottom to
/// top with right-to-left), four paths aggregated into `acc`.
fn sweep(cost: &[u8], (w, h, nd): (usize, usize, usize), (p1, p2): (i16, i16), down: bool, acc: &mut [i16]) {
    let stride = nd + 2;
    let fresh = || {
        let mut v = vec![0i16; w * stride];
        for x in 0..w {
            v[x * stride] = BIG;
            v[x * stride + nd + 1] = BIG;
        }
        v
    };
    // Previous and current rows of the three row-to-row paths (dx = −1, 0, +1), and their minima.
    let mut prev: [Vec<i16>; 3] = [fresh(), fresh(), fresh()];
    let mut cur: [Vec<i16>; 3] = [fresh(), fresh(), fresh()];
    let mut prev_min = [vec![0i16; w], vec![0i16; w], vec![0i16; w]];
    let mut cur_min = [vec![0i16; w], vec![0i16; w], vec![0i16; w]];
    let mut horiz = [fresh_one(nd), fresh_one(nd)];
    let mut horiz_min = 0i16;
    for n in 0..h {
        let y = if down { n } else { h - 1 - n };
        let row_cost = &cost[y * w * nd..(y + 1) * w * nd];
        let row_acc = &mut acc[y * w * nd..(y + 1) * w * nd];
        for m in 0..w {
            let x = if down { m } else { w - 1 - m };
            let c = &row_cost[x * nd..(x + 1) * nd];
            let a = &mut row_acc[x * nd..(x + 1) * nd];
            for (k, dx) in [-1isize, 0, 1].into_iter().enumerate() {
                let px = x as isize - dx;
                let out = &mut cur[k][x * stride..(x + 1) * stride];
                cur_min[k][x] = if n == 0 || px < 0 || px >= w as isize {
                    start(c, out, a)
                } else {
                    let px = px as usize;
                    step(c, &prev[k][px * stride..(px + 1) * stride], prev_min[k][px], p1, p2, out, a)
                };
            }
            let (hp, hc) = horiz.split_at_mut(1);
            horiz_min =
                if m == 0 { start(c, &mut hc[0], a) } else { step(c, &hp[0], horiz_min, p1, p2, &mut hc[0], a) };
            horiz.swap(0, 1);
        }
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

fn fresh_one(nd: usize) -> Vec<i16> {
    let mut v = vec![0i16; nd + 2];
    v[0] = BIG;
    v[nd + 1] = BIG;
    v
}

/// The aggregated cost volume `S[(y·w + x)·D + d]` over eight paths (each path cost is at most
/// `62 + P2`, so eight of them stay far below `i16::MAX` for `P2 ≤ 1000`).
pub fn aggregate(left: &GrayImage, right: &GrayImage, config: &SgmConfig) -> Result<Vec<i16>> {
    let nd = config.num_disparities;
    check_pair(left, right, nd)?;
    if config.p1 == 0 || config.p2 < config.p1 || config.p2 > 1000 {
        return Err(MappingError::BadParameter {
            name: "SGM P2",
            value: f64::from(config.p2),
            range: "P1 ≤ P2 ≤ 1000, P1 > 0",
        });
    }
    let (w, h) = (left.width(), left.height());
    let (cl, cr) = rayon::join(|| census(left), || census(right));
    let cost = cost_volume(&cl, &cr, w, h, nd);
    let (mut a, mut b) = (vec![0i16; w * h * nd], vec![0i16; w * h * nd]);
    rayon::join(
        || sweep(&cost, (w, h, nd), (config.p1 as i16, config.p2 as i16), true, &mut a),
        || sweep(&cost, (w, h, nd), (config.p1 as i16, config.p2 as i16), false, &mut b),
    );
    a.par_chunks_mut(nd * w).zip(b.par_chunks(nd * w)).for_each(|(x, y)| {
        for (u, v) in x.iter_mut().zip(y) {
            *u += v;
        }
    });
    Ok(a)
}

/// Semi-global matching of a rectified pair: the left view's disparity with parabolic subpixel
/// interpolation, NaN where the match is not unique, fails the left–right check, or lies in a
/// speckle.
pub fn sgm(left: &GrayImage, right: &GrayImage, config: &SgmConfig) -> Result<DisparityMap> {
    let nd = config.num_disparities;
    let s = aggregate(left, right, config)?;
    let (w, h) = (left.width(), left.height());
    let mut data = vec![f32::NAN; w * h];
    let uniq = 1.0 - config.uniqueness.clamp(0.0, 0.99);
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let srow = &s[y * w * nd..(y + 1) * w * nd];
        // Right view's best disparity at each right sample (the same volume, read diagonally).
        let mut best_r = vec![(i16::MAX, 0usize); w];
        let mut int_l = vec![usize::MAX; w];
        for x in 0..w {
            let c = &srow[x * nd..(x + 1) * nd];
            let dmax = nd.min(x + 1);
            let mut bd = 0usize;
            let mut bc = i16::MAX;
            for (d, &v) in c[..dmax].iter().enumerate() {
                if v < bc {
                    bc = v;
                    bd = d;
                }
                let xr = x - d;
                if v < best_r[xr].0 {
                    best_r[xr] = (v, d);
                }
            }
            let second = c[..dmax]
                .iter()
                .enumerate()
                .filter(|(d, _)| d.abs_diff(bd) > 1)
                .map(|(_, &v)| v)
                .min()
                .unwrap_or(i16::MAX);
            if f32::from(second) * uniq <= f32::from(bc) {
                continue;
            }
            int_l[x] = bd;
            let sub = if bd >= 1 && bd + 1 < dmax {
                let (cm, c0, cp) = (f32::from(c[bd - 1]), f32::from(c[bd]), f32::from(c[bd + 1]));
                let den = cm - 2.0 * c0 + cp;
                if den > 0.0 { 0.5 * (cm - cp) / den } else { 0.0 }
            } else {
                0.0
            };
            row[x] = bd as f32 + sub;
        }
        for x in 0..w {
            let d = int_l[x];
            if d == usize::MAX {
                continue;
            }
            let dr = best_r[x - d].1;
            if (dr as f32 - d as f32).abs() > config.lr_max_diff_px {
                row[x] = f32::NAN;
            }
        }
    });
    let mut map = DisparityMap { width: w, height: h, data };
    if config.speckle_max_size_px > 0 {
        remove_speckles(&mut map, config.speckle_max_size_px, config.speckle_range_px);
    }
    Ok(map)
}

/// Drops 4-connected regions (neighbours within `range_px`) of fewer than `max_size` pixels.
pub fn remove_speckles(map: &mut DisparityMap, max_size: usize, range_px: f32) {
    let (w, h) = (map.width, map.height);
    let mut label = vec![u32::MAX; w * h];
    let mut stack = Vec::new();
    let mut region = Vec::new();
    for seed in 0..w * h {
        if label[seed] != u32::MAX || !map.data[seed].is_finite() {
            continue;
        }
        label[seed] = seed as u32;
        stack.push(seed);
        region.clear();
        while let Some(p) = stack.pop() {
            region.push(p);
            let (x, y) = (p % w, p / w);
            let v = map.data[p];
            let mut visit = |q: usize| {
                if label[q] == u32::MAX && map.data[q].is_finite() && (map.data[q] - v).abs() <= range_px {
                    label[q] = seed as u32;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        if region.len() < max_size {
            for &p in &region {
                map.data[p] = f32::NAN;
            }
        }
    }
}
