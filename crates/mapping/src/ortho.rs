//! The orthophoto from a DTM and the images that see it, and the registration that measures its
//! offset against a reference orthoimage.
//!
//! Each DTM cell with a height is the ground point `P = (north, east, −h)`. Every image whose
//! model (in the common frame) projects `P` inside the frame and whose ray from `P` to the camera
//! clears the DTM is a candidate; its score is `range / cos(off-nadir)` (nearer and more
//! nadir-looking is better), and the cell is the blend of the candidates within
//! [`OrthoConfig::blend_ratio`] of the best score, weighted by `1/score²` — so the best image
//! dominates and seams are feathered. Derivation: `docs/notes/mapping.md` §5.

use camera::{CameraModel, GrayImage};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::error::{MappingError, Result};
use crate::writers::Raster;

/// An image with its camera model in the common frame.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// The image.
    pub image: &'a GrayImage,
    /// Its model in the common frame.
    pub model: &'a CameraModel,
}

/// Options of [`orthophoto`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrthoConfig {
    /// Candidates within this factor of the best score are blended.
    pub blend_ratio: f64,
    /// A DTM height above the ray by more than this hides the point, metres.
    pub occlusion_tolerance_m: f64,
    /// Pixels from the image edge that are not used.
    pub border_px: f64,
}

impl Default for OrthoConfig {
    fn default() -> Self {
        Self { blend_ratio: 1.3, occlusion_tolerance_m: 0.03, border_px: 2.0 }
    }
}

/// Whether the segment from ground point `p` to camera `c` clears the DTM (sampled every cell).
fn visible(dtm: &Raster, p: &Vector3<f64>, c: &Vector3<f64>, tol_m: f64) -> bool {
    let g = &dtm.grid;
    let d = c - p;
    let horiz = d.x.hypot(d.y);
    let steps = (horiz / g.cell_m).ceil() as usize;
    for k in 2..steps {
        let t = k as f64 / steps as f64;
        let q = p + t * d;
        let Some((col, row)) = g.cell_of(q.x, q.y) else { return true };
        if let Some(h) = dtm.get(col, row)
            && f64::from(h) > -q.z + tol_m
        {
            return false;
        }
    }
    true
}

/// The orthophoto on the DTM's grid (NaN where the DTM has no height or no image sees the cell).
pub fn orthophoto(dtm: &Raster, views: &[View<'_>], config: &OrthoConfig) -> Result<Raster> {
    if views.is_empty() {
        return Err(MappingError::TooFew { what: "images for the orthophoto", found: 0, needed: 1 });
    }
    let g = &dtm.grid;
    let centres: Vec<Vector3<f64>> = views.iter().map(|v| v.model.centre()).collect();
    let data: Vec<f32> = (0..g.rows * g.cols)
        .into_par_iter()
        .map(|k| {
            let (col, row) = (k % g.cols, k / g.cols);
            let Some(h) = dtm.get(col, row) else { return f32::NAN };
            let (n, e) = g.cell_centre(col, row);
            let p = Vector3::new(n, e, -f64::from(h));
            let mut cands: Vec<(f64, f64)> = Vec::new();
            for (v, c) in views.iter().zip(&centres) {
                let Ok(px) = v.model.project(&p) else { continue };
                let (w, hh) = (v.image.width() as f64, v.image.height() as f64);
                let b = config.border_px;
                if !(px.x >= b && px.y >= b && px.x <= w - 1.0 - b && px.y <= hh - 1.0 - b) {
                    continue;
                }
                let to_cam = c - p;
                let range = to_cam.norm();
                // Only the side facing the camera (the model's forward direction) is seen.
                if v.model.project(&(p + 0.01 * to_cam / range)).is_err() {
                    continue;
                }
                let cos_nadir = (-to_cam.z / range).max(0.05);
                if !visible(dtm, &p, c, config.occlusion_tolerance_m) {
                    continue;
                }
                if let Some(value) = v.image.sample_bilinear(px.x, px.y) {
                    cands.push((range / cos_nadir, value));
                }
            }
            let Some(best) = cands.iter().map(|c| c.0).min_by(f64::total_cmp) else { return f32::NAN };
            let (mut sw, mut sv) = (0.0, 0.0);
            for &(score, value) in cands.iter().filter(|c| c.0 <= best * config.blend_ratio) {
                let w = 1.0 / (score * score);
                sw += w;
                sv += w * value;
            }
            (sv / sw) as f32
        })
        .collect();
    Ok(Raster { grid: g.clone(), data })
}

/// The shift `(d_col, d_row)`, pixels, that best aligns `moving` to `fixed` around `(col, row)` in a
/// `(2r+1)²` window, both on the same grid: integer search by normalised cross-correlation over
/// `± search` pixels, then a parabolic subpixel peak. `None` when the window has no texture or
/// data is missing.
pub fn register_patch(
    fixed: &GrayImage,
    moving: &Raster,
    col: usize,
    row: usize,
    r: usize,
    search: usize,
) -> Option<(f64, f64, f64)> {
    let (w, h) = (moving.grid.cols, moving.grid.rows);
    if fixed.width() != w
        || fixed.height() != h
        || col < r + search
        || row < r + search
        || col + r + search >= w
        || row + r + search >= h
    {
        return None;
    }
    let ncc = |dx: isize, dy: isize| -> Option<f64> {
        let (mut sa, mut sb, mut saa, mut sbb, mut sab, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for v in -(r as isize)..=(r as isize) {
            for u in -(r as isize)..=(r as isize) {
                let (i, j) = ((col as isize + u) as usize, (row as isize + v) as usize);
                let a = f64::from(fixed.get(i, j)?);
                let b = f64::from(moving.get((i as isize + dx) as usize, (j as isize + dy) as usize)?);
                sa += a;
                sb += b;
                saa += a * a;
                sbb += b * b;
                sab += a * b;
                n += 1.0;
            }
        }
        let va = saa - sa * sa / n;
        let vb = sbb - sb * sb / n;
        (va > 1e-12 && vb > 1e-12).then(|| (sab - sa * sb / n) / (va * vb).sqrt())
    };
    let s = search as isize;
    let mut scores = vec![f64::NAN; ((2 * s + 1) * (2 * s + 1)) as usize];
    let mut best = (f64::MIN, 0isize, 0isize);
    for dy in -s..=s {
        for dx in -s..=s {
            let c = ncc(dx, dy)?;
            scores[((dy + s) * (2 * s + 1) + dx + s) as usize] = c;
            if c > best.0 {
                best = (c, dx, dy);
            }
        }
    }
    let (c0, bx, by) = best;
    if bx.abs() == s || by.abs() == s {
        return None;
    }
    let at = |dx: isize, dy: isize| scores[((dy + s) * (2 * s + 1) + dx + s) as usize];
    let sub = |m: f64, p: f64| {
        let den = m - 2.0 * c0 + p;
        if den < 0.0 { 0.5 * (m - p) / den } else { 0.0 }
    };
    Some((bx as f64 + sub(at(bx - 1, by), at(bx + 1, by)), by as f64 + sub(at(bx, by - 1), at(bx, by + 1)), c0))
}
