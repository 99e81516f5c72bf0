//! `roverloc camera …`: a camera model's figures, projection and back-projection over streams,
//! and resampling an image to its linear (CAHV) model.

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{Context, Result, bail};
use camera::{CameraModel, CameraSpec, Coverage, GrayImage, ImageSize, Interpolation, PixelMap};
use dataset::import::{Pixels, Product, read_pds3_with, read_product};
use nalgebra::{Point2, Vector3};
use serde::Serialize;

use crate::cli::frames::FilterSummary;

/// The range at which the linearized image's rays are projected into the source image, metres
/// (far enough that the CAHVORE entrance-pupil shift is below a hundredth of a pixel).
pub const LINEARIZE_RANGE_M: f64 = 1000.0;

/// A camera read from a label, a Mars 2020 metadata JSON, or a RON file (a `CameraSpec` with
/// its size, or a bare `CameraModel`).
#[derive(Debug, Clone)]
pub struct LoadedCamera {
    /// The model, in the rover frame for labels and JSON.
    pub model: CameraModel,
    /// The frame the model is expressed in now.
    pub frame: String,
    /// The frame the source gave it in.
    pub source_frame: String,
    /// The image size, when the source says.
    pub size: Option<ImageSize>,
    /// The product, for labels and JSON.
    pub product: Option<Product>,
}

/// Reads a camera from `path` (see [`LoadedCamera`]); with [`Pixels::SizeOnly`] a PDS3 label's
/// data file need not be there (the product's raster is then empty).
pub fn load_camera(path: &Path, pixels: Pixels) -> Result<LoadedCamera> {
    let is_ron = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ron"));
    if is_ron {
        let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
        let file = path.display().to_string();
        if let Ok(spec) = CameraSpec::from_ron_str(&text, &file) {
            let size = ImageSize::new(spec.width, spec.height);
            return Ok(LoadedCamera {
                model: spec.model,
                frame: "model".into(),
                source_frame: "model".into(),
                size: Some(size),
                product: None,
            });
        }
        let model = CameraModel::from_ron_str(&text, &file)?;
        return Ok(LoadedCamera {
            model,
            frame: "model".into(),
            source_frame: "model".into(),
            size: None,
            product: None,
        });
    }
    let is_json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    let p = if is_json { read_product(path)? } else { read_pds3_with(path, pixels)? };
    // The rover frame by the mission's name for it (MER: ROVER_FRAME; MSL, M2020: ROVER_NAV_FRAME).
    let frame = if p.mission.starts_with("MER") { "ROVER_FRAME" } else { "ROVER_NAV_FRAME" };
    Ok(LoadedCamera {
        model: p.model_rover,
        frame: frame.into(),
        source_frame: p.model_frame.clone(),
        size: Some(ImageSize::new(p.raster.width, p.raster.height)),
        product: Some(p),
    })
}

/// The pixel convention of every figure and of `camera project`/`unproject`.
pub const PIXEL_CONVENTION: &str = "JPL (sample, line): (0, 0) is the centre of the first pixel, sample to the right, line down; the image spans -0.5 .. width-0.5";

/// The JSON of `camera info`.
#[derive(Debug, Clone, Serialize)]
pub struct CameraInfoReport {
    /// `CAHV`, `CAHVOR`, `CAHVORE` or `pinhole`.
    pub model_type: String,
    /// The CAHVORE type and its linearity parameter.
    pub cahvore_type: Option<CahvoreTypeReport>,
    /// [`PIXEL_CONVENTION`].
    pub pixel_convention: &'static str,
    /// The frame the model is expressed in.
    pub frame: String,
    /// The frame the source gave it in.
    pub source_frame: String,
    /// Image width, pixels.
    pub width: Option<usize>,
    /// Image height, pixels.
    pub height: Option<usize>,
    /// Focal length along samples, pixels (`hs`).
    pub focal_h_px: f64,
    /// Focal length along lines, pixels (`vs`).
    pub focal_v_px: f64,
    /// Principal point `[hc, vc]`, pixels (JPL: origin at the centre of the first pixel).
    pub principal_point_px: [f64; 2],
    /// Field of view through the outer pixel edges, degrees: horizontal, vertical, diagonal.
    pub fov_deg: Option<[f64; 3]>,
    /// `hc`, `vc`, `hs`, `vs` (pixels) and the angle between the image axes θ (degrees).
    pub cahv: CahvFigures,
    /// The camera centre `C`, metres, in `frame`.
    pub c_m: [f64; 3],
    /// The optical axis `A`, in `frame`.
    pub a: [f64; 3],
    /// What the importer inferred rather than read.
    pub notes: Vec<String>,
    /// Mars 2020 JSON: which pixel grid the service's model was in (`sensor`, `delivered`,
    /// `same`) and the numbers that decided it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model_grid: Option<ModelGridReport>,
}

/// Which pixel grid a Mars 2020 model was in (see `dataset::import::decide_model_grid`).
#[derive(Debug, Clone, Serialize)]
pub struct ModelGridReport {
    /// The decision and its evidence.
    #[serde(flatten)]
    pub decision: dataset::import::GridDecision,
    /// The same in words.
    pub summary: String,
}

/// JPL's CAHVORE type.
#[derive(Debug, Clone, Serialize)]
pub struct CahvoreTypeReport {
    /// `perspective` (JPL type 1), `fisheye` (2) or `general` (3).
    pub kind: String,
    /// The linearity parameter (1 perspective, 0 fisheye, P for the general type).
    pub linearity: f64,
}

/// The derived values of the CAHV part of a model.
#[derive(Debug, Clone, Serialize)]
pub struct CahvFigures {
    /// Principal point sample.
    pub hc: f64,
    /// Principal point line.
    pub vc: f64,
    /// Horizontal scale, pixels.
    pub hs: f64,
    /// Vertical scale, pixels.
    pub vs: f64,
    /// Angle between the image axes, degrees (90 for orthogonal pixels).
    pub theta_deg: f64,
}

/// The figures of a camera.
pub fn info(cam: &LoadedCamera) -> Result<CameraInfoReport> {
    let ci = cam.model.cahv_info()?;
    let fov_deg = match cam.size {
        Some(size) => {
            let f = cam.model.field_of_view(size)?;
            Some([f.horizontal_rad.to_degrees(), f.vertical_rad.to_degrees(), f.diagonal_rad.to_degrees()])
        }
        None => None,
    };
    let cahvore_type = match &cam.model {
        CameraModel::Cahvore(m) => Some(CahvoreTypeReport {
            kind: match m.kind {
                camera::CahvoreType::Perspective => "perspective",
                camera::CahvoreType::Fisheye => "fisheye",
                camera::CahvoreType::General { .. } => "general",
            }
            .to_owned(),
            linearity: m.kind.linearity(),
        }),
        _ => None,
    };
    let c = cam.model.centre();
    let a = cam.model.linear_part()?.a;
    Ok(CameraInfoReport {
        model_type: cam.model.kind().to_owned(),
        cahvore_type,
        pixel_convention: PIXEL_CONVENTION,
        frame: cam.frame.clone(),
        source_frame: cam.source_frame.clone(),
        width: cam.size.map(|s| s.width),
        height: cam.size.map(|s| s.height),
        focal_h_px: ci.hs,
        focal_v_px: ci.vs,
        principal_point_px: [ci.hc, ci.vc],
        fov_deg,
        cahv: CahvFigures { hc: ci.hc, vc: ci.vc, hs: ci.hs, vs: ci.vs, theta_deg: ci.theta_rad.to_degrees() },
        c_m: [c.x, c.y, c.z],
        a: [a.x, a.y, a.z],
        notes: cam.product.as_ref().map(|p| p.notes.clone()).unwrap_or_default(),
        model_grid: cam
            .product
            .as_ref()
            .and_then(|p| p.model_grid)
            .map(|decision| ModelGridReport { decision, summary: decision.describe() }),
    })
}

/// Reads lines of `N` numbers (space- or comma-separated; blank and `#` lines skipped) and writes
/// the converted numbers space-separated at full precision; a bad line is reported on `errors`
/// with its number and the others go on.
pub fn filter_numbers<const N: usize>(
    input: impl BufRead,
    mut output: impl Write,
    mut errors: impl Write,
    mut convert: impl FnMut([f64; N]) -> Result<Vec<f64>>,
) -> Result<FilterSummary> {
    let mut summary = FilterSummary::default();
    for (index, line) in input.lines().enumerate() {
        let number = index + 1;
        let line = match line {
            Ok(l) => l,
            Err(e) => {
                writeln!(errors, "line {number}: cannot be read: {e}")?;
                summary.rejected += 1;
                continue;
            }
        };
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let parsed: Result<[f64; N]> = (|| {
            let v: Vec<f64> = trimmed
                .split(|c: char| c.is_whitespace() || c == ',')
                .filter(|s| !s.is_empty())
                .map(|s| match s.parse::<f64>() {
                    Ok(v) if v.is_finite() => Ok(v),
                    Ok(_) => Err(anyhow::anyhow!("{s:?} is not finite")),
                    Err(_) => Err(anyhow::anyhow!("{s:?} is not a number")),
                })
                .collect::<Result<_>>()?;
            let n = v.len();
            <[f64; N]>::try_from(v).map_err(|_| anyhow::anyhow!("{n} numbers, expected {N}"))
        })();
        match parsed.and_then(&mut convert) {
            Ok(values) => {
                let text: Vec<String> = values.iter().map(f64::to_string).collect();
                writeln!(output, "{}", text.join(" "))?;
                summary.converted += 1;
            }
            Err(e) => {
                writeln!(errors, "line {number}: {e:#} (input: {trimmed:?})")?;
                summary.rejected += 1;
            }
        }
    }
    output.flush()?;
    Ok(summary)
}

/// `x y z` (the model's frame, metres) → `sample line`.
pub fn project_line(model: &CameraModel, [x, y, z]: [f64; 3]) -> Result<Vec<f64>> {
    let px = model.project(&Vector3::new(x, y, z))?;
    Ok(vec![px.x, px.y])
}

/// `sample line` → `ox oy oz dx dy dz` (the ray's origin and unit direction).
pub fn unproject_line(model: &CameraModel, [s, l]: [f64; 2]) -> Result<Vec<f64>> {
    let ray = model.unproject(&Point2::new(s, l))?;
    let (o, d) = (ray.origin, ray.direction);
    Ok(vec![o.x, o.y, o.z, d.x, d.y, d.z])
}

/// An image resampled to the linear model of its camera.
#[derive(Debug, Clone)]
pub struct Linearized {
    /// The resampled image (0 where the linear view sees outside the source).
    pub image: GrayImage,
    /// The linear model, in the same frame as the source model.
    pub model: camera::Cahv,
}

/// Resamples `image` (seen through `model`) to the linear CAHV model of the same size that
/// stays inside the source's field ([`CameraModel::linearized`], `Coverage::Inside`), bicubic.
pub fn linearize(image: &GrayImage, model: &CameraModel) -> Result<Linearized> {
    let size = ImageSize::new(image.width(), image.height());
    let cahv = model.linearized(size, size, Coverage::Inside)?;
    let map = PixelMap::between(&cahv, model, size, size, LINEARIZE_RANGE_M);
    let out = GrayImage::from_fn(size.width, size.height, |i, j| {
        map.source(i, j)
            .and_then(|q| image.sample(q.x, q.y, Interpolation::Bicubic))
            .map_or(0.0, |v| v.clamp(0.0, 1.0) as f32)
    });
    Ok(Linearized { image: out, model: cahv })
}

/// `camera linearize FILE --out OUT.png`: the product's image resampled to its linear model,
/// written as a PNG of the product's depth; returns the linear model's figures.
pub fn linearize_file(file: &Path, out: &Path) -> Result<CameraInfoReport> {
    let cam = load_camera(file, Pixels::Decode)?;
    let Some(product) = &cam.product else {
        bail!("{}: a label or a metadata JSON is needed (the image is read through it)", file.display())
    };
    let image = product.raster.to_gray()?;
    let lin = linearize(&image, &cam.model)?;
    if product.raster.is_8bit() {
        lin.image.write_png_u8(out)?;
    } else {
        lin.image.write_png_u16(out)?;
    }
    let linear = LoadedCamera {
        model: CameraModel::Cahv(lin.model),
        frame: cam.frame.clone(),
        source_frame: cam.source_frame.clone(),
        size: cam.size,
        product: None,
    };
    info(&linear)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::print_stderr)]
    use super::*;

    const MISSION: &str = "/work/shared/data/mission";

    fn real(name: &str) -> Option<LoadedCamera> {
        let path = Path::new(MISSION).join(name);
        if !path.is_file() {
            eprintln!("note: {} is absent; test skipped", path.display());
            return None;
        }
        Some(load_camera(&path, Pixels::Decode).unwrap())
    }

    const PERIOD_M: f64 = 10.0;

    /// A plane 100 m along the optical axis painted with a sinusoid across `axis` (period 10 m):
    /// its 0.5 level lines are straight lines on the plane, so straight in a linear image.
    fn render(model: &CameraModel, size: ImageSize, axis: &Vector3<f64>) -> GrayImage {
        let ci = model.cahv_info().unwrap();
        let a = model.linear_part().unwrap().a;
        let c = model.centre();
        let along = if axis.x > 0.5 { ci.h_prime } else { ci.v_prime };
        GrayImage::from_fn(size.width, size.height, |i, j| {
            let ray = model.unproject(&Point2::new(i as f64, j as f64)).unwrap();
            let t = (100.0 - (ray.origin - c).dot(&a)) / ray.direction.dot(&a);
            let u = (ray.at(t) - c).dot(&along);
            (0.5 + 0.4 * (std::f64::consts::TAU * u / PERIOD_M).cos()) as f32
        })
    }

    /// For every line of level 0.5 crossed along rows (`vertical` edges) in the middle of the
    /// image, the worst distance of its crossings from their straight-line fit, pixels.
    fn worst_straightness_px(img: &GrayImage, vertical: bool) -> (f64, usize) {
        let (w, h) = (img.width(), img.height());
        let (n_scan, n_along) = if vertical { (h, w) } else { (w, h) };
        let at =
            |scan: usize, k: usize| if vertical { img.get(k, scan) } else { img.get(scan, k) }.unwrap_or(0.0) as f64;
        // Crossings per scan line, followed from the first scan line to the nearest crossing of
        // the next (within 3 px).
        let (lo, hi) = (n_scan / 5, 4 * n_scan / 5);
        let crossings = |scan: usize| {
            let mut xs = Vec::new();
            for k in n_along / 10..9 * n_along / 10 {
                let (a, b) = (at(scan, k) - 0.5, at(scan, k + 1) - 0.5);
                if a != 0.0 && a.signum() != b.signum() && at(scan, k) > 0.01 && at(scan, k + 1) > 0.01 {
                    xs.push(k as f64 + a / (a - b));
                }
            }
            xs
        };
        let mut tracks: Vec<Vec<(f64, f64)>> = crossings(lo)
            .into_iter()
            .filter(|x| *x > n_along as f64 * 0.2 && *x < n_along as f64 * 0.8)
            .map(|x| vec![(lo as f64, x)])
            .collect();
        for scan in (lo + 2..hi).step_by(2) {
            let xs = crossings(scan);
            for t in tracks.iter_mut() {
                let last = t.last().map_or(f64::NAN, |p| p.1);
                if let Some(x) = xs
                    .iter()
                    .copied()
                    .filter(|x| (x - last).abs() < 3.0)
                    .min_by(|a, b| (a - last).abs().total_cmp(&(b - last).abs()))
                {
                    t.push((scan as f64, x));
                }
            }
        }
        let full = 1 + (lo + 2..hi).step_by(2).count();
        let mut worst = 0.0f64;
        let mut used = 0;
        for t in tracks.iter().filter(|t| t.len() == full && full > 10) {
            used += 1;
            let n = t.len() as f64;
            let (sy, sx) = t.iter().fold((0.0, 0.0), |(a, b), (y, x)| (a + y, b + x));
            let (my, mx) = (sy / n, sx / n);
            let syy: f64 = t.iter().map(|(y, _)| (y - my).powi(2)).sum();
            let sxy: f64 = t.iter().map(|(y, x)| (y - my) * (x - mx)).sum();
            let slope = sxy / syy;
            for (y, x) in t {
                worst = worst.max((x - (mx + slope * (y - my))).abs());
            }
        }
        (worst, used)
    }

    #[test]
    fn linearized_images_keep_straight_edges_straight() {
        const M2020: &str = "NLF_0670_0726421423_362ECM_N0320604NCAM08111_01_095J01-metadata.json";
        for name in [M2020, "NRB_701384494RAD_F0933408NCAM00200M1.LBL", "whole M2020 sensor, 4x downsampled"] {
            let (model, size) = if name.starts_with("whole") {
                // The real product is a full-resolution tile; its model over the whole 5152 × 3872
                // sensor binned 4 × 4 (1288 × 968) sees the full 97° × 74° fisheye field.
                let Some(cam) = real(M2020) else { return };
                (dataset::import::subframe_model(&cam.model, [1.0, 1.0], 4.0).unwrap(), ImageSize::new(1288, 968))
            } else {
                let Some(cam) = real(name) else { return };
                (cam.model, cam.size.unwrap())
            };
            let cam = LoadedCamera {
                model,
                frame: String::new(),
                source_frame: String::new(),
                size: Some(size),
                product: None,
            };
            for (axis, vertical) in [(Vector3::x(), true), (Vector3::y(), false)] {
                let src = render(&cam.model, size, &axis);
                let lin = linearize(&src, &cam.model).unwrap();
                let (before, n_before) = worst_straightness_px(&src, vertical);
                let (after, n_after) = worst_straightness_px(&lin.image, vertical);
                eprintln!(
                    "{name}: {} edges: worst departure from a line {before:.4} px raw ({n_before} edges), {after:.4} px linearized ({n_after} edges)",
                    if vertical { "vertical" } else { "horizontal" }
                );
                assert!(n_before >= 3 && n_after >= 3, "{name}: too few edges followed ({n_before}, {n_after})");
                assert!(after < 0.05, "{name}: linearized edges bend by {after} px");
                assert!(
                    before > 4.0 * after,
                    "{name}: the raw edges ({before} px) should bend more than the linearized"
                );
            }
        }
    }

    #[test]
    fn project_and_unproject_streams() {
        let Some(cam) = real("NRB_701384494RAD_F0933408NCAM00200M1.LBL") else { return };
        let mut out = Vec::new();
        let s = filter_numbers::<2>("512 300\n# c\n\nbad line\n".as_bytes(), &mut out, std::io::sink(), |v| {
            unproject_line(&cam.model, v)
        })
        .unwrap();
        assert_eq!((s.converted, s.rejected), (1, 1));
        let ray: Vec<f64> = String::from_utf8(out).unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect();
        let p: Vec<String> = (0..3).map(|k| (ray[k] + 6.0 * ray[k + 3]).to_string()).collect();
        let mut out = Vec::new();
        filter_numbers::<3>(p.join(" ").as_bytes(), &mut out, std::io::sink(), |v| project_line(&cam.model, v))
            .unwrap();
        let px: Vec<f64> = String::from_utf8(out).unwrap().split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert!((px[0] - 512.0).abs() < 1e-6 && (px[1] - 300.0).abs() < 1e-6, "{px:?}");
        let info = info(&cam).unwrap();
        assert_eq!((info.model_type.as_str(), info.width, info.height), ("CAHVOR", Some(1024), Some(1024)));
        assert!((info.fov_deg.unwrap()[0] - 45.5162).abs() < 0.1, "the label's AZIMUTH_FOV is 45.5162°");
    }
}
