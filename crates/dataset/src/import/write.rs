//! Products → a dataset: cameras by instrument and size, sites, stereo partners, PNG images.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::import::{ImportError, Product, read_m2020_json, read_pds3};
use crate::manifest::{
    CameraRecord, Eye, FORMAT_VERSION, ImagePurpose, ImageRecord, LandingSite, Manifest, SiteRecord, TelemetryFiles,
};
use crate::write::DatasetWriter;

/// Two images of a stereo pair may differ in time by this much (their `tdb_s` is then set to the
/// left image's, as the dataset requires one time per pair). The ids, which must match but for
/// the eye, already carry the spacecraft clock to the second.
pub const STEREO_TIME_TOLERANCE_S: f64 = 1.0;

/// What to write besides the products.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportConfig {
    /// The dataset's name.
    pub name: String,
    /// The a-priori landing site; `None` = the mission's nominal site (see `docs/import.md`).
    pub landing_site: Option<LandingSite>,
}

impl Default for ImportConfig {
    fn default() -> Self {
        Self { name: "imported".into(), landing_site: None }
    }
}

/// What an import did.
#[derive(Debug)]
pub struct ImportReport {
    /// The dataset directory written.
    pub dataset: PathBuf,
    /// Product ids imported, in the dataset's (time) order.
    pub imported: Vec<String>,
    /// Files that could not be imported, each with why.
    pub failed: Vec<(PathBuf, ImportError)>,
    /// Stereo pairs found, (left, right).
    pub pairs: Vec<(String, String)>,
}

/// Reads one product: a `.json` as Mars 2020 metadata, anything else as a PDS3 label (attached
/// or detached) or a VICAR file.
pub fn read_product(path: &Path) -> Result<Product, ImportError> {
    let is_json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json { read_m2020_json(path) } else { read_pds3(path) }
}

/// The nominal landing site of a mission (a-priori, with a generous sigma).
fn nominal_site(mission: &str) -> LandingSite {
    let (name, lat, lon, r, utc) = match mission {
        "MSL" => ("Bradbury Landing", -4.5895, 137.4417, 3_391_400.0, "2012-08-06T05:17:57"),
        "M2020" => ("Octavia E. Butler Landing", 18.4447, 77.4508, 3_393_400.0, "2021-02-18T20:55:00"),
        "MER-A" => ("Columbia Memorial Station", -14.5684, 175.4726, 3_392_900.0, "2004-01-04T04:35:00"),
        "MER-B" => ("Challenger Memorial Station", -1.9462, 354.4734, 3_394_400.0, "2004-01-25T05:05:00"),
        _ => ("unknown", 0.0, 0.0, 3_396_190.0, "2000-01-01T12:00:00"),
    };
    LandingSite {
        name: name.into(),
        lander_ocentric_deg_deg_m: [lat, lon, r],
        lander_sigma_m: 1000.0,
        rotation_model: "li2004".into(),
        landing_utc: utc.into(),
    }
}

/// The key that pairs a left and a right product: the id with its eye letter blanked, where
/// the eye letter is the only `L`/`R` position at which the two ids differ.
fn differs_only_in_eye(a: &str, b: &str) -> bool {
    if a.len() != b.len() {
        return false;
    }
    let diffs: Vec<(u8, u8)> = a.bytes().zip(b.bytes()).filter(|(x, y)| x != y).collect();
    matches!(diffs.as_slice(), [(x, y)] if matches!((x.to_ascii_uppercase(), y.to_ascii_uppercase()), (b'L', b'R') | (b'R', b'L')))
}

/// Stereo pairs (left index, right index) among products: left and right eyes of the same
/// instrument class and mission, ids that differ only in the eye letter, times within
/// [`STEREO_TIME_TOLERANCE_S`].
pub fn stereo_pairs(products: &[Product]) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    let mut taken = vec![false; products.len()];
    for (i, l) in products.iter().enumerate() {
        if l.eye != Eye::Left {
            continue;
        }
        let found = products.iter().enumerate().find(|(k, r)| {
            !taken[*k]
                && r.eye == Eye::Right
                && r.instrument == l.instrument
                && r.mission == l.mission
                && (r.tdb_s - l.tdb_s).abs() <= STEREO_TIME_TOLERANCE_S
                && differs_only_in_eye(&l.id, &r.id)
        });
        if let Some((k, _)) = found {
            taken[k] = true;
            taken[i] = true;
            pairs.push((i, k));
        }
    }
    pairs
}

/// The same product read twice (its detached and its attached label): the same model, size and
/// time.
fn same_product(a: &Product, b: &Product) -> bool {
    a.model_rover == b.model_rover
        && (a.raster.width, a.raster.height) == (b.raster.width, b.raster.height)
        && a.tdb_s == b.tdb_s
}

fn file_id(id: &str) -> String {
    id.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' }).collect()
}

/// Imports products into a dataset at `out`. A file that cannot be read (or that duplicates a
/// product already read, or belongs to another mission than the first) is listed in the report
/// and the others are still imported; it is an error only if none can be.
pub fn import_products(files: &[PathBuf], out: &Path, config: &ImportConfig) -> Result<ImportReport, ImportError> {
    let mut products: Vec<Product> = Vec::new();
    let mut failed = Vec::new();
    for f in files {
        match read_product(f) {
            // The detached label and the attached one of the same product: read once. Another
            // product under the same id (another model or size) cannot be told apart: named.
            Ok(p) if products.iter().any(|q| q.id == p.id) => {
                if let Some(q) = products.iter().find(|q| q.id == p.id && !same_product(q, &p)) {
                    failed.push((
                        f.clone(),
                        ImportError::bad(
                            &p.source,
                            "PRODUCT_ID",
                            format!("{} is already imported from {} with another camera model or size", p.id, q.source),
                        ),
                    ));
                }
            }
            Ok(p) => {
                if let Some(first) = products.first()
                    && first.mission != p.mission
                {
                    failed.push((
                        f.clone(),
                        ImportError::bad(
                            &p.source,
                            "INSTRUMENT_HOST_ID",
                            format!("{} is not {}, the mission of this dataset", p.mission, first.mission),
                        ),
                    ));
                    continue;
                }
                products.push(p);
            }
            Err(e) => failed.push((f.clone(), e)),
        }
    }
    if products.is_empty() {
        return Err(ImportError::NothingImported { failures: failed.iter().map(|(_, e)| e.to_string()).collect() });
    }
    products.sort_by(|a, b| a.tdb_s.total_cmp(&b.tdb_s).then_with(|| a.id.cmp(&b.id)));
    let pair_idx = stereo_pairs(&products);
    let mut partner: HashMap<usize, usize> = HashMap::new();
    for &(l, r) in &pair_idx {
        partner.insert(l, r);
        partner.insert(r, l);
        products[r].tdb_s = products[l].tdb_s;
    }
    // The right image's time may have moved by up to the tolerance: restore time order.
    let mut order: Vec<usize> = (0..products.len()).collect();
    order.sort_by(|&a, &b| {
        products[a].tdb_s.total_cmp(&products[b].tdb_s).then_with(|| products[a].id.cmp(&products[b].id))
    });

    let writer = DatasetWriter::create(out)?;
    let mut cameras: BTreeMap<String, CameraRecord> = BTreeMap::new();
    let mut sites: BTreeMap<u32, SiteRecord> = BTreeMap::new();
    let mut site_parent: HashMap<u32, (u32, crate::manifest::PoseRecord)> = HashMap::new();
    let mut images = Vec::new();
    for &k in &order {
        let p = &products[k];
        let (w, h) = (p.raster.width, p.raster.height);
        // One camera per instrument, image size and depth (products of one instrument may come
        // at 8 and at 12–16 bits).
        let bits = p.raster.bits.clamp(1, 16);
        let mut cam_id = format!("{}_{w}x{h}", p.instrument_id);
        if cameras.get(&cam_id).is_some_and(|c| c.bits != bits) {
            cam_id = format!("{cam_id}_{bits}bit");
        }
        cameras.entry(cam_id.clone()).or_insert(CameraRecord {
            id: cam_id.clone(),
            instrument: p.instrument,
            eye: p.eye,
            width: w,
            height: h,
            bits,
        });
        sites.entry(p.site).or_insert(SiteRecord { id: p.site, sol: p.sol, parent: None, telemetry_pose: None });
        if let Some(sp) = p.site_pose {
            site_parent.entry(p.site).or_insert(sp);
        }
        let rel = format!("images/{}.png", file_id(&p.id));
        let gray = p.raster.to_gray().map_err(|source| ImportError::Camera {
            file: p.source.clone(),
            keyword: "image".into(),
            source: Box::new(source),
        })?;
        let target = writer.prepare(&rel)?;
        let written = if p.raster.is_8bit() { gray.write_png_u8(&target) } else { gray.write_png_u16(&target) };
        written.map_err(|source| ImportError::Camera {
            file: target.display().to_string(),
            keyword: "image".into(),
            source: Box::new(source),
        })?;
        images.push(ImageRecord {
            id: p.id.clone(),
            file: rel,
            camera: cam_id,
            model_rover: p.model_rover,
            sol: p.sol,
            tdb_s: p.tdb_s,
            site: p.site,
            drive: p.drive,
            purpose: ImagePurpose::Other,
            telemetry_pose: p.telemetry_pose,
            stereo_partner: partner.get(&k).map(|&o| products[o].id.clone()),
            mast_az_el_deg: p.mast_az_el_deg,
        });
    }
    // A site's pose in its parent is kept when the parent site is in the dataset too.
    let present: Vec<u32> = sites.keys().copied().collect();
    for (id, (parent, pose)) in site_parent {
        if parent < id
            && present.contains(&parent)
            && let Some(s) = sites.get_mut(&id)
        {
            s.parent = Some(parent);
            s.telemetry_pose = Some(pose);
        }
    }
    let mission = products[0].mission.clone();
    let manifest = Manifest {
        format_version: FORMAT_VERSION,
        name: config.name.clone(),
        mission: mission.clone(),
        scenario: None,
        seed: None,
        landing_site: config.landing_site.clone().unwrap_or_else(|| nominal_site(&mission)),
        cameras: cameras.into_values().collect(),
        rover: None,
        sites: sites.into_values().collect(),
        drives: Vec::new(),
        images,
        telemetry: TelemetryFiles::default(),
        orbital_images: Vec::new(),
        orbital_dtms: Vec::new(),
        landmarks: Vec::new(),
        truth: None,
        radio: None,
    };
    let dataset = writer.finish(&manifest)?;
    Ok(ImportReport {
        dataset,
        imported: order.iter().map(|&k| products[k].id.clone()).collect(),
        failed,
        pairs: pair_idx.iter().map(|&(l, r)| (products[l].id.clone(), products[r].id.clone())).collect(),
    })
}
