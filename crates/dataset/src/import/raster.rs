//! Decoding the samples of an image object: 8/16/32-bit integers (MSB or LSB, signed or not) and
//! 32/64-bit IEEE floats, with line prefix and suffix bytes, first band only.

use camera::GrayImage;

use crate::import::ImportError;

/// Decoded pixels, in DN (or the float values as stored).
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    /// Samples per line.
    pub width: usize,
    /// Lines.
    pub height: usize,
    /// Significant bits of the integer data (`SAMPLE_BIT_MASK`, else `SAMPLE_BITS`), ≤ 16; 16 for
    /// floats.
    pub bits: u8,
    /// Whether the samples were floats (written scaled to their maximum).
    pub float: bool,
    /// Row-major samples.
    pub data: Vec<f32>,
}

/// How samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleFormat {
    /// Bytes per sample: 1, 2, 4 or 8.
    pub bytes: usize,
    /// Big-endian (MSB first).
    pub big_endian: bool,
    /// A float (IEEE).
    pub float: bool,
    /// A signed integer.
    pub signed: bool,
}

impl SampleFormat {
    /// From PDS3 `SAMPLE_TYPE` and `SAMPLE_BITS`; `None` if unsupported.
    pub fn from_pds(sample_type: &str, bits: usize) -> Option<Self> {
        let t = sample_type.to_ascii_uppercase().replace(' ', "_");
        let bytes = match bits {
            8 | 16 | 32 | 64 => bits / 8,
            _ => return None,
        };
        let float = t.contains("REAL") || t.contains("FLOAT");
        if float && bytes < 4 {
            return None;
        }
        if t.contains("VAX_REAL") {
            return None; // VAX floating point is not IEEE.
        }
        let little = t.starts_with("LSB") || t.starts_with("PC_") || t.starts_with("VAX");
        let signed = !t.contains("UNSIGNED") && (bytes != 1 || float);
        Some(Self { bytes, big_endian: !little, float, signed })
    }

    fn decode(&self, b: &[u8]) -> f32 {
        let mut a = [0u8; 8];
        let n = self.bytes;
        if self.big_endian {
            a[..n].copy_from_slice(&b[..n]);
        } else {
            for (k, v) in b[..n].iter().rev().enumerate() {
                a[k] = *v;
            }
        }
        // `a` now holds the bytes most significant first.
        match (n, self.float, self.signed) {
            (1, _, false) => f32::from(a[0]),
            (1, _, true) => f32::from(a[0] as i8),
            (2, _, false) => f32::from(u16::from_be_bytes([a[0], a[1]])),
            (2, _, true) => f32::from(i16::from_be_bytes([a[0], a[1]])),
            (4, true, _) => f32::from_be_bytes([a[0], a[1], a[2], a[3]]),
            (4, false, false) => u32::from_be_bytes([a[0], a[1], a[2], a[3]]) as f32,
            (4, false, true) => i32::from_be_bytes([a[0], a[1], a[2], a[3]]) as f32,
            (8, true, _) => f64::from_be_bytes(a) as f32,
            (8, false, false) => u64::from_be_bytes(a) as f32,
            _ => i64::from_be_bytes(a) as f32,
        }
    }
}

/// Where the samples are in a file and how they are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Byte offset of the first line.
    pub offset: usize,
    /// Samples per line.
    pub width: usize,
    /// Lines.
    pub height: usize,
    /// Bytes before each line's samples.
    pub prefix: usize,
    /// Bytes after each line's samples.
    pub suffix: usize,
}

impl Layout {
    /// The byte just past the image's last line, `None` when it overflows.
    pub fn end(&self, format: SampleFormat) -> Option<usize> {
        self.width
            .checked_mul(format.bytes)
            .and_then(|n| n.checked_add(self.prefix))
            .and_then(|n| n.checked_add(self.suffix))
            .and_then(|n| n.checked_mul(self.height))
            .and_then(|n| n.checked_add(self.offset))
    }
}

/// Decodes the first band from `bytes`; `file` and `keyword` name the source in errors.
pub fn decode(
    bytes: &[u8],
    layout: Layout,
    format: SampleFormat,
    bits: u8,
    file: &str,
    keyword: &str,
) -> Result<Raster, ImportError> {
    let Layout { offset, width, height, prefix, suffix } = layout;
    if width == 0 || height == 0 {
        return Err(ImportError::bad(file, keyword, format!("image size {width}×{height} is empty")));
    }
    let line_bytes = width
        .checked_mul(format.bytes)
        .and_then(|n| n.checked_add(prefix))
        .and_then(|n| n.checked_add(suffix))
        .ok_or_else(|| ImportError::bad(file, keyword, "image size overflows"))?;
    let end = line_bytes.checked_mul(height).and_then(|n| n.checked_add(offset));
    match end {
        Some(end) if end <= bytes.len() => {}
        _ => {
            return Err(ImportError::bad(
                file,
                keyword,
                format!(
                    "the image ({height} lines of {line_bytes} bytes at byte {offset}) runs past the end of the data ({} bytes)",
                    bytes.len()
                ),
            ));
        }
    }
    let mut data = Vec::with_capacity(width * height);
    for j in 0..height {
        let start = offset + j * line_bytes + prefix;
        for i in 0..width {
            let k = start + i * format.bytes;
            data.push(format.decode(&bytes[k..k + format.bytes]));
        }
    }
    Ok(Raster { width, height, bits: if format.float { 16 } else { bits.clamp(1, 16) }, float: format.float, data })
}

impl Raster {
    /// The pixels as a [`GrayImage`] in `[0, 1]` as the dataset's PNG stores them: integers
    /// divided by 255 (8 significant bits or fewer, stored in bytes) or 65535 (wider), negatives
    /// clamped to 0; floats divided by their largest finite value.
    pub fn to_gray(&self) -> Result<GrayImage, camera::CameraError> {
        let scale = if self.float {
            let max = self.data.iter().copied().filter(|v| v.is_finite()).fold(0.0f32, f32::max);
            if max > 0.0 { 1.0 / max } else { 1.0 }
        } else if self.is_8bit() {
            1.0 / 255.0
        } else {
            1.0 / 65535.0
        };
        let data = self.data.iter().map(|&v| if v.is_finite() { (v * scale).clamp(0.0, 1.0) } else { 0.0 }).collect();
        GrayImage::from_vec(self.width, self.height, data)
    }

    /// Whether the dataset stores this raster as an 8-bit PNG.
    pub fn is_8bit(&self) -> bool {
        !self.float && self.bits <= 8
    }

    /// From a grayscale image in `[0, 1]` read from an 8-bit PNG.
    pub fn from_gray_8bit(img: &GrayImage) -> Self {
        Self {
            width: img.width(),
            height: img.height(),
            bits: 8,
            float: false,
            data: img.data().iter().map(|v| (v * 255.0).round()).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn sample_types() {
        let cases: [(&str, usize, &[u8], f32); 7] = [
            ("MSB_INTEGER", 16, &[0x01, 0x02], 258.0),
            ("LSB_INTEGER", 16, &[0x01, 0x02], 513.0),
            ("MSB_INTEGER", 16, &[0xff, 0xfe], -2.0),
            ("MSB_UNSIGNED_INTEGER", 16, &[0xff, 0xfe], 65534.0),
            ("UNSIGNED_INTEGER", 8, &[200], 200.0),
            ("IEEE_REAL", 32, &[0x3f, 0xc0, 0, 0], 1.5),
            ("PC_REAL", 32, &[0, 0, 0xc0, 0x3f], 1.5),
        ];
        for (t, bits, b, want) in cases {
            let f = SampleFormat::from_pds(t, bits).unwrap();
            assert_eq!(f.decode(b), want, "{t}");
        }
        assert!(SampleFormat::from_pds("MSB_INTEGER", 12).is_none());
    }

    #[test]
    fn layout_past_end_is_an_error() {
        let f = SampleFormat::from_pds("MSB_INTEGER", 16).unwrap();
        let l = Layout { offset: 2, width: 2, height: 2, prefix: 0, suffix: 0 };
        assert!(decode(&[0; 7], l, f, 16, "x", "^IMAGE").is_err());
        let r = decode(&[9, 9, 0, 1, 0, 2, 0, 3, 0, 4], l, f, 16, "x", "^IMAGE").unwrap();
        assert_eq!(r.data, vec![1.0, 2.0, 3.0, 4.0]);
    }
}
