//! True range images (synthetic truth): per pixel, the distance along the pixel's ray from the
//! true camera model to the first surface, as single-channel float32 OpenEXR.
//!
//! A pixel `p` of image `I` sees the S-frame point `ray.origin + range · ray.direction`, where
//! `ray = model_s.unproject(p)` of `I`'s true model in the S frame (`truth/camera_models.ron`).
//! Sky (no surface within the rendered range) is NaN. The channel is named `Z`.

use std::path::Path;

use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes, ReadChannels, ReadLayers, SmallVec,
    WritableImage,
};

use crate::error::{DatasetError, Result};

/// [`RangeImage::bilinear`] on any row-major float32 grid of `width` × `height`.
pub(crate) fn bilinear(width: usize, height: usize, v: &[f32], sample: f64, line: f64, max_step: f64) -> Option<f64> {
    let (i0, j0) = (sample.floor(), line.floor());
    if !(i0 >= 0.0 && j0 >= 0.0 && (i0 as usize) + 1 < width && (j0 as usize) + 1 < height) {
        return None;
    }
    let (i, j) = (i0 as usize, j0 as usize);
    let g = |a: usize, b: usize| f64::from(v[b * width + a]);
    let c = [g(i, j), g(i + 1, j), g(i, j + 1), g(i + 1, j + 1)];
    if c.iter().any(|x| !x.is_finite()) {
        return None;
    }
    let (lo, hi) = c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    if hi - lo > max_step {
        return None;
    }
    let (fx, fy) = (sample - i0, line - j0);
    Some((c[0] * (1.0 - fx) + c[1] * fx) * (1.0 - fy) + (c[2] * (1.0 - fx) + c[3] * fx) * fy)
}

/// A range image, row-major, metres (NaN where the pixel sees the sky).
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Range per pixel, metres, row-major (line by line).
    pub range_m: Vec<f32>,
}

impl RangeImage {
    /// Range at the nearest pixel to `(sample, line)`, `None` outside the image or on sky.
    pub fn at(&self, sample: f64, line: f64) -> Option<f64> {
        let (i, j) = (sample.round(), line.round());
        if !(i >= 0.0 && j >= 0.0 && (i as usize) < self.width && (j as usize) < self.height) {
            return None;
        }
        let v = self.range_m[j as usize * self.width + i as usize];
        v.is_finite().then_some(f64::from(v))
    }

    /// Range at `(sample, line)` interpolated bilinearly from the four nearest pixels, `None` when
    /// any of them is sky or off the image, or when they differ by more than `max_step_m` (an
    /// occlusion edge, where interpolation would make a point on neither surface).
    pub fn bilinear(&self, sample: f64, line: f64, max_step_m: f64) -> Option<f64> {
        bilinear(self.width, self.height, &self.range_m, sample, line, max_step_m)
    }

    /// Writes the image as float32 EXR (channel `Z`, lossless ZIP), to a temporary name first.
    pub fn write(&self, path: &Path) -> Result<()> {
        let file = path.display().to_string();
        if self.range_m.len() != self.width * self.height {
            return Err(DatasetError::Invalid {
                file,
                record: "range image".into(),
                message: format!("{} values for {}×{}", self.range_m.len(), self.width, self.height),
            });
        }
        let channel = AnyChannel::new("Z", FlatSamples::F32(self.range_m.clone()));
        let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
        channels.push(channel);
        let layer = Layer::new(
            (self.width, self.height),
            LayerAttributes::named("range_m"),
            Encoding::SMALL_LOSSLESS,
            AnyChannels::sort(channels),
        );
        let mut bytes = std::io::Cursor::new(Vec::new());
        Image::from_layer(layer).write().to_buffered(&mut bytes).map_err(|e| DatasetError::Invalid {
            file: file.clone(),
            record: "range image".into(),
            message: e.to_string(),
        })?;
        crate::write::write_atomic(path, bytes.get_ref())
    }

    /// Reads an image written by [`RangeImage::write`].
    pub fn read(path: &Path) -> Result<Self> {
        let file = path.display().to_string();
        let bad = |message: String| DatasetError::Invalid { file: file.clone(), record: "range image".into(), message };
        let image = exr::prelude::read()
            .no_deep_data()
            .largest_resolution_level()
            .all_channels()
            .first_valid_layer()
            .all_attributes()
            .from_file(path)
            .map_err(|e| bad(e.to_string()))?;
        let layer = &image.layer_data;
        let (width, height) = (layer.size.width(), layer.size.height());
        let channel =
            layer.channel_data.list.iter().find(|c| c.name.eq("Z")).ok_or_else(|| bad("no channel Z".into()))?;
        let range_m: Vec<f32> = channel.sample_data.values_as_f32().collect();
        if range_m.len() != width * height {
            return Err(bad(format!("{} values for {width}×{height}", range_m.len())));
        }
        Ok(Self { width, height, range_m })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn range_images_round_trip_through_exr_with_sky_kept() {
        let dir = std::env::temp_dir().join(format!("range-rt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.exr");
        let range_m: Vec<f32> = (0..12).map(|k| if k == 5 { f32::NAN } else { 1.0 + k as f32 * 0.25 }).collect();
        let img = RangeImage { width: 4, height: 3, range_m };
        img.write(&path).unwrap();
        let back = RangeImage::read(&path).unwrap();
        assert_eq!((back.width, back.height), (4, 3));
        for (a, b) in img.range_m.iter().zip(&back.range_m) {
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        }
        // (1, 1) is index 5: sky.
        assert_eq!(back.at(1.0, 1.0), None);
        assert_eq!(back.at(2.0, 0.0), Some(1.5));
        // Bilinear between (2,0)=1.5, (3,0)=1.75, (2,1)=2.5, (3,1)=2.75 at the middle: 2.125.
        assert!((back.bilinear(2.5, 0.5, 10.0).unwrap() - 2.125).abs() < 1e-9);
        assert_eq!(back.bilinear(2.5, 0.5, 0.5), None);
        assert_eq!(back.bilinear(0.5, 0.5, 10.0), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
