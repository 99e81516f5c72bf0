//! Rasters in a local frame and their writers: 32-bit float GeoTIFF (with its reader), EXR, 16-bit
//! PNG, and a plain float TIFF for disparity maps.
//!
//! A [`GridSpec`] lays square cells over the local frame's horizontal plane with columns running
//! east and rows running south, as GIS tools expect (map `x` = east, map `y` = north). The GeoTIFF
//! carries `ModelPixelScale` (33550) = `(cell, cell, 0)`, `ModelTiepoint` (33922) tying raster
//! corner `(0, 0)` to `(east_min, north_max)`, a `GeoKeyDirectory` (34735) that declares a
//! user-defined projected system in metres with `PixelIsArea` and a citation naming the frame,
//! and GDAL's nodata tag (42113) = `nan`. Every writer stages to `NAME.partial` and renames.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tiff::decoder::{Decoder, DecodingResult};
use tiff::encoder::{TiffEncoder, colortype};
use tiff::tags::Tag;

use crate::error::{MappingError, Result};

/// GeoTIFF key ids and values used (GeoTIFF 1.1, OGC 19-008r4).
mod geokey {
    pub const GT_MODEL_TYPE: u16 = 1024;
    pub const GT_RASTER_TYPE: u16 = 1025;
    pub const GT_CITATION: u16 = 1026;
    pub const PROJECTED_CS_TYPE: u16 = 3072;
    pub const PROJ_LINEAR_UNITS: u16 = 3076;
    pub const MODEL_TYPE_PROJECTED: u16 = 1;
    pub const RASTER_PIXEL_IS_AREA: u16 = 1;
    pub const USER_DEFINED: u16 = 32767;
    pub const LINEAR_METER: u16 = 9001;
    pub const ASCII_PARAMS_TAG: u16 = 34737;
}

/// Where a raster lies in a local frame: square cells, columns east, rows south.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GridSpec {
    /// East coordinate of the west edge of the first column, metres.
    pub east_min_m: f64,
    /// North coordinate of the north edge of the first row, metres.
    pub north_max_m: f64,
    /// Cell size, metres.
    pub cell_m: f64,
    /// Columns.
    pub cols: usize,
    /// Rows.
    pub rows: usize,
    /// The frame the coordinates are in (e.g. `site 3`, `S frame`), written as the citation.
    pub frame: String,
}

impl GridSpec {
    /// The (north, east) of the centre of cell `(col, row)`, metres.
    pub fn cell_centre(&self, col: usize, row: usize) -> (f64, f64) {
        (self.north_max_m - (row as f64 + 0.5) * self.cell_m, self.east_min_m + (col as f64 + 0.5) * self.cell_m)
    }

    /// The cell holding (north, east), if inside.
    pub fn cell_of(&self, north_m: f64, east_m: f64) -> Option<(usize, usize)> {
        let c = ((east_m - self.east_min_m) / self.cell_m).floor();
        let r = ((self.north_max_m - north_m) / self.cell_m).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.cols && (r as usize) < self.rows)
            .then_some((c as usize, r as usize))
    }

    fn check(&self, len: usize) -> Result<()> {
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(MappingError::BadParameter { name: "cell size", value: self.cell_m, range: "> 0 m" });
        }
        if self.cols == 0 || self.rows == 0 || self.cols * self.rows != len {
            return Err(MappingError::SizeMismatch {
                what: "raster data",
                width: len,
                height: 1,
                expected_width: self.cols,
                expected_height: self.rows,
            });
        }
        if !(self.east_min_m.is_finite() && self.north_max_m.is_finite()) {
            return Err(MappingError::BadParameter { name: "grid origin", value: self.east_min_m, range: "finite" });
        }
        Ok(())
    }
}

/// A float raster on a grid (NaN = no data).
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    /// Where it lies.
    pub grid: GridSpec,
    /// Row-major values (row 0 is the northernmost).
    pub data: Vec<f32>,
}

impl Raster {
    /// The value of cell `(col, row)` if it has data.
    pub fn get(&self, col: usize, row: usize) -> Option<f32> {
        (col < self.grid.cols && row < self.grid.rows)
            .then(|| self.data[row * self.grid.cols + col])
            .filter(|v| v.is_finite())
    }
}

/// `path.partial`, the staging name of `path`.
pub fn staging_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> MappingError {
    MappingError::Write { path: path.to_path_buf(), reason: e.to_string() }
}

fn read_err(path: &Path, e: impl std::fmt::Display) -> MappingError {
    MappingError::Read { path: path.to_path_buf(), reason: e.to_string() }
}

/// Runs `write` on the staging name, then renames it to `path` (removing the staging file on
/// failure).
fn staged(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let tmp = staging_path(path);
    match write(&tmp) {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| write_err(path, e)),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn tiff_f32(path: &Path, width: usize, height: usize, data: &[f32], grid: Option<&GridSpec>) -> Result<()> {
    if width == 0 || height == 0 || width * height != data.len() {
        return Err(MappingError::SizeMismatch {
            what: "raster data",
            width: data.len(),
            height: 1,
            expected_width: width,
            expected_height: height,
        });
    }
    staged(path, |tmp| {
        let file = File::create(tmp).map_err(|e| write_err(tmp, e))?;
        let mut enc = TiffEncoder::new(BufWriter::new(file))
            .map_err(|e| write_err(tmp, e))?
            .with_compression(tiff::encoder::Compression::Deflate(tiff::encoder::DeflateLevel::Balanced));
        let mut image =
            enc.new_image::<colortype::Gray32Float>(width as u32, height as u32).map_err(|e| write_err(tmp, e))?;
        let e = |e: tiff::TiffError| write_err(tmp, e);
        {
            let dir = image.encoder();
            if let Some(g) = grid {
                dir.write_tag(Tag::ModelPixelScaleTag, &[g.cell_m, g.cell_m, 0.0][..]).map_err(e)?;
                dir.write_tag(Tag::ModelTiepointTag, &[0.0, 0.0, 0.0, g.east_min_m, g.north_max_m, 0.0][..])
                    .map_err(e)?;
                let citation = format!("roverloc local frame: {} (x east, y north, metres)|", g.frame);
                let keys: [u16; 24] = [
                    1,
                    1,
                    0,
                    5,
                    geokey::GT_MODEL_TYPE,
                    0,
                    1,
                    geokey::MODEL_TYPE_PROJECTED,
                    geokey::GT_RASTER_TYPE,
                    0,
                    1,
                    geokey::RASTER_PIXEL_IS_AREA,
                    geokey::GT_CITATION,
                    geokey::ASCII_PARAMS_TAG,
                    citation.len() as u16,
                    0,
                    geokey::PROJECTED_CS_TYPE,
                    0,
                    1,
                    geokey::USER_DEFINED,
                    geokey::PROJ_LINEAR_UNITS,
                    0,
                    1,
                    geokey::LINEAR_METER,
                ];
                dir.write_tag(Tag::GeoKeyDirectoryTag, &keys[..]).map_err(e)?;
                dir.write_tag(Tag::GeoAsciiParamsTag, citation.as_str()).map_err(e)?;
            }
            dir.write_tag(Tag::GdalNodata, "nan").map_err(e)?;
        }
        image.write_data(data).map_err(e)
    })
}

/// Writes a float disparity (or any float image) as a one-band 32-bit float TIFF with GDAL nodata
/// `nan`, no georeference.
pub fn write_tiff_f32(path: &Path, width: usize, height: usize, data: &[f32]) -> Result<()> {
    tiff_f32(path, width, height, data, None)
}

/// Writes a raster as a 32-bit float GeoTIFF georeferenced in its local frame.
pub fn write_geotiff(path: &Path, raster: &Raster) -> Result<()> {
    raster.grid.check(raster.data.len())?;
    tiff_f32(path, raster.grid.cols, raster.grid.rows, &raster.data, Some(&raster.grid))
}

/// Reads back a 32-bit float GeoTIFF written by [`write_geotiff`] (pixel scale, tiepoint and
/// citation), or any float TIFF with those tags.
pub fn read_geotiff(path: &Path) -> Result<Raster> {
    let file = File::open(path).map_err(|e| read_err(path, e))?;
    let mut dec = Decoder::new(std::io::BufReader::new(file)).map_err(|e| read_err(path, e))?;
    let (w, h) = dec.dimensions().map_err(|e| read_err(path, e))?;
    let tag = |dec: &mut Decoder<_>, t: Tag, missing: &'static str| -> Result<Vec<f64>> {
        dec.find_tag(t)
            .map_err(|e| read_err(path, e))?
            .ok_or(MappingError::NoGeoreference { path: path.to_path_buf(), missing })?
            .into_f64_vec()
            .map_err(|e| read_err(path, e))
    };
    let scale = tag(&mut dec, Tag::ModelPixelScaleTag, "ModelPixelScale")?;
    let tie = tag(&mut dec, Tag::ModelTiepointTag, "ModelTiepoint")?;
    let (Some(&sx), Some(&sy), [i, j, _, x, y, ..]) = (scale.first(), scale.get(1), tie.as_slice()) else {
        return Err(MappingError::NoGeoreference { path: path.to_path_buf(), missing: "tag values" });
    };
    if (sx - sy).abs() > 1e-12 * sx.abs() {
        return Err(read_err(path, format!("non-square cells {sx} × {sy}")));
    }
    let frame = dec
        .find_tag(Tag::GeoAsciiParamsTag)
        .ok()
        .flatten()
        .and_then(|v| v.into_string().ok())
        .map(|s| {
            let s = s.trim_end_matches(['|', '\0']);
            s.strip_prefix("roverloc local frame: ").and_then(|s| s.split(" (x east").next()).unwrap_or(s).to_string()
        })
        .unwrap_or_default();
    let data = match dec.read_image().map_err(|e| read_err(path, e))? {
        DecodingResult::F32(v) => v,
        _ => return Err(read_err(path, "not a 32-bit float raster")),
    };
    let grid = GridSpec {
        east_min_m: x - i * sx,
        north_max_m: y + j * sx,
        cell_m: sx,
        cols: w as usize,
        rows: h as usize,
        frame,
    };
    grid.check(data.len())?;
    Ok(Raster { grid, data })
}

/// Writes a one-channel 32-bit float EXR (channel `Z`; NaN kept as no data).
pub fn write_exr(path: &Path, raster: &Raster) -> Result<()> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, SmallVec, WritableImage,
    };
    raster.grid.check(raster.data.len())?;
    staged(path, |tmp| {
        let channel = AnyChannel::new("Z", FlatSamples::F32(raster.data.clone()));
        let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        channels.push(channel);
        let layer = Layer::new(
            (raster.grid.cols, raster.grid.rows),
            LayerAttributes::named("dtm"),
            Encoding::SMALL_LOSSLESS,
            AnyChannels::sort(channels),
        );
        Image::from_layer(layer).write().to_file(tmp).map_err(|e| write_err(tmp, e))
    })
}

/// Reads the first float channel of an EXR.
pub fn read_exr(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let image = exr::prelude::read_first_flat_layer_from_file(path).map_err(|e| read_err(path, e))?;
    let layer = image.layer_data;
    let size = layer.size;
    let channel = layer.channel_data.list.first().ok_or_else(|| read_err(path, "no channel"))?;
    let data = match &channel.sample_data {
        exr::prelude::FlatSamples::F32(v) => v.clone(),
        _ => return Err(read_err(path, "channel not 32-bit float")),
    };
    Ok((size.0, size.1, data))
}

/// Writes `data` (row-major `width × height`) as a 16-bit gray PNG, mapping `[lo, hi]` to
/// `[1, 65535]` and no data (NaN) to 0.
pub fn write_png16(path: &Path, width: usize, height: usize, data: &[f32], lo: f32, hi: f32) -> Result<()> {
    if width == 0 || height == 0 || width * height != data.len() {
        return Err(MappingError::SizeMismatch {
            what: "raster data",
            width: data.len(),
            height: 1,
            expected_width: width,
            expected_height: height,
        });
    }
    let span = if hi > lo { hi - lo } else { 1.0 };
    let px: Vec<u16> = data
        .iter()
        .map(|&v| if v.is_finite() { (1.0 + ((v - lo) / span).clamp(0.0, 1.0) * 65534.0).round() as u16 } else { 0 })
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(width as u32, height as u32, px)
        .ok_or_else(|| write_err(path, "buffer size"))?;
    staged(path, |tmp| img.save_with_format(tmp, image::ImageFormat::Png).map_err(|e| write_err(tmp, e)))
}

/// Writes 8-bit RGB or gray pixels as a PNG (`channels` 1 or 3).
pub fn write_png8(path: &Path, width: usize, height: usize, channels: usize, data: &[u8]) -> Result<()> {
    if width * height * channels != data.len() || !(channels == 1 || channels == 3) {
        return Err(MappingError::SizeMismatch {
            what: "8-bit image data",
            width: data.len(),
            height: channels,
            expected_width: width,
            expected_height: height,
        });
    }
    let color = if channels == 3 { image::ExtendedColorType::Rgb8 } else { image::ExtendedColorType::L8 };
    staged(path, |tmp| {
        image::save_buffer_with_format(tmp, data, width as u32, height as u32, color, image::ImageFormat::Png)
            .map_err(|e| write_err(tmp, e))
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn raster() -> Raster {
        let grid =
            GridSpec { east_min_m: -3.25, north_max_m: 7.5, cell_m: 0.05, cols: 7, rows: 5, frame: "site 2".into() };
        let data = (0..35).map(|k| if k == 12 { f32::NAN } else { k as f32 * 0.125 - 1.0 }).collect();
        Raster { grid, data }
    }

    #[test]
    fn geotiff_round_trips_with_its_georeference() {
        let dir = std::env::temp_dir().join(format!("mapping-geotiff-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("dtm.tif");
        let r = raster();
        write_geotiff(&path, &r).unwrap();
        assert!(!staging_path(&path).exists());
        let back = read_geotiff(&path).unwrap();
        assert_eq!(back.grid, r.grid);
        for (a, b) in back.data.iter().zip(&r.data) {
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
        // The first cell's centre: half a cell east of the west edge, half a cell south of the top.
        let (n, e) = back.grid.cell_centre(0, 0);
        assert!((n - 7.475).abs() < 1e-12 && (e + 3.225).abs() < 1e-12);
        assert_eq!(back.grid.cell_of(n, e), Some((0, 0)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn exr_and_png16_round_trip() {
        let dir = std::env::temp_dir().join(format!("mapping-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = raster();
        let path = dir.join("dtm.exr");
        write_exr(&path, &r).unwrap();
        let (w, h, data) = read_exr(&path).unwrap();
        assert_eq!((w, h), (7, 5));
        for (a, b) in data.iter().zip(&r.data) {
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
        let png = dir.join("dtm.png");
        write_png16(&png, 7, 5, &r.data, -1.0, 3.25).unwrap();
        let back = image::open(&png).unwrap().into_luma16();
        assert_eq!(back.get_pixel(0, 0)[0], 1);
        assert_eq!(back.get_pixel(5, 1)[0], 0); // k = 12 is no data
        assert_eq!(back.get_pixel(6, 4)[0], 65535); // k = 34 → 3.25
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_grids_are_refused_and_leave_nothing() {
        let dir = std::env::temp_dir().join(format!("mapping-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut r = raster();
        r.data.pop();
        let path = dir.join("bad.tif");
        assert!(write_geotiff(&path, &r).is_err());
        assert!(!path.exists() && !staging_path(&path).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
