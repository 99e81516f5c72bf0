//! The heights of an orbital DTM ([`crate::manifest::OrbitalDtm`]): a float32 OpenEXR grid
//! (channel `Z`, metres, NaN where the product has no height), read and checked against its record.

use std::path::Path;

use crate::error::{DatasetError, Result};
use crate::manifest::{Georeference, OrbitalDtm};
use crate::range::{RangeImage, bilinear as range_bilinear};

/// An orbital DTM's heights on its georeference.
#[derive(Debug, Clone, PartialEq)]
pub struct OrbitalDtmGrid {
    /// Posts per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Height per post, metres, row-major (NaN: no height).
    pub height_m: Vec<f32>,
    /// The georeference of the record.
    pub georeference: Georeference,
}

impl OrbitalDtmGrid {
    /// Reads the grid of `record` from `path` (its file in the dataset); an error names the file
    /// when it is unreadable or its size is not the record's.
    pub fn read(path: &Path, record: &OrbitalDtm) -> Result<Self> {
        let img = RangeImage::read(path)?;
        if img.width != record.width || img.height != record.height {
            return Err(DatasetError::Invalid {
                file: record.file.clone(),
                record: format!("orbital DTM {:?}", record.id),
                message: format!(
                    "{}×{} posts in the file, {}×{} in the manifest",
                    img.width, img.height, record.width, record.height
                ),
            });
        }
        Ok(Self {
            width: img.width,
            height: img.height,
            height_m: img.range_m,
            georeference: record.georeference.clone(),
        })
    }

    /// Writes `height_m` (`width` × `height`, row-major) as the EXR of an orbital DTM, to a
    /// temporary name first.
    pub fn write(path: &Path, width: usize, height: usize, height_m: Vec<f32>) -> Result<()> {
        RangeImage { width, height, range_m: height_m }.write(path)
    }

    /// The height at map `(easting, northing)`, bilinear between the four nearest posts; `None`
    /// off the grid or where any of them has no height.
    pub fn height_at(&self, easting_m: f64, northing_m: f64) -> Option<f64> {
        let g = &self.georeference;
        let x = (easting_m - g.easting_of_first_pixel_m) / g.gsd_m;
        let y = (g.northing_of_first_pixel_m - northing_m) / g.gsd_m;
        // `RangeImage::bilinear` on this grid, with no step too large (every post is a height).
        range_bilinear(self.width, self.height, &self.height_m, x, y, f64::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn a_dtm_round_trips_and_interpolates_on_its_georeference() {
        let dir = std::env::temp_dir().join(format!("orbital-dtm-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("orbital")).unwrap();
        // Heights 10 + 0.5 e − 0.25 n on a 4 × 3 grid of 2 m posts, one post without a height.
        let georeference = Georeference {
            map_origin_ocentric_deg_deg_m: [-14.6, 175.5, 3_390_000.0],
            easting_of_first_pixel_m: -3.0,
            northing_of_first_pixel_m: 2.0,
            gsd_m: 2.0,
            sigma_m: 1.0,
        };
        let mut h: Vec<f32> = (0..12)
            .map(|k| {
                let [e, n] = georeference.map_of_pixel((k % 4) as f64, (k / 4) as f64);
                (10.0 + 0.5 * e - 0.25 * n) as f32
            })
            .collect();
        h[11] = f32::NAN;
        OrbitalDtmGrid::write(&dir.join("orbital/dtm.exr"), 4, 3, h).unwrap();
        let record = OrbitalDtm {
            id: "dtm".into(),
            file: "orbital/dtm.exr".into(),
            width: 4,
            height: 3,
            georeference,
            orthoimage: None,
            vertical_sigma_m: 0.3,
            datum_sigma_m: 10.0,
            errors: None,
        };
        let g = OrbitalDtmGrid::read(&dir.join(&record.file), &record).unwrap();
        let (e, n) = (-1.5, -0.5);
        assert!((g.height_at(e, n).unwrap() - (10.0 + 0.5 * e - 0.25 * n)).abs() < 1e-5);
        // Next to the post without a height, and off the grid.
        assert_eq!(g.height_at(3.5, -1.5), None);
        assert_eq!(g.height_at(-3.5, 0.0), None);
        // A record whose size is not the file's names the file.
        let wrong = OrbitalDtm { width: 5, ..record };
        let e = OrbitalDtmGrid::read(&dir.join(&wrong.file), &wrong).unwrap_err().to_string();
        assert!(e.contains("orbital/dtm.exr") && e.contains("4×3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
