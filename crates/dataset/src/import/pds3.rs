//! PDS3 image products (attached or detached labels) and VICAR files: label → [`Product`].

use std::path::{Path, PathBuf};

use camera::{Cahv, Cahvor, Cahvore, CahvoreType, CameraModel};
use nalgebra::{Isometry3, Translation3, Vector3};

use crate::import::pvl::{Block, Value, parse_label, parse_vicar};
use crate::import::raster::{Layout, SampleFormat, decode};
use crate::import::{ImportError, Product, Raster, classify_instrument};
use crate::manifest::PoseRecord;

/// The most of a file read as label text when the label's length is not yet known.
const MAX_LABEL_BYTES: usize = 4 << 20;
/// How far a label quaternion's norm may be from 1 before it is refused (labels print ~6 digits).
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

fn read(path: &Path) -> Result<Vec<u8>, ImportError> {
    std::fs::read(path).map_err(|source| ImportError::Io { path: path.to_path_buf(), source })
}

/// The first `n` bytes of a file (fewer if it is shorter).
fn read_prefix(path: &Path, n: usize) -> Result<Vec<u8>, ImportError> {
    use std::io::Read;
    let io = |source| ImportError::Io { path: path.to_path_buf(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut out = Vec::new();
    file.take(u64::try_from(n).unwrap_or(u64::MAX)).read_to_end(&mut out).map_err(io)?;
    Ok(out)
}

/// Reads a PDS3 product from its label file (a detached `.LBL`, or an `.IMG` with an attached
/// label); a file that begins with a VICAR label is read by [`read_vicar`].
pub fn read_pds3(path: &Path) -> Result<Product, ImportError> {
    read_pds3_with(path, Pixels::Decode)
}

/// Whether to decode the samples or only take the image size from the label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pixels {
    /// Decode the samples (the data file must be there).
    Decode,
    /// The size and depth only: the product's `raster.data` is empty (for `camera info` on a
    /// label whose data file is absent).
    SizeOnly,
}

/// [`read_pds3`], decoding the samples or not.
pub fn read_pds3_with(path: &Path, pixels: Pixels) -> Result<Product, ImportError> {
    let bytes = read(path)?;
    let file = path.display().to_string();
    if bytes.starts_with(b"LBLSIZE=") {
        return vicar_from_bytes(&bytes, &file, path);
    }
    let head = &bytes[..bytes.len().min(MAX_LABEL_BYTES)];
    let text = String::from_utf8_lossy(head);
    let label = parse_label(&text, &file)?;
    let raster = {
        let image = label
            .object("IMAGE")
            .or_else(|| label.find_block(&|n| n.eq_ignore_ascii_case("IMAGE")))
            .ok_or_else(|| ImportError::missing(&file, "OBJECT = IMAGE"))?;
        let count = |k: &str| -> Result<usize, ImportError> {
            let kw = format!("IMAGE.{k}");
            let v = image.value(k).ok_or_else(|| ImportError::missing(&file, kw.clone()))?;
            count_of(v).ok_or_else(|| ImportError::bad(&file, kw, format!("{v:?} is not a count")))
        };
        let optional = |k: &str| -> Result<usize, ImportError> {
            match image.value(k) {
                None => Ok(0),
                Some(v) => count_of(v)
                    .ok_or_else(|| ImportError::bad(&file, format!("IMAGE.{k}"), format!("{v:?} is not a count"))),
            }
        };
        let (width, height, sample_bits) = (count("LINE_SAMPLES")?, count("LINES")?, count("SAMPLE_BITS")?);
        let sample_type = image
            .value("SAMPLE_TYPE")
            .and_then(Value::as_str)
            .ok_or_else(|| ImportError::missing(&file, "IMAGE.SAMPLE_TYPE"))?;
        let format = SampleFormat::from_pds(sample_type, sample_bits).ok_or_else(|| {
            ImportError::bad(
                &file,
                "IMAGE.SAMPLE_TYPE",
                format!("{sample_type} with SAMPLE_BITS = {sample_bits} is not supported"),
            )
        })?;
        let bands = optional("BANDS")?.max(1);
        if bands > 1 {
            let storage = image.value("BAND_STORAGE_TYPE").and_then(Value::as_str).unwrap_or("BAND_SEQUENTIAL");
            if !storage.eq_ignore_ascii_case("BAND_SEQUENTIAL") {
                return Err(ImportError::bad(
                    &file,
                    "IMAGE.BAND_STORAGE_TYPE",
                    format!("{storage} with {bands} bands is not supported"),
                ));
            }
        }
        let bits = image.value("SAMPLE_BIT_MASK").and_then(bit_mask_ones).unwrap_or(sample_bits).min(16) as u8;
        let mut layout = Layout {
            offset: 0,
            width,
            height,
            prefix: optional("LINE_PREFIX_BYTES")?,
            suffix: optional("LINE_SUFFIX_BYTES")?,
        };
        match pixels {
            Pixels::SizeOnly => Raster {
                width,
                height,
                bits: if format.float { 16 } else { bits.clamp(1, 16) },
                float: format.float,
                data: Vec::new(),
            },
            Pixels::Decode => {
                let pointer = label.value("^IMAGE").ok_or_else(|| ImportError::missing(&file, "^IMAGE"))?;
                let (data_file, offset) = resolve_pointer(&label, pointer, path, &file)?;
                layout.offset = offset;
                let data_bytes;
                let data: &[u8] = match &data_file {
                    Some(p) if !same_file(p, path) => {
                        // Only as much of the data file as the image needs is read (the sizes
                        // are checked against the file's length first).
                        let io = |source| ImportError::Io { path: p.clone(), source };
                        let len = std::fs::metadata(p).map_err(io)?.len();
                        let len = usize::try_from(len).unwrap_or(usize::MAX);
                        check_records(&label, len, offset, false, &file)?;
                        let want = layout.end(format).unwrap_or(usize::MAX).min(len);
                        data_bytes = read_prefix(p, want)?;
                        &data_bytes
                    }
                    _ => {
                        check_records(&label, bytes.len(), offset, true, &file)?;
                        &bytes
                    }
                };
                decode(data, layout, format, bits, &file, "^IMAGE")?
            }
        }
    };
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    assemble(&label, &file, raster, &stem)
}

/// Reads a VICAR file (`LBLSIZE=…` at byte 0): the system label gives the layout, the
/// `PROPERTY` groups the camera model and poses, as in a PDS3 label.
pub fn read_vicar(path: &Path) -> Result<Product, ImportError> {
    let bytes = read(path)?;
    vicar_from_bytes(&bytes, &path.display().to_string(), path)
}

fn vicar_from_bytes(bytes: &[u8], file: &str, path: &Path) -> Result<Product, ImportError> {
    let digits: String = bytes
        .get(8..bytes.len().min(40))
        .unwrap_or_default()
        .iter()
        .skip_while(|b| **b == b' ')
        .take_while(|b| b.is_ascii_digit())
        .map(|&b| b as char)
        .collect();
    let lblsize: usize = digits.parse().map_err(|_| ImportError::bad(file, "LBLSIZE", "not a byte count"))?;
    let head = bytes
        .get(..lblsize)
        .ok_or_else(|| ImportError::bad(file, "LBLSIZE", format!("{lblsize} is past the end of the file")))?;
    let label = parse_vicar(&String::from_utf8_lossy(head), file)?;
    let count = |k: &str, default: Option<usize>| -> Result<usize, ImportError> {
        match (label.value(k), default) {
            (Some(v), _) => count_of(v).ok_or_else(|| ImportError::bad(file, k, format!("{v:?} is not a count"))),
            (None, Some(d)) => Ok(d),
            (None, None) => Err(ImportError::missing(file, k)),
        }
    };
    let text =
        |k: &str, default: &str| label.value(k).and_then(Value::as_str).unwrap_or(default).trim().to_ascii_uppercase();
    let (ns, nl, nb) = (count("NS", None)?, count("NL", None)?, count("NB", Some(1))?);
    let (nlb, nbb) = (count("NLB", Some(0))?, count("NBB", Some(0))?);
    let fmt = text("FORMAT", "");
    let (bytes_per, float) = match fmt.as_str() {
        "BYTE" => (1, false),
        "HALF" | "WORD" => (2, false),
        "FULL" | "LONG" => (4, false),
        "REAL" => (4, true),
        "DOUB" => (8, true),
        other => return Err(ImportError::bad(file, "FORMAT", format!("{other:?} is not supported"))),
    };
    let line_bytes = ns
        .checked_mul(bytes_per)
        .and_then(|n| n.checked_add(nbb))
        .ok_or_else(|| ImportError::bad(file, "NS", format!("{ns} samples of {bytes_per} bytes overflow")))?;
    let recsize = count("RECSIZE", Some(line_bytes))?;
    let big_endian = if float { text("REALFMT", "VAX") == "IEEE" } else { text("INTFMT", "LOW") == "HIGH" };
    if float && text("REALFMT", "VAX") == "VAX" {
        return Err(ImportError::bad(file, "REALFMT", "VAX floating point is not supported"));
    }
    if nb > 1 && text("ORG", "BSQ") != "BSQ" {
        return Err(ImportError::bad(file, "ORG", "only band-sequential files with several bands are supported"));
    }
    let suffix = recsize
        .checked_sub(line_bytes)
        .ok_or_else(|| ImportError::bad(file, "RECSIZE", format!("{recsize} is shorter than a line")))?;
    let format = SampleFormat { bytes: bytes_per, big_endian, float, signed: bytes_per > 1 };
    let offset = nlb
        .checked_mul(recsize)
        .and_then(|n| n.checked_add(lblsize))
        .ok_or_else(|| ImportError::bad(file, "NLB", "overflow"))?;
    let layout = Layout { offset, width: ns, height: nl, prefix: nbb, suffix };
    let raster = decode(bytes, layout, format, (bytes_per * 8).min(16) as u8, file, "NL")?;
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    assemble(&label, file, raster, &stem)
}

/// The record keywords against the file that holds the image: a file of `FIXED_LENGTH` records
/// is `FILE_RECORDS × RECORD_BYTES` bytes long, and the image of an attached label starts after
/// its `LABEL_RECORDS`. (A wrong `RECORD_BYTES` would otherwise move the image silently.)
fn check_records(label: &Block, data_len: usize, offset: usize, attached: bool, file: &str) -> Result<(), ImportError> {
    let fixed =
        label.value("RECORD_TYPE").and_then(Value::as_str).is_some_and(|t| t.eq_ignore_ascii_case("FIXED_LENGTH"));
    let Some(record_bytes) = label.value("RECORD_BYTES").and_then(count_of).filter(|n| *n > 0) else { return Ok(()) };
    if fixed && let Some(records) = label.value("FILE_RECORDS").and_then(count_of) {
        let expected = records.checked_mul(record_bytes);
        if expected != Some(data_len) {
            return Err(ImportError::bad(
                file,
                "FILE_RECORDS",
                format!(
                    "{records} records of RECORD_BYTES = {record_bytes} are not the {data_len} bytes of the data file"
                ),
            ));
        }
    }
    if attached && let Some(label_records) = label.value("LABEL_RECORDS").and_then(count_of) {
        let label_end = label_records.saturating_mul(record_bytes);
        if offset < label_end {
            return Err(ImportError::bad(
                file,
                "^IMAGE",
                format!("byte {} is inside the label ({label_records} records of {record_bytes} bytes)", offset + 1),
            ));
        }
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

fn count_of(v: &Value) -> Option<usize> {
    let x = v.as_f64()?;
    (x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x < 1e15).then_some(x as usize)
}

/// The number of one bits of a PDS bit mask (`2#0000111111111111#`, or a plain integer).
fn bit_mask_ones(v: &Value) -> Option<usize> {
    let s = match v {
        Value::Number { value, .. } => {
            return (value.is_finite() && *value >= 0.0).then(|| (*value as u64).count_ones() as usize);
        }
        Value::Symbol(s) | Value::Text(s) => s,
        Value::List(_) => return None,
    };
    let mut parts = s.split('#');
    // `from_str_radix` panics outside 2..=36: a label's radix is checked first.
    let radix: u32 = parts.next()?.trim().parse().ok().filter(|r| (2..=36).contains(r))?;
    let digits = parts.next()?;
    u64::from_str_radix(digits, radix).ok().map(|m| m.count_ones() as usize)
}

/// The data file and byte offset an `^IMAGE` pointer names.
fn resolve_pointer(
    label: &Block,
    pointer: &Value,
    path: &Path,
    file: &str,
) -> Result<(Option<PathBuf>, usize), ImportError> {
    let record_bytes = || -> Result<usize, ImportError> {
        let v = label.value("RECORD_BYTES").ok_or_else(|| ImportError::missing(file, "RECORD_BYTES"))?;
        count_of(v)
            .filter(|n| *n > 0)
            .ok_or_else(|| ImportError::bad(file, "RECORD_BYTES", format!("{v:?} is not a positive count")))
    };
    let locate = |v: &Value| -> Result<usize, ImportError> {
        let Value::Number { value, unit } = v else {
            return Err(ImportError::bad(file, "^IMAGE", format!("{v:?} is not a record or byte number")));
        };
        let n = count_of(v).filter(|n| *n >= 1).ok_or_else(|| {
            ImportError::bad(file, "^IMAGE", format!("{value} is not a 1-based record or byte number"))
        })?;
        match unit.as_deref() {
            Some(u) if u.eq_ignore_ascii_case("BYTES") => Ok(n - 1),
            None => {
                (n - 1).checked_mul(record_bytes()?).ok_or_else(|| ImportError::bad(file, "^IMAGE", "offset overflows"))
            }
            Some(u) => Err(ImportError::bad(file, "^IMAGE", format!("unit <{u}> is not <BYTES>"))),
        }
    };
    let data_file = |name: &str| -> Result<PathBuf, ImportError> {
        // PDS3 names a file beside the label: a bare name, never a path.
        if name.is_empty() || name.contains(['/', '\\']) || name == ".." || name == "." {
            return Err(ImportError::bad(file, "^IMAGE", format!("{name:?} is not a file name beside the label")));
        }
        let dir = path.parent().unwrap_or_else(|| Path::new("."));
        let candidates = [name.to_owned(), name.to_ascii_uppercase(), name.to_ascii_lowercase()];
        candidates
            .iter()
            .map(|n| dir.join(n))
            .find(|p| p.is_file())
            .ok_or_else(|| ImportError::bad(file, "^IMAGE", format!("data file {name:?} is not beside the label")))
    };
    match pointer {
        Value::Number { .. } => Ok((None, locate(pointer)?)),
        Value::Text(name) | Value::Symbol(name) => Ok((Some(data_file(name)?), 0)),
        Value::List(items) => match items.as_slice() {
            [Value::Text(name) | Value::Symbol(name)] => Ok((Some(data_file(name)?), 0)),
            [Value::Text(name) | Value::Symbol(name), at] => Ok((Some(data_file(name)?), locate(at)?)),
            _ => Err(ImportError::bad(file, "^IMAGE", format!("{pointer:?} is not (\"file\", n)"))),
        },
    }
}

/// A keyword anywhere: at the top of the label first, then in the first group that has it (VICAR
/// files keep identification keywords in property groups).
fn find_value<'a>(label: &'a Block, keyword: &str) -> Option<&'a Value> {
    if let Some(v) = label.value(keyword) {
        return Some(v);
    }
    let mut blocks = Vec::new();
    label.find_blocks(&|_| true, &mut blocks);
    blocks.into_iter().find_map(|b| b.value(keyword))
}

fn vector3(group: &Block, keyword: &str, gname: &str, file: &str) -> Result<Vector3<f64>, ImportError> {
    let kw = format!("{gname}.{keyword}");
    let v = group.value(keyword).ok_or_else(|| ImportError::missing(file, kw.clone()))?;
    match v.numbers().as_deref() {
        Some([x, y, z]) if x.is_finite() && y.is_finite() && z.is_finite() => Ok(Vector3::new(*x, *y, *z)),
        _ => Err(ImportError::bad(file, kw, format!("{v:?} is not a vector of three numbers"))),
    }
}

/// The `GEOMETRIC_CAMERA_MODEL` group read: the model in its own frame, that frame, and the
/// group's name (for errors).
pub(crate) struct ModelGroup {
    pub model: CameraModel,
    pub frame: FrameRef,
    pub group: String,
}

/// The component ids each model type's `MODEL_COMPONENT_n` are in, when `MODEL_COMPONENT_ID`
/// says.
const COMPONENT_IDS: [&str; 9] = ["C", "A", "H", "V", "O", "R", "E", "T", "P"];

/// The `GEOMETRIC_CAMERA_MODEL` group: the model in its own frame, and that frame.
pub(crate) fn read_model_group(label: &Block, file: &str) -> Result<ModelGroup, ImportError> {
    let group = label
        .find_block(&|n| n.to_ascii_uppercase().starts_with("GEOMETRIC_CAMERA_MODEL"))
        .ok_or_else(|| ImportError::missing(file, "GEOMETRIC_CAMERA_MODEL"))?;
    let g = group.name.as_str();
    let kind = group
        .value("MODEL_TYPE")
        .and_then(Value::as_str)
        .ok_or_else(|| ImportError::missing(file, format!("{g}.MODEL_TYPE")))?
        .trim()
        .to_ascii_uppercase();
    let comp = |k: usize| {
        let v = vector3(group, &format!("MODEL_COMPONENT_{k}"), g, file)?;
        match k {
            2 => axis(v, file, &format!("{g}.MODEL_COMPONENT_{k}")),
            5 => axis(v, file, &format!("{g}.MODEL_COMPONENT_{k}")),
            _ => Ok(v),
        }
    };
    let scalar = |k: usize| -> Result<f64, ImportError> {
        let kw = format!("{g}.MODEL_COMPONENT_{k}");
        let v = group.value(&format!("MODEL_COMPONENT_{k}")).ok_or_else(|| ImportError::missing(file, kw.clone()))?;
        v.items()
            .first()
            .and_then(|x| x.as_f64())
            .filter(|x| x.is_finite())
            .ok_or_else(|| ImportError::bad(file, kw, format!("{v:?} is not a number")))
    };
    let camera_err =
        |source| ImportError::Camera { file: file.to_owned(), keyword: g.to_owned(), source: Box::new(source) };
    let components = match kind.as_str() {
        "CAHV" => 4,
        "CAHVOR" => 6,
        "CAHVORE" => 9,
        _ => 0,
    };
    if components > 0 {
        check_component_ids(group, g, components, file)?;
    }
    let model = match kind.as_str() {
        "CAHV" => CameraModel::Cahv(Cahv::new(comp(1)?, comp(2)?, comp(3)?, comp(4)?).map_err(camera_err)?),
        "CAHVOR" => CameraModel::Cahvor(
            Cahvor::new(comp(1)?, comp(2)?, comp(3)?, comp(4)?, comp(5)?, comp(6)?).map_err(camera_err)?,
        ),
        "CAHVORE" => {
            let t = scalar(8)?;
            let kind = cahvore_type(t, || scalar(9))
                .map_err(|m| ImportError::bad(file, format!("{g}.MODEL_COMPONENT_8"), m))??;
            CameraModel::Cahvore(
                Cahvore::new(comp(1)?, comp(2)?, comp(3)?, comp(4)?, comp(5)?, comp(6)?, comp(7)?, kind)
                    .map_err(camera_err)?,
            )
        }
        other => {
            return Err(ImportError::bad(
                file,
                format!("{g}.MODEL_TYPE"),
                format!("{other:?} is not a supported model type (CAHV, CAHVOR, CAHVORE)"),
            ));
        }
    };
    let name = group
        .value("REFERENCE_COORD_SYSTEM_NAME")
        .and_then(Value::as_str)
        .ok_or_else(|| ImportError::missing(file, format!("{g}.REFERENCE_COORD_SYSTEM_NAME")))?
        .trim()
        .to_ascii_uppercase();
    let frame = FrameRef { name, index: frame_index(group.value("REFERENCE_COORD_SYSTEM_INDEX")) };
    Ok(ModelGroup { model, frame, group: g.to_owned() })
}

/// Checks `MODEL_COMPONENT_ID`, when given, against the order the model type's components are
/// read in (`C, A, H, V[, O, R[, E, T, P]]`).
fn check_component_ids(group: &Block, g: &str, n: usize, file: &str) -> Result<(), ImportError> {
    let Some(v) = group.value("MODEL_COMPONENT_ID") else { return Ok(()) };
    let ids: Option<Vec<String>> =
        v.items().iter().map(|x| x.as_str().map(|s| s.trim().to_ascii_uppercase())).collect();
    let want = &COMPONENT_IDS[..n];
    // CAHVORE labels may stop at E (7 ids) or name T and P as well (9).
    match ids {
        Some(ids) if ids.len() <= n && ids.len() >= n.min(7) && ids.iter().zip(want).all(|(a, b)| a == b) => Ok(()),
        _ => Err(ImportError::bad(
            file,
            format!("{g}.MODEL_COMPONENT_ID"),
            format!("{v:?} is not the component order {want:?} this importer reads"),
        )),
    }
}

/// How far a model's unit vector (`A`, `O`) as printed may be from unit length (labels print
/// about six significant digits): both are then kept as given (see [`axis`]).
const UNIT_VECTOR_TOLERANCE: f64 = 1e-3;

/// `A` or `O` as given, if it is within [`UNIT_VECTOR_TOLERANCE`] of unit length: JPL's cmod uses
/// them unnormalised (`x = (P − C)·H / (P − C)·A`, `ω = (P − C)·O`); normalising `A` moves pixels
/// by up to `x·(|A| − 1)` (0.013 px on the MSL product), normalising `O` the M2020 fisheye's
/// corners by 0.005 px.
pub(crate) fn axis(v: Vector3<f64>, file: &str, keyword: &str) -> Result<Vector3<f64>, ImportError> {
    let n = v.norm();
    if !n.is_finite() || (n - 1.0).abs() > UNIT_VECTOR_TOLERANCE {
        return Err(ImportError::bad(file, keyword, format!("norm {n} is not 1 (a unit vector is needed)")));
    }
    Ok(v)
}

/// JPL's CAHVORE type number (1 perspective, 2 fisheye, 3 general with the linearity parameter).
pub(crate) fn cahvore_type<E>(
    t: f64,
    parameter: impl FnOnce() -> Result<f64, E>,
) -> Result<Result<CahvoreType, E>, String> {
    match t {
        1.0 => Ok(Ok(CahvoreType::Perspective)),
        2.0 => Ok(Ok(CahvoreType::Fisheye)),
        3.0 => Ok(parameter().map(|p| CahvoreType::General { p })),
        _ => Err(format!("CAHVORE type {t} is not 1 (perspective), 2 (fisheye) or 3 (general)")),
    }
}

/// A pose group: `ORIGIN_OFFSET_VECTOR` and the scalar-first `ORIGIN_ROTATION_QUATERNION`.
fn pose_of(group: &Block, file: &str) -> Result<PoseRecord, ImportError> {
    let g = group.name.as_str();
    let t = vector3(group, "ORIGIN_OFFSET_VECTOR", g, file)?;
    let kw = format!("{g}.ORIGIN_ROTATION_QUATERNION");
    let v = group.value("ORIGIN_ROTATION_QUATERNION").ok_or_else(|| ImportError::missing(file, kw.clone()))?;
    let Some([w, x, y, z]) = v.numbers().and_then(|n| <[f64; 4]>::try_from(n).ok()) else {
        return Err(ImportError::bad(file, kw, format!("{v:?} is not four numbers")));
    };
    let norm = (w * w + x * x + y * y + z * z).sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(ImportError::bad(file, kw, format!("norm {norm} is not 1")));
    }
    Ok(PoseRecord { position_m: [t.x, t.y, t.z], quaternion_wxyz: [w / norm, x / norm, y / norm, z / norm] })
}

fn group_text(b: &Block, keyword: &str) -> Option<String> {
    b.value(keyword).and_then(Value::as_str).map(|s| s.trim().to_ascii_uppercase())
}

/// A frame as a label names it: `*_COORD_SYSTEM_NAME` and, when given, `*_COORD_SYSTEM_INDEX`
/// (the rover motion counter of the frame's instance, or a site number).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FrameRef {
    pub name: String,
    pub index: Option<Vec<f64>>,
}

impl FrameRef {
    /// The same frame: the same name and, when both give an index, the same leading entries.
    fn matches(&self, other: &FrameRef) -> bool {
        self.name == other.name
            && match (&self.index, &other.index) {
                (Some(a), Some(b)) => a.iter().zip(b).all(|(x, y)| x == y),
                _ => true,
            }
    }
}

fn frame_index(v: Option<&Value>) -> Option<Vec<f64>> {
    v.and_then(Value::numbers).filter(|n| !n.is_empty())
}

/// The names of the rover frame the dataset's `model_rover` is in (MSL's navigation frame, MER's
/// rover frame). MSL's `ROVER_MECH_FRAME` is another frame and is not among them.
const ROVER_FRAMES: [&str; 2] = ["ROVER_NAV_FRAME", "ROVER_FRAME"];

fn is_rover_frame(name: &str) -> bool {
    ROVER_FRAMES.contains(&name)
}

/// A coordinate-system group: the pose of `child` in `reference`, `p_reference = R(q)·p_child +
/// offset` (JPL: scalar-first quaternion), or why it cannot be read.
struct FrameLink {
    child: FrameRef,
    reference: FrameRef,
    t_reference_child: Result<Isometry3<f64>, String>,
}

/// Every group that gives a frame in another (`COORDINATE_SYSTEM_NAME`,
/// `REFERENCE_COORD_SYSTEM_NAME`, `ORIGIN_OFFSET_VECTOR`, `ORIGIN_ROTATION_QUATERNION`): MSL's
/// `ROVER_COORD_SYSTEM_PARMS`, `RSM_COORD_SYSTEM_PARMS`, MER's `ROVER_COORDINATE_SYSTEM`,
/// `PMA_COORDINATE_SYSTEM`, …; plus the local-level frame (the site's axes at the rover's origin)
/// from the rover's site pose.
fn frame_links(label: &Block, rover: Option<&RoverPose>, file: &str) -> Vec<FrameLink> {
    let mut blocks = Vec::new();
    label.find_blocks(&|_| true, &mut blocks);
    let mut links: Vec<FrameLink> = blocks
        .into_iter()
        .filter_map(|b| {
            let child = group_text(b, "COORDINATE_SYSTEM_NAME").or_else(|| frame_of_group_name(&b.name))?;
            let reference = group_text(b, "REFERENCE_COORD_SYSTEM_NAME")?;
            b.value("ORIGIN_OFFSET_VECTOR")?;
            Some(FrameLink {
                child: FrameRef { name: child, index: frame_index(b.value("COORDINATE_SYSTEM_INDEX")) },
                reference: FrameRef { name: reference, index: frame_index(b.value("REFERENCE_COORD_SYSTEM_INDEX")) },
                t_reference_child: pose_of(b, file).map(|p| p.to_isometry()).map_err(|e| e.to_string()),
            })
        })
        .collect();
    if let Some(r) = rover {
        let t = r.pose.to_isometry();
        links.push(FrameLink {
            child: r.frame.clone(),
            reference: FrameRef { name: "LOCAL_LEVEL_FRAME".into(), index: r.frame.index.clone() },
            t_reference_child: Ok(Isometry3::from_parts(Translation3::identity(), t.rotation)),
        });
        if !links.iter().any(|l| l.child.matches(&r.frame) && l.reference.name == "SITE_FRAME") {
            links.push(FrameLink { child: r.frame.clone(), reference: r.site.clone(), t_reference_child: Ok(t) });
        }
    }
    links
}

/// The frame a coordinate-system group without `COORDINATE_SYSTEM_NAME` is of, from the group's
/// name: `PMA_COORDINATE_SYSTEM` → `PMA_FRAME`, `RSM_COORD_SYSTEM_PARMS` → `RSM_FRAME`.
fn frame_of_group_name(group: &str) -> Option<String> {
    let g = group.to_ascii_uppercase();
    let stem = g.strip_suffix("_COORDINATE_SYSTEM").or_else(|| g.strip_suffix("_COORD_SYSTEM_PARMS"))?;
    (!stem.is_empty()).then(|| format!("{stem}_FRAME"))
}

/// How many coordinate-system groups a model's frame may be carried through to the rover frame.
const MAX_FRAME_HOPS: usize = 6;

/// `t_rover_frame`: the pose of `frame` in the rover frame, through the label's coordinate-system
/// groups (each used forwards or inverted); `Ok(None)` when no chain of groups reaches the rover
/// frame; an error when a group on the chain cannot be read.
fn t_rover_of(frame: &FrameRef, links: &[FrameLink]) -> Result<Option<Isometry3<f64>>, String> {
    // Breadth-first from the model's frame; each entry holds t_start_here. A group that cannot
    // be read is passed over, and reported only if no chain reaches the rover frame.
    let mut frontier: Vec<(FrameRef, Isometry3<f64>)> = vec![(frame.clone(), Isometry3::identity())];
    let mut seen: Vec<FrameRef> = vec![frame.clone()];
    let mut first_bad: Option<String> = None;
    for _ in 0..=MAX_FRAME_HOPS {
        if let Some((_, t_start_rover)) = frontier.iter().find(|(f, _)| is_rover_frame(&f.name)) {
            // t_rover_start = (t_start_rover)⁻¹.
            return Ok(Some(t_start_rover.inverse()));
        }
        let mut next = Vec::new();
        for (here, t_start_here) in &frontier {
            for l in links {
                let step = if l.child.matches(here) {
                    // here = child: t_here_reference = t_reference_child⁻¹.
                    Some((l.reference.clone(), true))
                } else if l.reference.matches(here) {
                    Some((l.child.clone(), false))
                } else {
                    None
                };
                let Some((there, invert)) = step else { continue };
                if seen.iter().any(|f| f.matches(&there) && f.index == there.index) {
                    continue;
                }
                let t = match &l.t_reference_child {
                    Ok(t) => *t,
                    Err(why) => {
                        first_bad.get_or_insert_with(|| why.clone());
                        continue;
                    }
                };
                let t_here_there = if invert { t.inverse() } else { t };
                seen.push(there.clone());
                next.push((there, t_start_here * t_here_there));
            }
        }
        if next.is_empty() {
            break;
        }
        frontier = next;
    }
    first_bad.map_or(Ok(None), Err)
}

/// The rover's onboard pose in the site frame: the group, its frame and its site.
struct RoverPose {
    pose: PoseRecord,
    frame: FrameRef,
    site: FrameRef,
}

/// The rover's onboard pose in the site frame (`ROVER_COORDINATE_SYSTEM` /
/// `ROVER_COORD_SYSTEM_PARMS` whose reference is `SITE_FRAME`, or not named), if the label has
/// it. A group that gives another frame (`ROVER_MECH_FRAME`) or another reference is not it.
fn rover_pose(label: &Block, file: &str) -> Result<Option<RoverPose>, ImportError> {
    let mut groups = Vec::new();
    label.find_blocks(&|n| n.to_ascii_uppercase().starts_with("ROVER_COORD"), &mut groups);
    let chosen = groups.iter().find(|b| {
        group_text(b, "REFERENCE_COORD_SYSTEM_NAME").is_none_or(|n| n == "SITE_FRAME")
            && group_text(b, "COORDINATE_SYSTEM_NAME").is_none_or(|n| is_rover_frame(&n))
    });
    let Some(b) = chosen else { return Ok(None) };
    Ok(Some(RoverPose {
        pose: pose_of(b, file)?,
        frame: FrameRef {
            name: group_text(b, "COORDINATE_SYSTEM_NAME").unwrap_or_else(|| ROVER_FRAMES[0].to_owned()),
            index: frame_index(b.value("COORDINATE_SYSTEM_INDEX")),
        },
        site: FrameRef { name: "SITE_FRAME".into(), index: frame_index(b.value("REFERENCE_COORD_SYSTEM_INDEX")) },
    }))
}

/// The site's pose in its reference site (`SITE_COORDINATE_SYSTEM`), with that site's index.
fn site_pose(label: &Block, file: &str) -> Result<Option<(u32, PoseRecord)>, ImportError> {
    let Some(b) = label.find_block(&|n| n.to_ascii_uppercase().starts_with("SITE_COORD")) else { return Ok(None) };
    let Some(parent) =
        b.value("REFERENCE_COORD_SYSTEM_INDEX").and_then(|v| v.items().first().and_then(|x| count_of(x)))
    else {
        return Ok(None);
    };
    let parent = u32::try_from(parent).map_err(|_| {
        ImportError::bad(
            file,
            format!("{}.REFERENCE_COORD_SYSTEM_INDEX", b.name),
            format!("{parent} is not a site index"),
        )
    })?;
    Ok(Some((parent, pose_of(b, file)?)))
}

fn mission_of(host: &str) -> String {
    match host.trim().to_ascii_uppercase().as_str() {
        "MSL" => "MSL".into(),
        "MER1" => "MER-B".into(),
        "MER2" => "MER-A".into(),
        "M20" | "M2020" | "MARS2020" => "M2020".into(),
        other => other.to_owned(),
    }
}

/// Carries a model given in `mg.frame` into the rover frame, through the label's
/// coordinate-system groups (see [`t_rover_of`]).
fn to_rover_frame(
    mg: &ModelGroup,
    label: &Block,
    rover: Option<&RoverPose>,
    file: &str,
) -> Result<CameraModel, ImportError> {
    let keyword = format!("{}.REFERENCE_COORD_SYSTEM_NAME", mg.group);
    if is_rover_frame(&mg.frame.name) {
        return Ok(mg.model);
    }
    let links = frame_links(label, rover, file);
    match t_rover_of(&mg.frame, &links) {
        Ok(Some(t_rover_frame)) => Ok(mg.model.transformed(&t_rover_frame)),
        Ok(None) => Err(ImportError::bad(
            file,
            keyword,
            format!(
                "the model is in {}, and no coordinate-system group of the label (COORDINATE_SYSTEM_NAME, \
                 ORIGIN_OFFSET_VECTOR, ORIGIN_ROTATION_QUATERNION, REFERENCE_COORD_SYSTEM_NAME) carries that frame \
                 to the rover frame ({})",
                mg.frame.name,
                ROVER_FRAMES.join(" or ")
            ),
        )),
        Err(why) => Err(ImportError::bad(
            file,
            keyword,
            format!(
                "the model is in {}, and a group needed to carry it to the rover frame is bad: {why}",
                mg.frame.name
            ),
        )),
    }
}

fn assemble(label: &Block, file: &str, raster: Raster, stem: &str) -> Result<Product, ImportError> {
    let text = |k: &str| {
        find_value(label, k).and_then(|v| v.as_str().map(str::to_owned).or_else(|| v.as_f64().map(|x| x.to_string())))
    };
    let instrument_id = text("INSTRUMENT_ID").ok_or_else(|| ImportError::missing(file, "INSTRUMENT_ID"))?;
    let (instrument, eye) = classify_instrument(&instrument_id, text("FRAME_ID").as_deref());
    let sol_v =
        find_value(label, "PLANET_DAY_NUMBER").ok_or_else(|| ImportError::missing(file, "PLANET_DAY_NUMBER"))?;
    let sol = count_of(sol_v)
        .and_then(|s| u32::try_from(s).ok())
        .ok_or_else(|| ImportError::bad(file, "PLANET_DAY_NUMBER", format!("{sol_v:?} is not a sol")))?;
    let start_utc = text("START_TIME").ok_or_else(|| ImportError::missing(file, "START_TIME"))?;
    let tdb_s = utc_to_tdb(&start_utc).map_err(|m| ImportError::bad(file, "START_TIME", m))?;
    let counter =
        find_value(label, "ROVER_MOTION_COUNTER").ok_or_else(|| ImportError::missing(file, "ROVER_MOTION_COUNTER"))?;
    let (site, drive) = match counter.items().as_slice() {
        [s, d, ..] => {
            match (count_of(s).and_then(|x| u32::try_from(x).ok()), count_of(d).and_then(|x| u32::try_from(x).ok())) {
                (Some(s), Some(d)) => (s, d),
                _ => {
                    return Err(ImportError::bad(
                        file,
                        "ROVER_MOTION_COUNTER",
                        format!("{counter:?} does not begin with site, drive"),
                    ));
                }
            }
        }
        _ => {
            return Err(ImportError::bad(
                file,
                "ROVER_MOTION_COUNTER",
                format!("{counter:?} does not begin with site, drive"),
            ));
        }
    };
    let rover = rover_pose(label, file)?;
    // The telemetry pose is the image's t_site_rover for the site the rover motion counter names.
    if let Some(r) = &rover
        && let Some(first) = r.site.index.as_ref().and_then(|i| i.first())
        && *first != f64::from(site)
    {
        return Err(ImportError::bad(
            file,
            "ROVER_COORDINATE_SYSTEM.REFERENCE_COORD_SYSTEM_INDEX",
            format!("the rover pose is in site {first}, but ROVER_MOTION_COUNTER says site {site}"),
        ));
    }
    let mg = read_model_group(label, file)?;
    let model_rover = to_rover_frame(&mg, label, rover.as_ref(), file)?;
    let model_frame = mg.frame.name.clone();
    let telemetry_pose = rover.map(|r| r.pose);
    let mast_az_el_deg =
        label.find_block(&|n| n.to_ascii_uppercase().starts_with("ROVER_DERIVED_GEOMETRY")).and_then(|g| {
            let az = g.value("INSTRUMENT_AZIMUTH")?.as_f64()?;
            let el = g.value("INSTRUMENT_ELEVATION")?.as_f64()?;
            (az.is_finite() && el.is_finite()).then_some([az, el])
        });
    Ok(Product {
        id: text("PRODUCT_ID").unwrap_or_else(|| stem.to_owned()),
        source: file.to_owned(),
        mission: text("INSTRUMENT_HOST_ID").map(|h| mission_of(&h)).unwrap_or_else(|| "unknown".into()),
        instrument_id,
        instrument,
        eye,
        model_rover,
        model_frame,
        sol,
        start_utc,
        tdb_s,
        sclk: text("SPACECRAFT_CLOCK_START_COUNT"),
        site,
        drive,
        telemetry_pose,
        site_pose: site_pose(label, file)?,
        mast_az_el_deg,
        raster,
        notes: Vec::new(),
        model_grid: None,
    })
}

/// UTC (ISO 8601, calendar or ordinal, `Z` optional) → TDB seconds past J2000.
pub(crate) fn utc_to_tdb(utc: &str) -> Result<f64, String> {
    let epoch = mars_frames::time::parse_utc(utc.trim()).map_err(|e| e.to_string())?;
    Ok(mars_frames::time::tdb_seconds_past_j2000(epoch))
}
