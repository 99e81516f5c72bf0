//! The rover's position on the orbital map, from pixels: each site's panorama orthophoto
//! registered against the dataset's orbital orthoimage (`mapping::orbital`), the way rover
//! operations place a rover on a HiRISE base map.
//!
//! Per site with a panorama:
//! 1. **Heights.** Every panorama pair matched densely (`mapping::stereo::triangulate_pair`, SGM
//!    without least-squares refinement) through the prior solution's pose of the site, out to
//!    1.5 × the largest of [`TEMPLATE_HALF_M`]; a one-level DTM of [`DTM_CELL_M`] cells.
//! 2. **Orthophoto on the orbital grid.** The orbital pixels within [`TEMPLATE_HALF_M`] (20 m,
//!    and 30 m where 20 m gives no fix) of the rover's predicted map position, each split into
//!    cells of about [`ORTHO_CELL_M`]; every cell projected on the DTM into the panorama's left
//!    images (`mapping::ortho::orthophoto`), and the cells of an orbital pixel averaged (the
//!    orbital image is an area average too).
//! 3. **Registration.** The first site is searched over three σ of the map's tie and the
//!    lander's a-priori position together (the georeference of an orbital product is off by
//!    tens to hundreds of metres); each later site about the previous fix's correction, over
//!    three times the growth of the prior's σ since then (at least 10 % of the distance) plus
//!    [`SEARCH_FLOOR_M`]. A site whose peak is weak, not distinct or no more than chance gives
//!    no fix and is named.
//!
//! A fix is the rover's horizontal position in the orbital image's map frame (its stated
//! georeference), with σ per axis the peak's own (from the correlation's noise and curvature)
//! and [`FIX_FLOOR_PX`] in quadrature. The bundle adjustment takes
//! each fix as an observation of its place's block in the map frame, whose translation is
//! adjusted (the tie's error is common to all fixes), so the fixes measure the path between
//! sites and leave the datum to the lander.
//!
//! Where the dataset has an orbital DTM co-registered with the orbital image (HiRISE DTMs are
//! made with their orthoimages), each fix also gives the rover's height in the DTM's datum
//! ([`height_fix`]), which the adjustment takes as an observation of the place's up on the map
//! frame, whose vertical translation (the datum) it then adjusts too. Truth is read only by the
//! scoring ([`score_fix`], [`score_height`]). Figures: `docs/notes/mapping.md` §11 and
//! `docs/notes/bundle.md` (last section).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use camera::GrayImage;
use dataset::manifest::{ImagePurpose, ImageRecord, OrbitalImage};
use dataset::{Dataset, Truth};
use mapping::dtm::{DtmConfig, LevelSpec, build_dtm};
use mapping::orbital::{OrbitalTemplate, PreparedOrbital, RegistrationConfig, register};
use mapping::ortho::{OrthoConfig, View, orthophoto};
use mapping::stereo::{StereoPair, TriangulateConfig, triangulate_pair};
use mapping::writers::{GridSpec, Raster};
use nalgebra::{Isometry3, Point3, Vector3};
use onboard_sapp::OnboardSolution;
use rayon::prelude::*;
use serde::Serialize;

/// Half-sizes of the orthophoto registered, metres: the first, and the larger one tried when the
/// first gives no fix (more of the far field, smeared along range, but more craters and rocks).
pub const TEMPLATE_HALF_M: [f64; 2] = [20.0, 30.0];
/// Cell of the DTM the orthophoto is projected on, metres.
pub const DTM_CELL_M: f64 = 0.25;
/// Target cell of the orthophoto before it is averaged into orbital pixels, metres.
pub const ORTHO_CELL_M: f64 = 0.1;
/// 1-σ per axis, orbital pixels, of what a fix's peak does not see and that differs from site to
/// site: the template's geometry (the prior's tilt and heading, the DTM it is projected on) and
/// its illumination against the orbital image's (rocks' shadows at the panorama's time of day
/// against the orbital image's). It is added in quadrature to the peak's own σ
/// ([`mapping::orbital::OrbitalMatch::shift_cov_px2`]). The part all fixes share (a shadow
/// offset of the same sign everywhere) is the map frame's translation, which the adjustment
/// takes up. Measured on gusev-1km seed 101 and quick 20040104: the fixes' scatter about their
/// common error is 0.05–0.09 m per axis at 0.5 m pixels, their peaks' σ 0.02–0.10 m
/// (`docs/notes/bundle.md`, seventeenth session).
pub const FIX_FLOOR_PX: f64 = 0.15;
/// 1-σ per axis of a fix whose peak gives no covariance (not a maximum in every direction),
/// orbital pixels.
pub const FIX_SIGMA_NO_PEAK_PX: f64 = 0.5;
/// Images wider than this are averaged 2 × 2 (repeatedly) before matching: heights on
/// [`DTM_CELL_M`] cells and orthophoto cells of [`ORTHO_CELL_M`] need no finer pixels, and the
/// dense matching is the stage's cost.
pub const MATCH_MAX_WIDTH_PX: usize = 512;
/// Half-width of the rover's own tracks masked out of a template, metres (the wheels run 0.58 m
/// either side of the path; the orbital image predates the tracks).
pub const TRACK_MASK_M: f64 = 1.2;
/// Added to every later site's search half-width, metres.
pub const SEARCH_FLOOR_M: f64 = 5.0;

/// One site's fix on the orbital map.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct OrbitalFix {
    /// Site id.
    pub site: u32,
    /// The panorama image whose rover pose the fix is of.
    pub image: String,
    /// The orbital image it is on.
    pub orbital_image: String,
    /// The rover's horizontal position in the map frame of the stated georeference, east and
    /// north, metres.
    pub map_en_m: [f64; 2],
    /// 1-σ per axis, metres.
    pub sigma_m: f64,
    /// The fix minus the prior's predicted map position, east and north, metres.
    pub correction_m: [f64; 2],
    /// Search half-width, metres.
    pub search_m: f64,
    /// Peak correlation, the next peak's, and the peak in σ of chance (and what chance reaches).
    pub ncc: f64,
    /// See `ncc`.
    pub second_ncc: f64,
    /// See `ncc`.
    pub z: f64,
    /// See `ncc`.
    pub z_chance: f64,
    /// Orbital pixels of the template with data.
    pub support: usize,
    /// 1-σ per axis (√ of half the trace) of the peak's position from the correlation noise alone
    /// (`mapping::orbital::OrbitalMatch::shift_cov_px2`), metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_sigma_m: Option<f64>,
    /// Half-size of the template that gave the fix, metres.
    pub template_half_m: f64,
    /// The poses its orthophoto was projected through (see [`OrbitalReport::poses`]).
    #[serde(default)]
    pub poses: String,
    /// Horizontal distance from the true position in the stated map frame, metres (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_m: Option<f64>,
    /// That error, east and north, metres (truth only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_en_m: Option<[f64; 2]>,
    /// The orbital DTM the height is on, if one covers the site ([`height_fix`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dtm: Option<String>,
    /// The rover's up in the DTM's vertical datum, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
    /// Its 1-σ, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_sigma_m: Option<f64>,
    /// The 1-σ the DTM states for its vertical datum, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub datum_sigma_m: Option<f64>,
    /// DTM posts compared.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_posts: Option<usize>,
    /// The height minus the truth (the true up plus the datum's true offset), metres (truth only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_error_m: Option<f64>,
}

/// The `orbital` section of `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct OrbitalReport {
    /// The orbital image registered against.
    pub orbital_image: String,
    /// The poses the orthophotos were projected through: `prior` (the solution the bundle
    /// adjustment starts from), `integrated adjustment` (registered again on its poses), or
    /// `prior or integrated adjustment` (per site the fix whose peak correlates better,
    /// [`OrbitalReport::merged_by_correlation`]; each fix's `poses` says which).
    pub poses: String,
    /// Its ground sample distance, metres.
    pub gsd_m: f64,
    /// Sites with a panorama tried.
    pub sites_tried: usize,
    /// The fixes.
    pub fixes: Vec<OrbitalFix>,
    /// Sites without a fix, and why.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub failures: Vec<String>,
    /// RMS of the fixes' errors, metres (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_m_rms: Option<f64>,
    /// Share of the fixes whose error lies inside their 95 % circle (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inside_95pct: Option<f64>,
    /// The fixes' mean error, east and north, metres: the part they share, which the adjustment's
    /// map frame takes up (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_mean_en_m: Option<[f64; 2]>,
    /// Share of the fixes whose error about that mean lies inside their 95 % circle, which is what
    /// their σ states (truth only, two fixes or more).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inside_95pct_about_mean: Option<f64>,
    /// The orbital DTM the heights are on, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dtm: Option<String>,
    /// RMS of the heights' errors, metres (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_error_m_rms: Option<f64>,
    /// Share of the heights whose error lies inside ±1.96 σ (truth only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height_inside_95pct: Option<f64>,
    /// Seconds.
    pub seconds: f64,
}

impl OrbitalReport {
    /// The figures against truth over the fixes (the fixes' own errors must be scored).
    fn score(&mut self) {
        for k in [
            &mut self.error_m_rms,
            &mut self.inside_95pct,
            &mut self.height_error_m_rms,
            &mut self.height_inside_95pct,
            &mut self.inside_95pct_about_mean,
        ] {
            *k = None;
        }
        self.error_mean_en_m = None;
        let errors: Vec<(f64, f64)> = self.fixes.iter().filter_map(|f| f.error_m.map(|e| (e, f.sigma_m))).collect();
        if !errors.is_empty() {
            let n = errors.len() as f64;
            self.error_m_rms = Some((errors.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt());
            // A 2-D Gaussian of σ per axis: 95 % inside 2.448 σ.
            self.inside_95pct = Some(errors.iter().filter(|e| e.0 <= 2.448 * e.1).count() as f64 / n);
        }
        let vectors: Vec<([f64; 2], f64)> =
            self.fixes.iter().filter_map(|f| Some((f.error_en_m?, f.sigma_m))).collect();
        if !vectors.is_empty() {
            let n = vectors.len() as f64;
            let mean = [0, 1].map(|a| vectors.iter().map(|v| v.0[a]).sum::<f64>() / n);
            self.error_mean_en_m = Some(mean);
            if vectors.len() >= 2 {
                // About an estimated mean, each error's variance shrinks by (n − 1) / n.
                let shrink = ((n - 1.0) / n).sqrt();
                let inside = vectors
                    .iter()
                    .filter(|(e, s)| (e[0] - mean[0]).hypot(e[1] - mean[1]) <= 2.448 * s * shrink)
                    .count();
                self.inside_95pct_about_mean = Some(inside as f64 / n);
            }
        }
        let heights: Vec<(f64, f64)> =
            self.fixes.iter().filter_map(|f| Some((f.height_error_m?, f.height_sigma_m?))).collect();
        if !heights.is_empty() {
            let n = heights.len() as f64;
            self.height_error_m_rms = Some((heights.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt());
            self.height_inside_95pct = Some(heights.iter().filter(|e| e.0.abs() <= 1.96 * e.1).count() as f64 / n);
        }
    }

    /// Per site, the fix of `self` (the first registration) or of `again` (a registration on
    /// other poses) whose peak correlates better: the template that fits the orbital image
    /// better was projected through the better poses. Sites fixed by one of them only keep that
    /// fix. The result keeps `again`'s failures of sites without a fix in either.
    #[must_use]
    pub fn merged_by_correlation(&self, again: &OrbitalReport) -> OrbitalReport {
        let mut out = again.clone();
        out.poses = format!("{} or {}", self.poses, again.poses);
        let mut fixes: BTreeMap<u32, OrbitalFix> = self.fixes.iter().map(|f| (f.site, f.clone())).collect();
        for f in &again.fixes {
            match fixes.get(&f.site) {
                Some(old) if old.ncc >= f.ncc => {}
                _ => {
                    fixes.insert(f.site, f.clone());
                }
            }
        }
        out.fixes = fixes.into_values().collect();
        out.failures.retain(|e| !out.fixes.iter().any(|f| e.starts_with(&format!("site {}:", f.site))));
        out.seconds += self.seconds;
        out.score();
        out
    }
}

/// The orbital image to register against: the finest one.
fn finest_orbital(ds: &Dataset) -> Option<&OrbitalImage> {
    ds.manifest.orbital_images.iter().min_by(|a, b| a.georeference.gsd_m.total_cmp(&b.georeference.gsd_m))
}

/// The image averaged over 2 × 2 blocks (its model is `rescaled(0.5, 0.5)` in the JPL convention).
fn halve(g: &GrayImage) -> Result<GrayImage> {
    let (w, h) = (g.width() / 2, g.height() / 2);
    let mut v = Vec::with_capacity(w * h);
    for j in 0..h {
        for i in 0..w {
            let s: f32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                .iter()
                .map(|&(di, dj)| g.get(2 * i + di, 2 * j + dj).unwrap_or(f32::NAN))
                .sum();
            v.push(0.25 * s);
        }
    }
    Ok(GrayImage::from_vec(w, h, v)?)
}

/// The image divided by its median (each image of a panorama has its own exposure: without this
/// the orthophoto steps in brightness at every seam, and the high-pass makes each step a line).
fn normalised(g: &GrayImage) -> Result<GrayImage> {
    let (w, h) = (g.width(), g.height());
    let mut v: Vec<f32> =
        (0..w * h).filter_map(|k| g.get(k % w, k / w)).filter(|x| x.is_finite() && *x > 0.0).collect();
    if v.is_empty() {
        return Ok(g.clone());
    }
    let mid = v.len() / 2;
    let med = *v.select_nth_unstable_by(mid, f32::total_cmp).1;
    let data = (0..w * h).map(|k| g.get(k % w, k / w).unwrap_or(f32::NAN) / med).collect();
    Ok(GrayImage::from_vec(w, h, data)?)
}

/// A site's panorama pairs with their models in S through the prior's poses, and the rover pose.
fn site_pairs(
    ds: &Dataset,
    prior: &OnboardSolution,
    lefts: &[&ImageRecord],
) -> Result<(Vec<StereoPair>, String, Isometry3<f64>)> {
    let by_id: BTreeMap<&str, &ImageRecord> = ds.manifest.images.iter().map(|i| (i.id.as_str(), i)).collect();
    let mut pairs = Vec::new();
    let mut rover = None;
    for l in lefts {
        let Some(r) = l.stereo_partner.as_deref().and_then(|p| by_id.get(p)) else { continue };
        let (Some(pl), Some(pr)) = (prior.image_poses.get(&l.id), prior.image_poses.get(&r.id)) else { continue };
        // The image and its model, halved until it is at most MATCH_MAX_WIDTH_PX wide.
        let read = |img: &ImageRecord| -> Result<(GrayImage, camera::CameraModel)> {
            let mut g = mapping::raster::read_gray(&ds.path(&img.file)).with_context(|| format!("image {}", img.id))?;
            let mut m = img.model_rover;
            while g.width() > MATCH_MAX_WIDTH_PX && g.width() >= 2 && g.height() >= 2 {
                g = halve(&g)?;
                m = m.rescaled(0.5, 0.5);
            }
            Ok((normalised(&g)?, m))
        };
        rover.get_or_insert((l.id.clone(), pl.t_s_rover.iso));
        let ((li, lm), (ri, rm)) = (read(l)?, read(r)?);
        pairs.push(StereoPair {
            name: l.id.clone(),
            left: Some(li),
            right: Some(ri),
            left_model: lm.transformed(&pl.t_s_rover.iso),
            right_model: rm.transformed(&pr.t_s_rover.iso),
            rectified: false,
        });
    }
    let Some((image, pose)) = rover else { bail!("no panorama pair with a prior pose") };
    Ok((pairs, image, pose))
}

/// The site's DTM for its templates: every pair matched out to 1.5 × the largest half-size.
fn site_dtm(pairs: &[StereoPair], rover_s: &Vector3<f64>) -> Result<mapping::dtm::Dtm> {
    let half = TEMPLATE_HALF_M.iter().copied().fold(0.0, f64::max);
    // Every match is kept (no correlation check): on quick 20040104 / 7 / 11 a first version of
    // the check (the floor alone) moved the fixes' RMS from 0.163 / 0.172 / 0.146 to
    // 0.185 / 0.163 / 0.158 m (docs/notes/mapping.md §12).
    let tc = TriangulateConfig {
        max_range_m: 1.5 * half,
        dense: mapping::disparity::DenseConfig { lsm: None, ..Default::default() },
        min_ncc: None,
        // Nothing here reads the calibration check.
        vertical_parallax: mapping::stereo::ParallaxMode::Off,
        ..TriangulateConfig::default()
    };
    let clouds: Vec<Vec<Vector3<f64>>> = pairs
        .par_iter()
        .map(|p| triangulate_pair(p, &tc).map(|t| t.points.iter().map(|q| q.p).collect()))
        .collect::<Result<_, _>>()?;
    let points: Vec<Vector3<f64>> = clouds.into_iter().flatten().collect();
    let dc = DtmConfig {
        levels: vec![LevelSpec { cell_m: DTM_CELL_M, outer_range_m: half * std::f64::consts::SQRT_2 + 1.0 }],
        max_edge_cells: 6.0,
        min_points_per_bin: 1,
    };
    Ok(build_dtm(&points, (rover_s.x, rover_s.y), "S frame", &dc)?)
}

/// The site's orthophoto on the orbital grid, `half_m` about the rover's predicted map position.
fn template(
    dtm: &mapping::dtm::Dtm,
    pairs: &[StereoPair],
    rover_s: &Vector3<f64>,
    orbital: &OrbitalImage,
    t_s_map: &Isometry3<f64>,
    half_m: f64,
    path: &[Vector3<f64>],
) -> Result<OrbitalTemplate> {
    let g = &orbital.georeference;
    let pm = t_s_map.inverse() * Point3::from(*rover_s);
    let n = (2.0 * half_m / g.gsd_m).round().max(1.0) as usize;
    let sample0 = ((pm.x - g.easting_of_first_pixel_m) / g.gsd_m - 0.5 * n as f64).round() as i64;
    let line0 = ((g.northing_of_first_pixel_m - pm.y) / g.gsd_m - 0.5 * n as f64).round() as i64;
    let sub = (g.gsd_m / ORTHO_CELL_M).round().max(1.0) as usize;
    // The S grid whose sub × sub blocks are the orbital pixels (the map's rotation in S, ~10⁻⁵
    // rad over a landing site, is left out: under a millimetre across the template).
    let corner = t_s_map
        * Point3::new(
            g.easting_of_first_pixel_m + (sample0 as f64 - 0.5) * g.gsd_m,
            g.northing_of_first_pixel_m - (line0 as f64 - 0.5) * g.gsd_m,
            0.0,
        );
    let grid = GridSpec {
        east_min_m: corner.y,
        north_max_m: corner.x,
        cell_m: g.gsd_m / sub as f64,
        cols: n * sub,
        rows: n * sub,
        frame: "S frame".into(),
    };
    let heights: Vec<f32> = (0..grid.rows * grid.cols)
        .map(|k| {
            let (nn, ee) = grid.cell_centre(k % grid.cols, k / grid.cols);
            dtm.height_at(nn, ee).map_or(f32::NAN, |h| h as f32)
        })
        .collect();
    let views: Vec<View<'_>> =
        pairs.iter().filter_map(|p| p.left.as_ref().map(|image| View { image, model: &p.left_model })).collect();
    let mut ortho = orthophoto(&Raster { grid: grid.clone(), data: heights }, &views, &OrthoConfig::default())?;
    // The rover's tracks (its path so far, every cell within TRACK_MASK_M of it) are no data.
    let r = (TRACK_MASK_M / grid.cell_m).ceil() as i64;
    for p in path {
        let col = ((p.y - grid.east_min_m) / grid.cell_m).floor() as i64;
        let row = ((grid.north_max_m - p.x) / grid.cell_m).floor() as i64;
        for dr in -r..=r {
            for dc in -r..=r {
                let (c, rr) = (col + dc, row + dr);
                if c < 0 || rr < 0 || c >= grid.cols as i64 || rr >= grid.rows as i64 {
                    continue;
                }
                let (nn, ee) = grid.cell_centre(c as usize, rr as usize);
                if (nn - p.x).hypot(ee - p.y) <= TRACK_MASK_M {
                    ortho.data[rr as usize * grid.cols + c as usize] = f32::NAN;
                }
            }
        }
    }
    let fine = mapping::orbital::Plane {
        cols: grid.cols,
        rows: grid.rows,
        data: ortho.data.iter().map(|&v| f64::from(v)).collect(),
    };
    let data = mapping::orbital::block_mean(&fine, sub).data;
    Ok(OrbitalTemplate { sample0, line0, cols: n, rows: n, data })
}

/// The quick-look of a registration (see [`run`]).
fn quicklook(path: &Path, t: &OrbitalTemplate, orbital: &PreparedOrbital, shift: [i64; 2]) -> Result<()> {
    const ZOOM: usize = 4;
    let hp = mapping::orbital::high_pass(&t.data, t.cols, t.rows, orbital.config.high_pass_radius_px);
    let o = &orbital.fine;
    let at = |i: usize, j: usize| -> f64 {
        let (x, y) = (t.sample0 + i as i64 + shift[0], t.line0 + j as i64 + shift[1]);
        match (usize::try_from(x), usize::try_from(y)) {
            (Ok(x), Ok(y)) if x < o.cols && y < o.rows => o.data[y * o.cols + x],
            _ => f64::NAN,
        }
    };
    // Each half scaled by its own spread (±2.5 σ to black and white; no data black).
    let scale = |v: &[f64]| {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        let sd = (f.iter().map(|x| x * x).sum::<f64>() / f.len().max(1) as f64).sqrt().max(1e-9);
        move |x: f64| if x.is_finite() { (127.5 + 127.5 * (x / (2.5 * sd)).clamp(-1.0, 1.0)).round() as u8 } else { 0 }
    };
    let orb: Vec<f64> = (0..t.rows * t.cols).map(|k| at(k % t.cols, k / t.cols)).collect();
    let (st, so) = (scale(&hp), scale(&orb));
    let gap = 4;
    let w = (2 * t.cols) * ZOOM + gap;
    let h = t.rows * ZOOM;
    let mut px = vec![255u8; w * h];
    for y in 0..h {
        for x in 0..t.cols * ZOOM {
            let k = (y / ZOOM) * t.cols + x / ZOOM;
            px[y * w + x] = st(hp[k]);
            px[y * w + t.cols * ZOOM + gap + x] = so(orb[k]);
        }
    }
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    mapping::writers::write_png8(path, w, h, 1, &px)?;
    Ok(())
}

/// Nearest and farthest distance from the rover of the DTM posts a height is compared on, metres:
/// beyond the rover's own footprint and shadow, within the range where the site's DTM is good to
/// centimetres.
pub const HEIGHT_RING_M: [f64; 2] = [3.0, 15.0];
/// Fewest posts a height needs.
pub const HEIGHT_MIN_POSTS: usize = 30;

/// The rover's up in an orbital DTM's vertical datum, from the site's own DTM (`site`, heights in
/// the prior's S frame) and the horizontal fix `map_en_m` of the rover at `rover_s`: for every
/// post within [`HEIGHT_RING_M`] of the fix, the orbital height less the site DTM's mean height
/// over the post's cell above the rover's (4 × 4 samples, 12 needed); the median of those.
/// Its σ: the DTM's stated σ (its errors are correlated over far more than a site) and the
/// median's own, from the spread and a post's footprint of 3 × 3 posts. `None` with fewer than
/// [`HEIGHT_MIN_POSTS`] posts.
///
/// The map's axes are taken as the S frame's east and north (the map's rotation in S, ~10⁻⁵ rad
/// over a landing site, moves a post by under a millimetre here).
pub fn height_fix(
    site: &mapping::dtm::Dtm,
    rover_s: &Vector3<f64>,
    map_en_m: [f64; 2],
    grid: &dataset::orbital_dtm::OrbitalDtmGrid,
    vertical_sigma_m: f64,
) -> Option<(f64, f64, usize)> {
    let g = &grid.georeference;
    let post = g.gsd_m;
    let reach = (HEIGHT_RING_M[1] / post).ceil() as i64 + 1;
    let (x, y) =
        ((map_en_m[0] - g.easting_of_first_pixel_m) / post, (g.northing_of_first_pixel_m - map_en_m[1]) / post);
    let (x0, y0) = (x.round() as i64, y.round() as i64);
    let rover_up = -rover_s.z;
    let mut d = Vec::new();
    for j in (y0 - reach)..=(y0 + reach) {
        for i in (x0 - reach)..=(x0 + reach) {
            if i < 0 || j < 0 || i as usize >= grid.width || j as usize >= grid.height {
                continue;
            }
            let [e, n] = g.map_of_pixel(i as f64, j as f64);
            let (de, dn) = (e - map_en_m[0], n - map_en_m[1]);
            let r = de.hypot(dn);
            if !(HEIGHT_RING_M[0]..=HEIGHT_RING_M[1]).contains(&r) {
                continue;
            }
            let h_orb = f64::from(grid.height_m[j as usize * grid.width + i as usize]);
            if !h_orb.is_finite() {
                continue;
            }
            let (mut sum, mut k) = (0.0, 0);
            for a in 0..4 {
                for b in 0..4 {
                    let (oe, on) = ((a as f64 - 1.5) * 0.25 * post, (b as f64 - 1.5) * 0.25 * post);
                    if let Some(h) = site.height_at(rover_s.x + dn + on, rover_s.y + de + oe) {
                        sum += h;
                        k += 1;
                    }
                }
            }
            if k >= 12 {
                d.push(h_orb - (sum / f64::from(k) - rover_up));
            }
        }
    }
    if d.len() < HEIGHT_MIN_POSTS {
        return None;
    }
    let mid = d.len() / 2;
    let med = *d.select_nth_unstable_by(mid, f64::total_cmp).1;
    let mut dev: Vec<f64> = d.iter().map(|v| (v - med).abs()).collect();
    let mad = *dev.select_nth_unstable_by(mid, f64::total_cmp).1;
    // The median of n values of spread σ has σ·√(π/2n); neighbouring posts share a footprint.
    let independent = (d.len() as f64 / 9.0).max(1.0);
    let own = 1.4826 * mad * (std::f64::consts::FRAC_PI_2 / independent).sqrt();
    Some((med, vertical_sigma_m.hypot(own), d.len()))
}

/// A height's error against truth: the true up of the rover plus the DTM datum's true offset.
fn score_height(fix: &OrbitalFix, t_s_rover_true: Option<Vector3<f64>>, truth: &Truth) -> Option<f64> {
    let offset = truth.summary.as_ref()?.orbital_dtm_datum_offset_m.get(fix.dtm.as_ref()?)?;
    Some(fix.height_m? - (-t_s_rover_true?.z + offset))
}

/// A fix's error against truth: the true rover position in the stated map frame is its true
/// position east and north of the true lander (the map's origin in the simulator) plus the
/// georeference's true error.
fn score_fix(fix: &OrbitalFix, t_s_rover_true: Option<Vector3<f64>>, truth: &Truth) -> Option<[f64; 2]> {
    let s = truth.summary.as_ref()?;
    let p = t_s_rover_true?;
    let tie = s.orbital_georeference_error_en_m;
    let (e, n) = (p.y + tie[0], p.x + tie[1]);
    Some([fix.map_en_m[0] - e, fix.map_en_m[1] - n])
}

/// Registers every site's panorama against the finest orbital image, on the poses of `prior`;
/// with `out_dir`, writes a quick-look per site, `orbital/site_NNNN.png`: the high-passed template
/// (left) beside the high-passed orbital image where the fix puts it (right; at the prediction
/// when there is no fix), 4 × enlarged.
///
/// # Errors
/// When the dataset has no orbital image or no panorama, or the orbital image cannot be read.
pub fn run(
    ds: &Dataset,
    prior: &OnboardSolution,
    truth: Option<&Truth>,
    out_dir: Option<&Path>,
) -> Result<OrbitalReport> {
    let t0 = Instant::now();
    let Some(orbital) = finest_orbital(ds) else { bail!("the dataset has no orbital image") };
    let g = &orbital.georeference;
    // A template is 2·half / gsd pixels across: finer than 2 cm an orbital pixel is not what this
    // stage is for (and the template would not fit in memory).
    if !(g.gsd_m.is_finite() && g.gsd_m >= 0.02) {
        bail!("orbital image {}: ground sample distance {} m (at least 0.02 m needed)", orbital.id, g.gsd_m);
    }
    let t_s_map = crate::stages::ba::georeferenced_map_frame(ds, &orbital.id)?;
    let img =
        mapping::raster::read_gray(&ds.path(&orbital.file)).with_context(|| format!("orbital image {}", orbital.id))?;
    let (w, h) = (img.width(), img.height());
    let values: Vec<f64> = (0..w * h).map(|k| img.get(k % w, k / w).map_or(f64::NAN, f64::from)).collect();
    let config = RegistrationConfig::default();
    let prepared = PreparedOrbital::new(w, h, &values, &config)?;
    // The orbital DTM co-registered with the image, for the heights.
    let dtm_orb = match ds.manifest.orbital_dtms.iter().find(|d| d.orthoimage.as_deref() == Some(orbital.id.as_str())) {
        Some(rec) => Some((
            rec,
            dataset::orbital_dtm::OrbitalDtmGrid::read(&ds.path(&rec.file), rec)
                .with_context(|| format!("orbital DTM {}", rec.id))?,
        )),
        None => None,
    };
    let mut sites: BTreeMap<u32, Vec<&ImageRecord>> = BTreeMap::new();
    for i in ds.manifest.images.iter().filter(|i| i.purpose == ImagePurpose::Panorama && i.stereo_partner.is_some()) {
        let left = i.camera.contains("left")
            || !i.camera.contains("right") && i.stereo_partner.as_deref().is_some_and(|p| p > i.id.as_str());
        if left {
            sites.entry(i.site).or_default().push(i);
        }
    }
    if sites.is_empty() {
        bail!("the dataset has no panorama stereo pair");
    }
    let true_pose = |image: &str| {
        truth?.image_poses.iter().find(|p| p.image == image).map(|p| p.t_s_rover.to_isometry().translation.vector)
    };
    let mut report = OrbitalReport {
        orbital_image: orbital.id.clone(),
        poses: "prior".to_string(),
        gsd_m: g.gsd_m,
        sites_tried: sites.len(),
        ..Default::default()
    };
    // The prior's horizontal position variance (trace) at an image.
    let cov_at = |image: &str| {
        prior.image_poses.get(image).map_or(0.0, |p| p.position_cov_s_m2.fixed_view::<2, 2>(0, 0).trace())
    };
    // The latest fix: its correction (map east, north), the prior's position σ² and position there.
    let mut last: Option<([f64; 2], f64, Vector3<f64>)> = None;
    for (site, lefts) in &sites {
        let mut drawn: Option<(OrbitalTemplate, [i64; 2])> = None;
        let mut attempt = || -> Result<(OrbitalFix, Vector3<f64>)> {
            let (pairs, image, pose) = site_pairs(ds, prior, lefts)?;
            let rover = pose.translation.vector;
            let cov = cov_at(&image);
            let (centre_m, search_m) = match &last {
                None => (
                    [0.0, 0.0],
                    3.0 * (g.sigma_m.powi(2) + ds.manifest.landing_site.lander_sigma_m.powi(2) + cov).sqrt(),
                ),
                Some((corr, cov0, p0)) => {
                    let growth = (cov - cov0).max(0.0).sqrt().max(0.1 * (rover - p0).xy().norm());
                    (*corr, 3.0 * growth + SEARCH_FLOOR_M)
                }
            };
            let dtm = site_dtm(&pairs, &rover)?;
            let mut tried = Vec::new();
            // The prior's path before the panorama, near the rover, every 0.25 m.
            let t_image = lefts.iter().find(|l| l.id == image).map_or(f64::INFINITY, |l| l.tdb_s);
            let reach = TEMPLATE_HALF_M.iter().copied().fold(0.0, f64::max) * std::f64::consts::SQRT_2 + TRACK_MASK_M;
            let mut path: Vec<Vector3<f64>> = Vec::new();
            for smp in prior.samples.iter().filter(|x| x.tdb_s <= t_image) {
                let p = smp.pose.t_s_rover.iso.translation.vector;
                if (p - rover).xy().norm() <= reach
                    && path.last().is_none_or(|q: &Vector3<f64>| (p - q).xy().norm() >= 0.25)
                {
                    path.push(p);
                }
            }
            for half_m in TEMPLATE_HALF_M {
                let t = template(&dtm, &pairs, &rover, orbital, &t_s_map, half_m, &path)?;
                // The search window, cut to the shifts that keep the template on the image whole
                // (a georeference off by hundreds of metres can put the prediction off the image).
                let half = (search_m / g.gsd_m).ceil() as i64;
                let want = [(centre_m[0] / g.gsd_m).round() as i64, (-centre_m[1] / g.gsd_m).round() as i64];
                let on_image = [
                    (-t.sample0, w as i64 - t.cols as i64 - t.sample0),
                    (-t.line0, h as i64 - t.rows as i64 - t.line0),
                ];
                let mut centre_px = [0i64; 2];
                let mut search_px = 0i64;
                for a in 0..2 {
                    let (lo, hi) = ((want[a] - half).max(on_image[a].0), (want[a] + half).min(on_image[a].1));
                    if lo > hi {
                        bail!(
                            "the search (±{search_m:.0} m about the prediction) lies off the orbital image {}",
                            orbital.id
                        );
                    }
                    centre_px[a] = (lo + hi).div_euclid(2);
                    search_px = search_px.max(hi - centre_px[a] + 1).max(centre_px[a] - lo + 1);
                }
                let search_px = search_px as usize;
                let m = match register(&t, &prepared, centre_px, search_px) {
                    Ok(m) => m,
                    Err(e) => {
                        tried.push(format!("±{half_m:.0} m: {e}"));
                        drawn = Some((t, centre_px));
                        continue;
                    }
                };
                drawn = Some((t, [m.shift_px[0].round() as i64, m.shift_px[1].round() as i64]));
                let correction_m = [m.shift_px[0] * g.gsd_m, -m.shift_px[1] * g.gsd_m];
                let pm = t_s_map.inverse() * Point3::from(rover);
                let map_en_m = [pm.x + correction_m[0], pm.y + correction_m[1]];
                let height = dtm_orb.as_ref().and_then(|(rec, grid)| {
                    height_fix(&dtm, &rover, map_en_m, grid, rec.vertical_sigma_m).map(|hf| (*rec, hf))
                });
                let fix = OrbitalFix {
                    site: *site,
                    image,
                    orbital_image: orbital.id.clone(),
                    map_en_m,
                    sigma_m: m.shift_cov_px2.map_or(FIX_SIGMA_NO_PEAK_PX, |c| {
                        (0.5 * (c[0][0] + c[1][1]) + FIX_FLOOR_PX * FIX_FLOOR_PX).sqrt()
                    }) * g.gsd_m,
                    correction_m,
                    search_m,
                    ncc: m.ncc,
                    second_ncc: m.second_ncc,
                    z: m.z,
                    z_chance: m.z_chance,
                    support: m.support,
                    peak_sigma_m: m.shift_cov_px2.map(|c| (0.5 * (c[0][0] + c[1][1])).sqrt() * g.gsd_m),
                    template_half_m: half_m,
                    poses: "prior".to_string(),
                    error_m: None,
                    error_en_m: None,
                    dtm: height.map(|(rec, _)| rec.id.clone()),
                    height_m: height.map(|(_, hf)| hf.0),
                    height_sigma_m: height.map(|(_, hf)| hf.1),
                    datum_sigma_m: height.map(|(rec, _)| rec.datum_sigma_m),
                    height_posts: height.map(|(_, hf)| hf.2),
                    height_error_m: None,
                };
                return Ok((fix, rover));
            }
            bail!("{}", tried.join("; "))
        };
        let result = attempt();
        if let (Some(dir), Some((t, shift))) = (out_dir, &drawn)
            && let Err(e) = quicklook(&dir.join(format!("orbital/site_{site:04}.png")), t, &prepared, *shift)
        {
            report.failures.push(format!("site {site}: quick-look not written: {e:#}"));
        }
        match result {
            Ok((mut fix, rover)) => {
                last = Some((fix.correction_m, cov_at(&fix.image), rover));
                if let Some(t) = truth {
                    fix.error_en_m = score_fix(&fix, true_pose(&fix.image), t);
                    fix.error_m = fix.error_en_m.map(|e| e[0].hypot(e[1]));
                    fix.height_error_m = score_height(&fix, true_pose(&fix.image), t);
                }
                report.fixes.push(fix);
            }
            Err(e) => report.failures.push(format!("site {site}: {e:#}")),
        }
    }
    report.dtm = dtm_orb.as_ref().map(|(rec, _)| rec.id.clone());
    report.score();
    report.seconds = t0.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use dataset::manifest::Georeference;
    use dataset::orbital_dtm::OrbitalDtmGrid;

    use super::*;

    /// A rolling slope, metres up at S (north, east).
    fn surface(n: f64, e: f64) -> f64 {
        0.03 * n - 0.02 * e + 0.1 * (0.5 * n).sin() * (0.3 * e).cos()
    }

    /// The site's DTM of [`surface`] about `(n0, e0)` out to `reach` metres, as `site_dtm` builds
    /// it (0.25 m cells) from points every 0.2 m.
    fn site(n0: f64, e0: f64, reach: f64) -> mapping::dtm::Dtm {
        let k = (reach / 0.2) as i64;
        let points: Vec<Vector3<f64>> = (-k..=k)
            .flat_map(|a| (-k..=k).map(move |b| (n0 + a as f64 * 0.2, e0 + b as f64 * 0.2)))
            .filter(|(n, e)| (n - n0).hypot(e - e0) <= reach)
            .map(|(n, e)| Vector3::new(n, e, -surface(n, e)))
            .collect();
        let dc = DtmConfig {
            levels: vec![LevelSpec { cell_m: DTM_CELL_M, outer_range_m: reach + 1.0 }],
            max_edge_cells: 6.0,
            min_points_per_bin: 1,
        };
        build_dtm(&points, (n0, e0), "S frame", &dc).unwrap()
    }

    fn fix(site: u32, ncc: f64, error_en_m: [f64; 2], poses: &str) -> OrbitalFix {
        OrbitalFix {
            site,
            image: format!("nav_{site}"),
            orbital_image: "ortho".into(),
            map_en_m: [0.0; 2],
            sigma_m: 0.1,
            correction_m: [0.0; 2],
            search_m: 10.0,
            ncc,
            second_ncc: 0.05,
            z: 10.0,
            z_chance: 4.0,
            support: 1000,
            peak_sigma_m: Some(0.05),
            template_half_m: 20.0,
            poses: poses.into(),
            error_m: Some(error_en_m[0].hypot(error_en_m[1])),
            error_en_m: Some(error_en_m),
            dtm: None,
            height_m: None,
            height_sigma_m: None,
            datum_sigma_m: None,
            height_posts: None,
            height_error_m: None,
        }
    }

    #[test]
    fn two_registrations_merge_per_site_by_the_better_peak_and_are_scored_again() {
        let first = OrbitalReport {
            poses: "prior".into(),
            fixes: vec![
                fix(0, 0.30, [0.1, 0.0], "prior"),
                fix(1, 0.20, [0.4, 0.0], "prior"),
                fix(2, 0.25, [0.0, 0.1], "prior"),
            ],
            seconds: 1.0,
            ..OrbitalReport::default()
        };
        let mut again = OrbitalReport {
            poses: "integrated adjustment".into(),
            fixes: vec![
                fix(0, 0.28, [0.3, 0.0], "integrated adjustment"),
                fix(1, 0.26, [0.1, 0.0], "integrated adjustment"),
            ],
            failures: vec!["site 2: peak not distinct".into(), "site 3: no panorama pair".into()],
            seconds: 2.0,
            ..OrbitalReport::default()
        };
        again.score();
        let m = first.merged_by_correlation(&again);
        let from: Vec<(u32, &str)> = m.fixes.iter().map(|f| (f.site, f.poses.as_str())).collect();
        // Site 0: the prior's peak is higher; site 1: the second's; site 2 only the prior fixed.
        assert_eq!(from, [(0, "prior"), (1, "integrated adjustment"), (2, "prior")]);
        assert_eq!(m.poses, "prior or integrated adjustment");
        assert_eq!(m.failures, ["site 3: no panorama pair"], "site 2 has a fix now");
        let mean = m.error_mean_en_m.unwrap();
        assert!((mean[0] - 0.2 / 3.0).abs() < 1e-12 && (mean[1] - 0.1 / 3.0).abs() < 1e-12, "{mean:?}");
        let rms = ((0.01 + 0.01 + 0.01) / 3.0f64).sqrt();
        assert!((m.error_m_rms.unwrap() - rms).abs() < 1e-12);
        assert!((m.seconds - 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_height_fix_is_the_rover_s_up_in_the_dtm_datum() {
        // The rover 0.4 m above the ground at S (10, −5); the map is the S frame shifted by
        // (+0.3 east, −0.2 north), and the DTM's datum 7.5 m above the S frame's.
        let (n0, e0) = (10.0, -5.0);
        let rover = Vector3::new(n0, e0, -(surface(n0, e0) + 0.4));
        let (de, dn, offset) = (0.3, -0.2, 7.5);
        let georeference = Georeference {
            map_origin_ocentric_deg_deg_m: [-14.6, 175.5, 3_390_000.0],
            easting_of_first_pixel_m: -50.0,
            northing_of_first_pixel_m: 50.0,
            gsd_m: 1.0,
            sigma_m: 100.0,
        };
        let height_m: Vec<f32> = (0..100 * 100)
            .map(|k| {
                let [e, n] = georeference.map_of_pixel((k % 100) as f64, (k / 100) as f64);
                (surface(n - dn, e - de) + offset) as f32
            })
            .collect();
        let grid = OrbitalDtmGrid { width: 100, height: 100, height_m, georeference };
        let fix = [e0 + de, n0 + dn];
        let (up, sigma, posts) = height_fix(&site(n0, e0, 18.0), &rover, fix, &grid, 0.3).unwrap();
        let want = surface(n0, e0) + 0.4 + offset;
        assert!((up - want).abs() < 0.01, "height {up} m against {want} m");
        assert!((sigma - 0.3).abs() < 0.01, "σ {sigma} m: the DTM's stated 0.3 m and the median's own");
        // The ring of 3–15 m holds about π (15² − 3²) posts.
        assert!((600..760).contains(&posts), "{posts} posts");
        // A site DTM that does not reach the ring gives no height.
        assert!(height_fix(&site(n0, e0, 2.5), &rover, fix, &grid, 0.3).is_none());
        // Off the orbital DTM, none either.
        assert!(height_fix(&site(n0, e0, 18.0), &rover, [500.0, 500.0], &grid, 0.3).is_none());
    }
}
