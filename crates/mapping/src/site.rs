//! The maps of one site from its stereo pairs (images with camera models in the common frame):
//! DTM, orthophoto, panoramic mosaic; and writing them as a directory of products.
//!
//! [`map_site`] computes everything in memory and fails on the first bad pair (a missing image,
//! no overlap, a pair declared rectified that is not), so that nothing partial exists;
//! [`write_site`] stages the whole directory under `DIR.partial` and renames it when complete.

use std::path::Path;
use std::time::Instant;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::dtm::{Dtm, DtmConfig, build_dtm};
use crate::error::{MappingError, Result};
use crate::mosaic::{Mosaic, MosaicConfig, cylindrical_mosaic};
use crate::ortho::{OrthoConfig, View, orthophoto};
use crate::products::{gray_coded, hillshade};
use crate::stereo::{StereoPair, TriangulateConfig, VerticalParallax, triangulate_pairs};
use crate::writers::{Raster, staging_path, write_exr, write_geotiff, write_png8, write_png16};

/// Options of [`map_site`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SiteConfig {
    /// Rectification, matching and triangulation.
    pub triangulate: TriangulateConfig,
    /// The DTM's levels.
    pub dtm: DtmConfig,
    /// The orthophoto (on the finest DTM level).
    pub ortho: OrthoConfig,
    /// The mosaic (`None`: none).
    pub mosaic: Option<MosaicConfig>,
}

/// Timings and counts of [`map_site`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SiteStats {
    /// Pairs used.
    pub pairs: usize,
    /// Ground points triangulated.
    pub points: usize,
    /// Rectification, matching and triangulation, seconds.
    pub match_s: f64,
    /// TIN and grids, seconds.
    pub grid_s: f64,
    /// Orthophoto, seconds.
    pub ortho_s: f64,
    /// Mosaic, seconds.
    pub mosaic_s: f64,
}

/// The maps of a site.
#[derive(Debug, Clone)]
pub struct SiteMaps {
    /// The multi-resolution DTM.
    pub dtm: Dtm,
    /// The orthophoto on the finest level's grid.
    pub ortho: Raster,
    /// The mosaic.
    pub mosaic: Option<Mosaic>,
    /// Figures.
    pub stats: SiteStats,
    /// Per pair (by name), the vertical parallax found between its rectified images (a check of
    /// the stereo calibration; `None` where none was estimated) and the one taken out before its
    /// final match (its rig's, `crate::stereo::triangulate_pairs`; `None` where none was).
    pub vertical_parallax: Vec<(String, Option<VerticalParallax>, Option<VerticalParallax>)>,
}

/// Maps one site: every pair triangulated, the DTM about `rover_ne_m`, the orthophoto from the
/// left images, and the mosaic about `mast_pivot` (common frame).
pub fn map_site(
    pairs: &[StereoPair],
    rover_ne_m: (f64, f64),
    mast_pivot: &Vector3<f64>,
    frame: &str,
    config: &SiteConfig,
) -> Result<SiteMaps> {
    if pairs.is_empty() {
        return Err(MappingError::TooFew { what: "stereo pairs", found: 0, needed: 1 });
    }
    let t0 = Instant::now();
    let mut points = Vec::new();
    let mut vertical_parallax = Vec::with_capacity(pairs.len());
    for (p, tri) in pairs.iter().zip(triangulate_pairs(pairs, &config.triangulate)?) {
        points.extend(tri.points.iter().map(|g| g.p));
        vertical_parallax.push((p.name.clone(), tri.vertical_parallax, tri.applied_parallax));
    }
    let match_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let dtm = build_dtm(&points, rover_ne_m, frame, &config.dtm)?;
    let grid_s = t1.elapsed().as_secs_f64();
    let t2 = Instant::now();
    let views: Vec<View<'_>> =
        pairs.iter().filter_map(|p| p.left.as_ref().map(|image| View { image, model: &p.left_model })).collect();
    let finest = &dtm.levels[0].raster;
    let ortho = orthophoto(finest, &views, &config.ortho)?;
    let ortho_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    let mosaic = config.mosaic.map(|m| cylindrical_mosaic(mast_pivot, &views, Some(&dtm), &m)).transpose()?;
    let mosaic_s = t3.elapsed().as_secs_f64();
    let stats = SiteStats { pairs: pairs.len(), points: points.len(), match_s, grid_s, ortho_s, mosaic_s };
    Ok(SiteMaps { dtm, ortho, mosaic, stats, vertical_parallax })
}

fn range(data: &[f32]) -> (f32, f32) {
    data.iter().filter(|v| v.is_finite()).fold((f32::MAX, f32::MIN), |(a, b), &v| (a.min(v), b.max(v)))
}

/// Writes a site's products into `dir` (replaced when complete): per DTM level `dtm_lK.tif`
/// (float32 GeoTIFF), `.exr`, `.png` (16 bit), `_gray.png`, `_hillshade.png`; `ortho.tif`,
/// `ortho.png` (16 bit); `mosaic.png` (16 bit).
pub fn write_site(maps: &SiteMaps, dir: &Path) -> Result<()> {
    let tmp = staging_path(dir);
    let werr = |p: &Path, e: std::io::Error| MappingError::Write { path: p.to_path_buf(), reason: e.to_string() };
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| werr(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| werr(&tmp, e))?;
    let result = (|| -> Result<()> {
        for (k, level) in maps.dtm.levels.iter().enumerate() {
            let r = &level.raster;
            let (lo, hi) = range(&r.data);
            write_geotiff(&tmp.join(format!("dtm_l{k}.tif")), r)?;
            write_exr(&tmp.join(format!("dtm_l{k}.exr")), r)?;
            write_png16(&tmp.join(format!("dtm_l{k}.png")), r.grid.cols, r.grid.rows, &r.data, lo, hi)?;
            write_png8(&tmp.join(format!("dtm_l{k}_gray.png")), r.grid.cols, r.grid.rows, 1, &gray_coded(r))?;
            write_png8(
                &tmp.join(format!("dtm_l{k}_hillshade.png")),
                r.grid.cols,
                r.grid.rows,
                1,
                &hillshade(r, 315.0, 45.0),
            )?;
        }
        let o = &maps.ortho;
        write_geotiff(&tmp.join("ortho.tif"), o)?;
        let (lo, hi) = range(&o.data);
        write_png16(&tmp.join("ortho.png"), o.grid.cols, o.grid.rows, &o.data, lo, hi)?;
        if let Some(m) = &maps.mosaic {
            let (lo, hi) = range(&m.data);
            write_png16(&tmp.join("mosaic.png"), m.width, m.height, &m.data, lo, hi)?;
        }
        Ok(())
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| werr(dir, e))?;
    }
    std::fs::rename(&tmp, dir).map_err(|e| werr(dir, e))
}
