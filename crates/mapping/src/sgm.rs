//! Semi-global matching (Hirschmüller 2008) of a rectified pair on a census cost, with parabolic
//! subpixel interpolation, a uniqueness test, a left–right check and a speckle filter.
//!
//! The cost of matching left pixel `(x, y)` with right pixel `(x − d, y)` is the Hamming distance of
//! their 9 × 7 census signatures (62 bits). Eight paths are aggregated,
//! `L_r(p, d) = C(p, d) + min(L_r(p−r, d), L_r(p−r, d±1) + P1, min_k L_r(p−r, k) + P2) − min_k L_r(p−r, k)`,
//! in two sweeps over the rows (top-down: the three downward paths and left-to-right; bottom-up:
//! the three upward paths and right-to-left), each of which keeps only one row of path costs and
//! builds its row of matching costs itself (the `w·h·D` cost volume is never materialised); the
//! two sweeps run in parallel. Path costs are `u8` (`L − min ≤ 62 + P2 ≤ 254`, hence
//! [`MAX_P2`]), sixteen disparities per SSE register; their sums `u16`. Derivation and choices:
//! `docs/notes/mapping.md` §1.

use std::sync::{Condvar, Mutex, PoisonError};

use camera::GrayImage;
use rayon::prelude::*;

use crate::error::{MappingError, Result};

/// Census window width, pixels.
pub const CENSUS_WIDTH: usize = 9;
/// Census window height, pixels.
pub const CENSUS_HEIGHT: usize = 7;
/// Largest census cost (bits in a signature).
pub const CENSUS_BITS: u16 = (CENSUS_WIDTH * CENSUS_HEIGHT - 1) as u16;

/// Options of [`sgm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SgmConfig {
    /// Number of disparities searched: `0 .. num_disparities`, pixels.
    pub num_disparities: usize,
    /// Penalty of a one-pixel disparity step along a path, census bits.
    pub p1: u16,
    /// Penalty of a larger disparity jump, census bits (`P1 ≤ P2 ≤` [`MAX_P2`]).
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
/// replicated. The image is padded once, then each neighbour offset is applied to a whole row at
/// a time (independent lanes along the row, no clamping in the inner loop).
pub fn census(img: &GrayImage) -> Vec<u64> {
    let (w, h) = (img.width(), img.height());
    let data = img.data();
    let (rx, ry) = (CENSUS_WIDTH / 2, CENSUS_HEIGHT / 2);
    let pw = w + 2 * rx;
    let mut pad = vec![0f32; pw * (h + 2 * ry)];
    for (pj, prow) in pad.chunks_exact_mut(pw).enumerate() {
        let j = pj.saturating_sub(ry).min(h - 1);
        let src = &data[j * w..(j + 1) * w];
        prow[rx..rx + w].copy_from_slice(src);
        let (first, last) = (src[0], src[w - 1]);
        prow[..rx].fill(first);
        prow[rx + w..].fill(last);
    }
    let mut out = vec![0u64; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let centre = &pad[(y + ry) * pw + rx..(y + ry) * pw + rx + w];
        for dy in 0..CENSUS_HEIGHT {
            for dx in 0..CENSUS_WIDTH {
                if dx == rx && dy == ry {
                    continue;
                }
                let nb = &pad[(y + dy) * pw + dx..(y + dy) * pw + dx + w];
                for ((sig, &n), &c) in row.iter_mut().zip(nb).zip(centre) {
                    *sig = (*sig << 1) | u64::from(n < c);
                }
            }
        }
    });
    out
}

/// One row of the cost volume, `C[x·D + d]`, census bits; `x − d < 0` gets the mid cost. Built
/// inside each sweep (twice in all) rather than materialised: a row is 64 popcounts a pixel, far
/// cheaper than streaming a whole `w·h·D` volume through memory.
fn cost_row(l: &[u64], r: &[u64], nd: usize, row: &mut [u8]) {
    let mid = (CENSUS_BITS / 2) as u8;
    for (x, (c, &lx)) in row.chunks_exact_mut(nd).zip(l).enumerate() {
        let n = nd.min(x + 1);
        // Right samples x, x − 1, …, x − n + 1 for d = 0 … n − 1.
        for (v, &rx) in c[..n].iter_mut().zip(r[x + 1 - n..x + 1].iter().rev()) {
            *v = (lx ^ rx).count_ones() as u8;
        }
        c[n..].fill(mid);
    }
}

/// One path step: `out[1..=D]` ← the new path costs from `prev` (padded with `u8::MAX` at both
/// ends), added into `acc`; returns their minimum. The path costs are `u8` (each is at most
/// `62 + P2 ≤ 254`, see [`MAX_P2`]) so that sixteen disparities go in one SSE register
/// (`paddusb`, `pminub`); the sum of the paths is `u16`.
#[inline(always)]
fn step(cost: &[u8], prev: &[u8], prev_min: u8, p1: u8, p2: u8, out: &mut [u8], acc: &mut [u16]) -> u8 {
    let nd = cost.len();
    let base = prev_min.saturating_add(p2);
    let (lo, mid, hi) = (&prev[0..nd], &prev[1..nd + 1], &prev[2..nd + 2]);
    let out = &mut out[1..nd + 1];
    let acc = &mut acc[..nd];
    let mut m = u8::MAX;
    for d in 0..nd {
        let v = mid[d].min(lo[d].saturating_add(p1)).min(hi[d].saturating_add(p1)).min(base);
        let l = cost[d] + (v - prev_min);
        out[d] = l;
        acc[d] += u16::from(l);
        m = m.min(l);
    }
    m
}

/// A path's first pixel: its costs are the matching costs.
#[inline(always)]
fn start(cost: &[u8], out: &mut [u8], acc: &mut [u16]) -> u8 {
    let nd = cost.len();
    let out = &mut out[1..nd + 1];
    let acc = &mut acc[..nd];
    let mut m = u8::MAX;
    for d in 0..nd {
        let l = cost[d];
        out[d] = l;
        acc[d] += u16::from(l);
        m = m.min(l);
    }
    m
}

/// One sweep over the rows (`down`: top to bottom with the left-to-right path; otherwise bottom to
/// top with right-to-left), four paths aggregated into `acc`.
fn sweep(
    census: (&[u64], &[u64]),
    (w, h, nd): (usize, usize, usize),
    (p1, p2): (u8, u8),
    down: bool,
    mut on_row: impl FnMut(usize, &mut Vec<u16>),
) {
    let stride = nd + 2;
    let mut row_cost = vec![0u8; w * nd];
    let mut row_acc = vec![0u16; w * nd];
    let fresh = || {
        let mut v = vec![0u8; w * stride];
        for x in 0..w {
            v[x * stride] = u8::MAX;
            v[x * stride + nd + 1] = u8::MAX;
        }
        v
    };
    // Previous and current rows of the three row-to-row paths (dx = −1, 0, +1), and their minima.
    let mut prev: [Vec<u8>; 3] = [fresh(), fresh(), fresh()];
    let mut cur: [Vec<u8>; 3] = [fresh(), fresh(), fresh()];
    let mut prev_min = [vec![0u8; w], vec![0u8; w], vec![0u8; w]];
    let mut cur_min = [vec![0u8; w], vec![0u8; w], vec![0u8; w]];
    let mut horiz = [fresh_one(nd), fresh_one(nd)];
    let mut horiz_min = 0u8;
    for n in 0..h {
        let y = if down { n } else { h - 1 - n };
        cost_row(&census.0[y * w..(y + 1) * w], &census.1[y * w..(y + 1) * w], nd, &mut row_cost);
        // The callback may take the row's buffer; a fresh one replaces it.
        row_acc.clear();
        row_acc.resize(w * nd, 0);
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
        on_row(y, &mut row_acc);
        std::mem::swap(&mut prev, &mut cur);
        std::mem::swap(&mut prev_min, &mut cur_min);
    }
}

fn fresh_one(nd: usize) -> Vec<u8> {
    let mut v = vec![0u8; nd + 2];
    v[0] = u8::MAX;
    v[nd + 1] = u8::MAX;
    v
}

/// Largest P2 the `u8` path costs hold (`CENSUS_BITS + P2 ≤ 254`).
pub const MAX_P2: u16 = 254 - CENSUS_BITS;

/// Checks the pair and the penalties; the two census images.
fn prepare(left: &GrayImage, right: &GrayImage, config: &SgmConfig) -> Result<(Vec<u64>, Vec<u64>)> {
    check_pair(left, right, config.num_disparities)?;
    if config.p1 == 0 || config.p2 < config.p1 || config.p2 > MAX_P2 {
        return Err(MappingError::BadParameter {
            name: "SGM P2",
            value: f64::from(config.p2),
            range: "P1 ≤ P2 ≤ 192, P1 > 0",
        });
    }
    Ok(rayon::join(|| census(left), || census(right)))
}

/// A row of half sums handed from one sweep to the other.
type Slot = Mutex<Option<Vec<u16>>>;

/// Both sweeps on two threads, meeting in the middle: each stores its four-path sums of the
/// rows it reaches first (its half of the image), and on the other half adds its own sums to the
/// other sweep's stored row and hands the full eight-path row to `finish`, which therefore sees
/// rows `h/2 ..` from the down sweep and `.. h/2` from the up sweep. Only one `w·h·D` volume (in
/// rows) is ever held, and the winners are taken while the rows are in cache.
fn aggregate_rows<F>(census: (&[u64], &[u64]), dims: (usize, usize, usize), pen: (u8, u8), finish: F)
where
    F: Fn(usize, &[u16]) + Sync,
{
    let h = dims.1;
    let mid = h / 2;
    let slots: Vec<Slot> = (0..h).map(|_| Mutex::new(None)).collect();
    let ready = Condvar::new();
    let half = |down: bool| {
        let (slots, ready, finish) = (&slots, &ready, &finish);
        move || {
            sweep(census, dims, pen, down, |y, row| {
                let first_half = if down { y < mid } else { y >= mid };
                if first_half {
                    let mut slot = slots[y].lock().unwrap_or_else(PoisonError::into_inner);
                    *slot = Some(std::mem::take(row));
                    ready.notify_all();
                } else {
                    let mut slot = slots[y].lock().unwrap_or_else(PoisonError::into_inner);
                    let other = loop {
                        if let Some(v) = slot.take() {
                            break v;
                        }
                        slot = ready.wait(slot).unwrap_or_else(PoisonError::into_inner);
                    };
                    drop(slot);
                    for (a, b) in row.iter_mut().zip(&other) {
                        *a += b;
                    }
                    finish(y, row);
                }
            });
        }
    };
    // Two OS threads (not rayon tasks): each may wait for the other's rows, so both must run.
    std::thread::scope(|s| {
        s.spawn(half(false));
        half(true)();
    });
}

/// The aggregated cost volume `S[(y·w + x)·D + d]` over eight paths (each path cost is at most
/// `62 + P2 ≤ 254`, so eight of them stay far below `u16::MAX`).
pub fn aggregate(left: &GrayImage, right: &GrayImage, config: &SgmConfig) -> Result<Vec<u16>> {
    let (cl, cr) = prepare(left, right, config)?;
    let (w, h, nd) = (left.width(), left.height(), config.num_disparities);
    let rows: Vec<Mutex<Vec<u16>>> = (0..h).map(|_| Mutex::new(Vec::new())).collect();
    let pen = (config.p1 as u8, config.p2 as u8);
    aggregate_rows((&cl, &cr), (w, h, nd), pen, |y, row| {
        *rows[y].lock().unwrap_or_else(PoisonError::into_inner) = row.to_vec();
    });
    Ok(rows.into_iter().flat_map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner)).collect())
}

/// Winner-take-all of one row of the aggregated volume `srow` (`w × D`): the left disparity with
/// its parabolic subpixel part into `row` (NaN where not unique or failing the left–right check).
fn winners(srow: &[u16], w: usize, nd: usize, config: &SgmConfig, row: &mut [f32]) {
    let uniq = 1.0 - config.uniqueness.clamp(0.0, 0.99);
    // Right view's best (cost, disparity) at each right sample, packed `cost << 16 | d` so that the
    // smaller disparity wins ties; the same volume read along the diagonal `x_R = x − d`.
    let mut best_r = vec![u32::MAX; w];
    let mut int_l = vec![usize::MAX; w];
    for x in 0..w {
        let c = &srow[x * nd..(x + 1) * nd];
        let dmax = nd.min(x + 1);
        let c = &c[..dmax];
        let br = &mut best_r[x + 1 - dmax..x + 1];
        for (d, &v) in c.iter().enumerate() {
            let key = (u32::from(v) << 16) | d as u32;
            let slot = &mut br[dmax - 1 - d];
            *slot = (*slot).min(key);
        }
        let bc = c.iter().copied().min().unwrap_or(u16::MAX);
        let bd = c.iter().position(|&v| v == bc).unwrap_or(0);
        let below = c[..bd.saturating_sub(1)].iter().copied().min().unwrap_or(u16::MAX);
        let above = c.get(bd + 2..).map_or(u16::MAX, |s| s.iter().copied().min().unwrap_or(u16::MAX));
        let second = below.min(above);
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
        let dr = (best_r[x - d] & 0xffff) as usize;
        if (dr as f32 - d as f32).abs() > config.lr_max_diff_px {
            row[x] = f32::NAN;
        }
    }
}

/// Semi-global matching of a rectified pair: the left view's disparity with parabolic subpixel
/// interpolation, NaN where the match is not unique, fails the left–right check, or lies in a
/// speckle.
pub fn sgm(left: &GrayImage, right: &GrayImage, config: &SgmConfig) -> Result<DisparityMap> {
    let (cl, cr) = prepare(left, right, config)?;
    let (w, h, nd) = (left.width(), left.height(), config.num_disparities);
    let rows: Vec<Mutex<Vec<f32>>> = (0..h).map(|_| Mutex::new(Vec::new())).collect();
    let pen = (config.p1 as u8, config.p2 as u8);
    aggregate_rows((&cl, &cr), (w, h, nd), pen, |y, srow| {
        let mut row = vec![f32::NAN; w];
        winners(srow, w, nd, config, &mut row);
        *rows[y].lock().unwrap_or_else(PoisonError::into_inner) = row;
    });
    let data: Vec<f32> =
        rows.into_iter().flat_map(|m| m.into_inner().unwrap_or_else(PoisonError::into_inner)).collect();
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
