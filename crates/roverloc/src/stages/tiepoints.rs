//! The `tiepoints` section of `report.json`: per kind of tie (`intra_stereo`, `inter_stereo`,
//! `cross_site`) the number of ties, `error_px_rms` and `error_px_p95` against truth, and
//! `outlier_rate` (ties more than 2 px from truth that survived the checks).
//!
//! Scoring needs, for every tie, the true position in the second image of the first image's
//! pixel: [`TieTruth`] holds the true S-frame camera models (`truth/camera_models.ron`) and the
//! true range images (`truth/range/`) of the images tied. The first image's pixel is carried to
//! the surface along its true ray by its true range, projected into the second image through its
//! true model, and checked for occlusion against the second image's own range image. Without range
//! images the section is left out.
//!
//! The network scored is built from the same images as the bundle adjustment's (panoramas and site
//! links with an onboard pose, [`network_images`]), by the same `tiepoints` calls.

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use camera::{CameraModel, GrayImage};
use dataset::manifest::ImagePurpose;
use dataset::range::RangeImage;
use dataset::{Dataset, Truth};
use nalgebra::{Isometry3, Point2, Translation3};
use onboard_sapp::OnboardSolution;
use serde::Serialize;
use tiepoints::{
    ImageRole, KindScore, Network, NetworkConfig, NetworkImage, OrientationUncertainty, PlanConfig, Tie, TieKind,
    TruthOfTie, build_network, plan_pairs_with_roles, score_ties,
};

/// The report section.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TiepointsReport {
    /// Scores by kind: `intra_stereo`, `inter_stereo`, `cross_site`.
    #[serde(flatten)]
    pub kinds: BTreeMap<String, KindScore>,
    /// Image pairs matched.
    pub pairs: usize,
    /// Tracks (network points) in the network.
    pub points: usize,
    /// Observations in the network.
    pub observations: usize,
    /// Cross-site ties by the geometry of their image pair (`same_direction`, `oblique`,
    /// `opposite`, `vo_bridge`), found without help (no truth, no manual seed).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub cross_site_by_geometry: BTreeMap<String, usize>,
}

/// Scores a network; `truth` gives each tie's true position in its second image (scoring only:
/// the network was built without it).
pub fn score(network: &Network, truth: impl Fn(&Tie) -> TruthOfTie) -> TiepointsReport {
    TiepointsReport {
        kinds: score_ties(&network.ties, truth),
        pairs: network.pairs.len(),
        points: network.points,
        observations: network.observations.len(),
        cross_site_by_geometry: BTreeMap::new(),
    }
}

/// An occlusion test tolerance: the second image sees the point when its range there is no
/// shorter than the point's distance by more than this share of it (or 5 cm).
const HIDDEN_FRACTION: f64 = 0.02;

/// The truth that scores ties: true S-frame models and range images, by image id.
#[derive(Debug, Clone, Default)]
pub struct TieTruth {
    models_s: BTreeMap<String, CameraModel>,
    ranges: BTreeMap<String, RangeImage>,
}

impl TieTruth {
    /// Loads the true models and range images of `images` (ids); `None` when the dataset has no
    /// range images. An image without a true model or range image leaves its ties unscored.
    pub fn load<'a>(truth: &Truth, images: impl IntoIterator<Item = &'a str>) -> Result<Option<Self>> {
        if truth.range_dir.is_none() {
            return Ok(None);
        }
        let mut out = Self::default();
        for id in images {
            let Some(m) = truth.camera_model(id) else { continue };
            let Some(r) = truth.range_image(id).with_context(|| format!("true range image of {id}"))? else {
                continue;
            };
            out.models_s.insert(id.to_string(), m.model_s);
            out.ranges.insert(id.to_string(), r);
        }
        Ok(Some(out))
    }

    /// Builds from parts (tests, or truth from elsewhere).
    pub fn from_parts(models_s: BTreeMap<String, CameraModel>, ranges: BTreeMap<String, RangeImage>) -> Self {
        Self { models_s, ranges }
    }

    /// The true S-frame point seen by `pixel` of `image` (`None`: unknown image, sky, or an
    /// occlusion edge under the pixel).
    pub fn point_of(&self, image: &str, pixel: &Point2<f64>) -> Option<nalgebra::Vector3<f64>> {
        let (m, r) = (self.models_s.get(image)?, self.ranges.get(image)?);
        let ray = m.unproject(pixel).ok()?;
        let near = r.at(pixel.x, pixel.y)?;
        let range = r.bilinear(pixel.x, pixel.y, 0.05 * near.max(1.0))?;
        Some(ray.at(range))
    }

    /// Where the truth puts the first image's pixel of `tie` in its second image.
    pub fn of(&self, tie: &Tie) -> TruthOfTie {
        let pa = Point2::new(tie.pixel_a[0], tie.pixel_a[1]);
        let Some(x) = self.point_of(&tie.image_a, &pa) else { return TruthOfTie::Unknown };
        let (Some(mb), Some(rb)) = (self.models_s.get(&tie.image_b), self.ranges.get(&tie.image_b)) else {
            return TruthOfTie::Unknown;
        };
        let Ok(q) = mb.project(&x) else { return TruthOfTie::Hidden };
        let inside = q.x >= -0.5 && q.y >= -0.5 && q.x <= rb.width as f64 - 0.5 && q.y <= rb.height as f64 - 0.5;
        if !inside {
            return TruthOfTie::Hidden;
        }
        let Ok(ray_b) = mb.unproject(&q) else { return TruthOfTie::Unknown };
        let dist = (x - ray_b.origin).norm();
        // The range B sees there (nearest pixel: an edge must not be smoothed into visibility).
        match rb.at(q.x, q.y) {
            Some(seen) if seen < dist - (HIDDEN_FRACTION * dist).max(0.05) => TruthOfTie::Hidden,
            Some(_) => TruthOfTie::At([q.x, q.y]),
            None => TruthOfTie::Unknown,
        }
    }
}

/// The images of the network and what `tiepoints` needs of each, as the bundle adjustment takes
/// them: panoramas and site links (and, with `with_vo`, the visual-odometry Hazcam pairs) that
/// have an onboard pose, in time order.
pub struct NetworkInput {
    /// The pixels, one per image.
    pub images: Vec<GrayImage>,
    /// What the network needs of each image besides its pixels.
    pub records: Vec<NetworkRecord>,
    /// Role of each image in pair planning (visual-odometry images are traverse images).
    pub roles: Vec<ImageRole>,
}

/// One image of [`NetworkInput`].
#[derive(Debug, Clone)]
pub struct NetworkRecord {
    /// Image id.
    pub id: String,
    /// Camera model in the rover frame (as recorded).
    pub model_rover: CameraModel,
    /// Onboard rover pose in the S frame.
    pub t_s_rover: Isometry3<f64>,
    /// Its σ.
    pub pose_sigma: OrientationUncertainty,
    /// Index of the stereo partner.
    pub stereo_partner: Option<usize>,
}

impl NetworkInput {
    /// The `tiepoints` view of the images.
    pub fn network_images(&self) -> Vec<NetworkImage<'_>> {
        self.records
            .iter()
            .zip(&self.images)
            .map(|(r, image)| NetworkImage {
                id: r.id.clone(),
                image,
                model_rover: r.model_rover,
                t_s_rover: r.t_s_rover,
                pose_sigma: r.pose_sigma,
                stereo_partner: r.stereo_partner,
            })
            .collect()
    }
}

/// Reads the network's images (see [`NetworkInput`]).
pub fn network_images(ds: &Dataset, onboard: &OnboardSolution, with_vo: bool) -> Result<NetworkInput> {
    let mut recs: Vec<&dataset::manifest::ImageRecord> = ds
        .manifest
        .images
        .iter()
        .filter(|i| {
            matches!(i.purpose, ImagePurpose::Panorama | ImagePurpose::SiteLink)
                || (with_vo && i.purpose == ImagePurpose::VisualOdometry)
        })
        .filter(|i| onboard.image_poses.contains_key(&i.id))
        .collect();
    recs.sort_by(|a, b| a.tdb_s.total_cmp(&b.tdb_s).then_with(|| a.id.cmp(&b.id)));
    let index: BTreeMap<&str, usize> = recs.iter().enumerate().map(|(k, r)| (r.id.as_str(), k)).collect();
    let mut out = NetworkInput { images: Vec::new(), records: Vec::new(), roles: Vec::new() };
    for r in &recs {
        let path = ds.path(&r.file);
        out.images.push(GrayImage::read_png(&path).with_context(|| format!("reading image {}", path.display()))?);
        let pc = onboard.image_poses[&r.id];
        let iso = Isometry3::from_parts(Translation3::from(pc.t_s_rover.translation()), pc.t_s_rover.rotation());
        let sigma = OrientationUncertainty {
            position_sigma_m: pc.position_cov_s_m2.trace().max(0.0).sqrt() / 3f64.sqrt(),
            attitude_sigma_rad: pc.heading_sigma_rad.hypot(pc.tilt_sigma_rad),
        };
        let partner = r.stereo_partner.as_deref().and_then(|p| index.get(p).copied());
        out.records.push(NetworkRecord {
            id: r.id.clone(),
            model_rover: r.model_rover,
            t_s_rover: iso,
            pose_sigma: sigma,
            stereo_partner: partner,
        });
        out.roles.push(if r.purpose == ImagePurpose::VisualOdometry {
            ImageRole::Traverse
        } else {
            ImageRole::Station
        });
    }
    Ok(out)
}

/// The geometry of a cross-site image pair: `vo_bridge` when either image is a traverse
/// (visual-odometry) image, else by the angle between the two boresights: `same_direction`
/// (< 60°), `opposite` (> 120°) or `oblique`.
pub fn pair_geometry(a: &NetworkImage<'_>, b: &NetworkImage<'_>, traverse: bool) -> &'static str {
    if traverse {
        return "vo_bridge";
    }
    let axis = |im: &NetworkImage<'_>| {
        let c = Point2::new(im.image.width() as f64 / 2.0, im.image.height() as f64 / 2.0);
        im.model_s().unproject(&c).ok().map(|r| r.direction)
    };
    match (axis(a), axis(b)) {
        (Some(x), Some(y)) => {
            let deg = x.angle(&y).to_degrees();
            if deg < 60.0 {
                "same_direction"
            } else if deg > 120.0 {
                "opposite"
            } else {
                "oblique"
            }
        }
        _ => "oblique",
    }
}

/// The stage: the network of the bundle adjustment's images built on the onboard poses, scored
/// against the true range images. `Ok(None)` when the truth has no range images.
pub fn run(ds: &Dataset, onboard: &OnboardSolution, truth: &Truth) -> Result<Option<TiepointsReport>> {
    if truth.range_dir.is_none() {
        return Ok(None);
    }
    let input = network_images(ds, onboard, false)?;
    let images = input.network_images();
    let pairs = plan_pairs_with_roles(&images, &input.roles, &PlanConfig::default());
    let network = build_network(&images, &pairs, &NetworkConfig::default()).context("tie-point network")?;
    let Some(tt) = TieTruth::load(truth, images.iter().map(|i| i.id.as_str()))? else { return Ok(None) };
    let mut report = score(&network, |t| tt.of(t));
    let index: BTreeMap<&str, usize> = images.iter().enumerate().map(|(k, i)| (i.id.as_str(), k)).collect();
    for t in network.ties.iter().filter(|t| t.kind == TieKind::CrossSite) {
        let (Some(&a), Some(&b)) = (index.get(t.image_a.as_str()), index.get(t.image_b.as_str())) else { continue };
        let traverse = input.roles[a] == ImageRole::Traverse || input.roles[b] == ImageRole::Traverse;
        *report
            .cross_site_by_geometry
            .entry(pair_geometry(&images[a], &images[b], traverse).to_string())
            .or_insert(0) += 1;
    }
    Ok(Some(report))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use camera::cahv::Cahv;
    use nalgebra::{Matrix3, Vector3};

    #[test]
    fn the_section_names_each_kind_and_its_fields() {
        let tie = Tie {
            kind: TieKind::CrossSite,
            image_a: "a".into(),
            image_b: "b".into(),
            pixel_a: [1.0, 2.0],
            pixel_b: [3.0, 4.0],
            sigma_px: 0.1,
            point: Some(0),
        };
        let net = Network { ties: vec![tie], ..Network::default() };
        // Truth 0.5 px away along the sample axis.
        let r = score(&net, |_| TruthOfTie::At([3.5, 4.0]));
        let json = serde_json::to_value(&r).unwrap();
        let cs = &json["cross_site"];
        assert_eq!(cs["ties"], 1);
        assert!((cs["error_px_rms"].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(cs["outlier_rate"].as_f64().unwrap(), 0.0);
        assert_eq!(json["intra_stereo"]["ties"], 0);
    }

    /// Two cameras 0.4 m apart looking along +x at a wall x = 10 m (range images computed here
    /// by the ray–plane distance), and B with a near occluder over its left half.
    #[test]
    fn truth_carries_a_pixel_to_the_other_image_and_sees_occlusion() {
        let r = Matrix3::from_columns(&[Vector3::y(), Vector3::z(), Vector3::x()]);
        let pp = Point2::new(31.5, 31.5);
        let cam = |y: f64| {
            CameraModel::Cahv(Cahv::from_optical_frame(Vector3::new(0.0, y, 0.0), &r, 60.0, 60.0, pp).unwrap())
        };
        let (a, b) = (cam(-0.2), cam(0.2));
        let range_of = |m: &CameraModel, occluder: bool| {
            let mut v = Vec::with_capacity(64 * 64);
            for j in 0..64 {
                for i in 0..64 {
                    let ray = m.unproject(&Point2::new(f64::from(i), f64::from(j))).unwrap();
                    let wall = (10.0 - ray.origin.x) / ray.direction.x;
                    v.push(if occluder && i < 32 { 2.0 } else { wall as f32 });
                }
            }
            RangeImage { width: 64, height: 64, range_m: v }
        };
        let t = TieTruth::from_parts(
            [("a".to_string(), a), ("b".to_string(), b)].into(),
            [("a".to_string(), range_of(&a, false)), ("b".to_string(), range_of(&b, true))].into(),
        );
        let tie = |px: [f64; 2]| Tie {
            kind: TieKind::CrossSite,
            image_a: "a".into(),
            image_b: "b".into(),
            pixel_a: px,
            pixel_b: [0.0, 0.0],
            sigma_px: 0.1,
            point: None,
        };
        // A's pixel (50, 20) sees (10, y, z) on the wall; B sees it shifted by the baseline's
        // disparity f·b/d = 60·0.4/10 = 2.4 px towards smaller samples.
        let p = Point2::new(50.0, 20.0);
        let x = t.point_of("a", &p).unwrap();
        assert!((x.x - 10.0).abs() < 1e-4, "{x}");
        let expected = b.project(&x).unwrap();
        match t.of(&tie([50.0, 20.0])) {
            TruthOfTie::At(q) => {
                // Tolerance 1e-3 px (the range image is float32 at 10 m: 1e-6 relative).
                assert!((q[0] - expected.x).abs() < 1e-3 && (q[1] - expected.y).abs() < 1e-3, "{q:?}");
                assert!((q[0] - (50.0 - 2.4)).abs() < 1e-3, "{q:?}");
            }
            other => panic!("{other:?}"),
        }
        // A pixel whose point lands behind B's occluder (left half) is hidden.
        assert_eq!(t.of(&tie([10.0, 20.0])), TruthOfTie::Hidden);
        // An unknown image is not scored.
        let mut u = tie([50.0, 20.0]);
        u.image_b = "c".into();
        assert_eq!(t.of(&u), TruthOfTie::Unknown);
    }
}
