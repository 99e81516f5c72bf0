//! Integration tests of `mapping`: the dense matcher on a synthetic pair with a known disparity
//! field, bad input, and the DTM of a rendered pair against the simulator's truth terrain.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use camera::mer::{Eye, MastHead, MerCamera};
use camera::{CameraModel, GrayImage, ImageSize};
use mapping::MappingError;
use mapping::disparity::{DenseConfig, dense_disparity, score};
use mapping::dtm::{DtmConfig, LevelSpec, score_dtm};
use mapping::lsm::LsmConfig;
use mapping::site::{SiteConfig, map_site, write_site};
use mapping::stereo::{ParallaxMode, StereoPair, TriangulateConfig, triangulate_pair};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Ground;
use sim::render::{Exposure, Illumination, RenderSettings, expose, render};
use sim::scenario::{Scenario, derive_seed, seeds};
use sim::scene_cache::CachedScene;
use sim::world::World;

/// A smooth random texture (sum of sines), continuous so that it can be sampled anywhere.
fn texture(x: f64, y: f64) -> f64 {
    let mut v = 0.5;
    for k in 0..12 {
        let k = f64::from(k);
        let (fx, fy) = (0.9 * (1.7 * k + 0.3).sin(), 0.9 * (2.3 * k + 1.1).cos());
        v += 0.06 * (fx * x + fy * y + 1.3 * k).sin();
    }
    v
}

/// A pair whose true disparity is the slanted plane `d(x, y) = 6 + 0.03 x + 0.02 y`: the right
/// image is the left texture seen at `x − d`, so `right(x_r) = tex(x_r + d(x_l))` with
/// `x_l = x_r + d`, solved by fixed-point iteration.
fn slanted_pair(w: usize, h: usize) -> (GrayImage, GrayImage, Vec<f32>) {
    let d = |x: f64, y: f64| 6.0 + 0.03 * x + 0.02 * y;
    let left = GrayImage::from_fn(w, h, |i, j| texture(i as f64, j as f64) as f32);
    let right = GrayImage::from_fn(w, h, |i, j| {
        let (xr, y) = (i as f64, j as f64);
        let mut xl = xr + d(xr, y);
        for _ in 0..20 {
            xl = xr + d(xl, y);
        }
        texture(xl, y) as f32
    });
    let truth = (0..w * h).map(|k| d((k % w) as f64, (k / w) as f64) as f32).collect();
    (left, right, truth)
}

#[test]
fn lsm_brings_a_slanted_plane_below_a_tenth_of_a_pixel() {
    let (w, h) = (120, 80);
    let (left, right, truth) = slanted_pair(w, h);
    let mut config = DenseConfig::default();
    config.sgm.num_disparities = 24;
    let (sgm_only, _) = dense_disparity(&left, &right, &DenseConfig { lsm: None, ..config }).unwrap();
    // The full five-unknown model (the affine disparity is what a slanted plane needs).
    let full = LsmConfig {
        affine: true,
        half_window_px: 3,
        max_iterations: 4,
        final_tolerance_px: 0.01,
        ..LsmConfig::default()
    };
    config.lsm = Some(full);
    let (refined, stats) = dense_disparity(&left, &right, &config).unwrap();
    // Score away from the left border (x < 12 has no match in the right image).
    let keep = |m: &[f32]| -> Vec<f32> {
        m.iter().enumerate().map(|(k, &v)| if k % w >= 12 { v } else { f32::NAN }).collect()
    };
    let t: Vec<f32> = keep(&truth);
    let s0 = score(&keep(&sgm_only.data), &t, 1.0);
    let s1 = score(&keep(&refined.data), &t, 1.0);
    assert!(s1.density > 0.9, "density {}", s1.density);
    assert!(s1.bad_fraction < 0.01, "bad {}", s1.bad_fraction);
    // Tolerance: SGM's parabola on a census cost is biased towards integers (up to ~0.25 px);
    // least-squares matching with the affine disparity should be well under 0.1 px.
    assert!(s1.mae_px < 0.1, "LSM MAE {} px (SGM alone {})", s1.mae_px, s0.mae_px);
    assert!(s1.mae_px < 0.6 * s0.mae_px, "LSM {} vs SGM {}", s1.mae_px, s0.mae_px);
    assert!(stats.lsm_refined_px > 0);
    // The default reduced model (no shear along the line, one step) must still beat the parabola.
    config.lsm = Some(LsmConfig::default());
    let (reduced, _) = dense_disparity(&left, &right, &config).unwrap();
    let s2 = score(&keep(&reduced.data), &t, 1.0);
    assert!(s2.mae_px < s0.mae_px, "reduced LSM {} vs SGM {}", s2.mae_px, s0.mae_px);
    assert!(s2.density > 0.9 && s2.bad_fraction < 0.01, "density {} bad {}", s2.density, s2.bad_fraction);
}

#[test]
fn mismatched_or_degenerate_input_is_an_error() {
    let a = GrayImage::from_fn(40, 30, |i, j| texture(i as f64, j as f64) as f32);
    let b = GrayImage::from_fn(41, 30, |i, j| texture(i as f64, j as f64) as f32);
    let mut config = DenseConfig::default();
    config.sgm.num_disparities = 16;
    assert!(matches!(dense_disparity(&a, &b, &config), Err(MappingError::SizeMismatch { .. })));
    let mut nan = a.clone();
    nan.set(3, 4, f32::NAN);
    assert!(matches!(dense_disparity(&a, &nan, &config), Err(MappingError::NonFinite { i: 3, j: 4, .. })));
    config.sgm.num_disparities = 100;
    assert!(matches!(dense_disparity(&a, &a, &config), Err(MappingError::BadParameter { .. })));
}

/// The `quick` scenario's world, a rover at the origin, the MER mast and a Navcam resized.
struct Site {
    world: World,
    t_s_rover: Isometry3<f64>,
    mast: MastHead,
    navcam: camera::mer::MerCameraSpec,
}

fn site(size: usize) -> Site {
    let s = Scenario::load("quick").unwrap();
    let world = World::generate(&s.scene.world, derive_seed(s.seed, seeds::WORLD)).unwrap();
    let t_s_rover =
        Isometry3::from_parts(Translation3::new(0.0, 0.0, -world.elevation_m(0.0, 0.0)), UnitQuaternion::identity());
    Site {
        world,
        t_s_rover,
        mast: MastHead::mer().unwrap(),
        navcam: MerCamera::Navcam.spec().unwrap().resized(size, size).unwrap(),
    }
}

fn rendered_pair(site: &Site, az_deg: f64, el_deg: f64) -> StereoPair {
    let scene = CachedScene::new(&site.world, 0.0, 0.0);
    let (el, az) = (50f64.to_radians(), 120f64.to_radians());
    let light = Illumination::mars(Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin()), 1.45, 0.6);
    let settings = RenderSettings {
        rays_per_pixel_side: 2,
        max_range_m: 300.0,
        shadow_range_m: 30.0,
        adaptive_contrast: None,
        adaptive_edges: false,
        prefilter: true,
    };
    let size = ImageSize::new(site.navcam.width, site.navcam.height);
    let model = |eye| -> CameraModel {
        site.mast
            .model_for(&site.navcam, eye, az_deg.to_radians(), el_deg.to_radians())
            .unwrap()
            .transformed(&site.t_s_rover)
    };
    let (lm, rm) = (model(Eye::Left), model(Eye::Right));
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let exposure = Exposure::mer(1.5, 20.0);
    let li = expose(&render(&scene, &lm, size, &light, &settings), &exposure, &mut rng);
    let ri = expose(&render(&scene, &rm, size, &light, &settings), &exposure, &mut rng);
    StereoPair {
        name: format!("az {az_deg}"),
        left: Some(li),
        right: Some(ri),
        left_model: lm,
        right_model: rm,
        rectified: false,
    }
}

#[test]
fn dtm_of_a_rendered_pair_matches_the_truth_terrain() {
    let site = site(192);
    let pair = rendered_pair(&site, 0.0, -35.0);
    let config = SiteConfig {
        dtm: DtmConfig {
            levels: vec![
                LevelSpec { cell_m: 0.05, outer_range_m: 5.0 },
                LevelSpec { cell_m: 0.2, outer_range_m: 12.0 },
            ],
            ..DtmConfig::default()
        },
        ..SiteConfig::default()
    };
    let maps = map_site(std::slice::from_ref(&pair), (0.0, 0.0), &Vector3::zeros(), "S frame", &config).unwrap();
    let s = score_dtm(&maps.dtm, 1.0, |n, e| site.world.elevation_m(n, e));
    let near = s.bands[0];
    // Tolerance from the stereo geometry at 192 px: f ≈ 232 px, b = 0.2 m; at 4 m a 0.2 px
    // disparity error is 0.07 m of range, ≈ 0.025 m of height at the ~20° depression; plus the
    // 5 cm cells on a rough surface with rocks: 0.05 m.
    assert!(near.cells > 500, "near cells {}", near.cells);
    assert!(near.rmse_m < 0.05, "0–5 m RMSE {} m", near.rmse_m);
    assert!(s.bands[1].rmse_m < 0.25, "5–15 m RMSE {} m", s.bands[1].rmse_m);
    // One pair looking north sees a wedge: most of the disc stays no-data, none is invented.
    assert!(s.coverage > 0.02 && s.coverage < 0.5, "coverage {}", s.coverage);
    // Cells behind the rover (south) were never seen.
    assert!(maps.dtm.height_at(-3.0, 0.0).is_none());
    // The orthophoto has data where the DTM has, and only there.
    let l0 = &maps.dtm.levels[0].raster;
    let with_data = l0.data.iter().filter(|v| v.is_finite()).count();
    let ortho_data = maps.ortho.data.iter().filter(|v| v.is_finite()).count();
    assert!(
        ortho_data > with_data / 2 && maps.ortho.data.iter().zip(&l0.data).all(|(o, d)| d.is_finite() || o.is_nan())
    );
}

#[test]
fn bad_pairs_give_errors_and_no_products() {
    let site = site(64);
    let good = rendered_pair(&site, 0.0, -35.0);
    let dir = std::env::temp_dir().join(format!("mapping-bad-site-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = SiteConfig::default();
    let attempt = |pairs: &[StereoPair]| -> Result<(), MappingError> {
        let maps = map_site(pairs, (0.0, 0.0), &Vector3::zeros(), "S frame", &config)?;
        write_site(&maps, &dir)
    };
    // An image missing.
    let missing = StereoPair { right: None, ..good.clone() };
    assert!(matches!(attempt(&[good.clone(), missing]), Err(MappingError::ImageMissing { eye: "right", .. })));
    // Declared rectified but not: the right camera rolled 3° about its boresight (at 32 px from
    // the centre that is ~1.7 px of line offset, far above the 0.05 px tolerance).
    let c = good.right_model.centre();
    let axis = nalgebra::Unit::new_normalize(
        good.right_model.unproject(&nalgebra::Point2::new(32.0, 32.0)).unwrap().direction,
    );
    let roll = Isometry3::from_parts(Translation3::from(c), UnitQuaternion::from_axis_angle(&axis, 3f64.to_radians()))
        * Isometry3::from_parts(Translation3::from(-c), UnitQuaternion::identity());
    let raw = StereoPair { rectified: true, right_model: good.right_model.transformed(&roll), ..good.clone() };
    assert!(matches!(attempt(&[raw]), Err(MappingError::NotRectified { .. })));
    // No overlap: the right camera turned 120° away.
    let away = site.mast.model_for(&site.navcam, Eye::Right, 120f64.to_radians(), -35f64.to_radians()).unwrap();
    let apart = StereoPair { right_model: away.transformed(&site.t_s_rover), ..good.clone() };
    assert!(attempt(&[apart]).is_err());
    assert!(!dir.exists(), "no partial product may be written");
    // The good pair alone writes the products.
    let tri = triangulate_pair(&good, &TriangulateConfig::default()).unwrap();
    assert!(!tri.points.is_empty());
}

/// Each Navcam eye's recorded principal point half a pixel off the true one, in opposite
/// directions (at 192²): the vertical parallax this leaves between the rectified images is
/// predicted from the models alone (a ground point projected by the true eyes, their pixels'
/// rays taken through the recorded ones, into the rectified pair). The rig's one fit over three
/// pairs (two looking down, one at the horizon with sky) must take it out of each to 0.1 px.
/// With it taken out, the DTM within 5 m must be as good as with the true models (within 10 %
/// and 2 mm), where uncorrected it is more than twice as bad, and the horizon pair must put no
/// point near the rover off the ground.
#[test]
fn the_rigs_vertical_parallax_is_fitted_over_its_pairs_and_taken_out() {
    let site = site(192);
    // Each eye's recorded principal point half a pixel off, in opposite directions: the rays'
    // midpoints are then unbiased once the rows agree.
    let (mut recorded_left, mut recorded) = (site.navcam.clone(), site.navcam.clone());
    recorded_left.principal_point_px[1] -= 0.5;
    recorded.principal_point_px[1] += 0.5;
    let views = [(0.0, -35.0), (70.0, -35.0), (0.0, 2.0)];
    let true_pairs: Vec<StereoPair> = views.iter().map(|&(az, el)| rendered_pair(&site, az, el)).collect();
    // The same images; the right models as the calibration records them.
    let pairs: Vec<StereoPair> = true_pairs
        .iter()
        .zip(views)
        .map(|(p, (az, el))| StereoPair {
            left_model: site
                .mast
                .model_for(&recorded_left, Eye::Left, f64::to_radians(az), f64::to_radians(el))
                .unwrap()
                .transformed(&site.t_s_rover),
            right_model: site
                .mast
                .model_for(&recorded, Eye::Right, f64::to_radians(az), f64::to_radians(el))
                .unwrap()
                .transformed(&site.t_s_rover),
            ..p.clone()
        })
        .collect();

    // The parallax predicted at the first pair's image centre.
    let size = ImageSize::new(site.navcam.width, site.navcam.height);
    let (lm_true, rm_true) = (true_pairs[0].left_model, true_pairs[0].right_model);
    let (lm_rec, rm_rec) = (pairs[0].left_model, pairs[0].right_model);
    let rect = camera::StereoRig::new(lm_rec, rm_rec, size.width, size.height)
        .unwrap()
        .rectify(&camera::RectifyConfig::default())
        .unwrap();
    let (rl, rr) = (CameraModel::from(rect.left), CameraModel::from(rect.right));
    let centre = nalgebra::Point2::new(0.5 * size.width as f64, 0.5 * size.height as f64);
    let ground = lm_true.unproject(&lm_rec.project(&rl.unproject(&centre).unwrap().at(4.0)).unwrap()).unwrap().at(4.0);
    // Where the calibration believes the ground point's pixels look, in the rectified pair.
    let seen = |true_model: &CameraModel, rec: &CameraModel, rectified: &CameraModel| {
        rectified.project(&rec.unproject(&true_model.project(&ground).unwrap()).unwrap().at(4.0)).unwrap().y
    };
    let predicted = seen(&rm_true, &rm_rec, &rr) - seen(&lm_true, &lm_rec, &rl);
    assert!(predicted.abs() > 0.5, "a 1 px principal-point error should leave a parallax, {predicted} px");

    let config = |mode| SiteConfig {
        triangulate: TriangulateConfig { vertical_parallax: mode, ..TriangulateConfig::default() },
        dtm: DtmConfig { levels: vec![LevelSpec { cell_m: 0.05, outer_range_m: 6.0 }], ..DtmConfig::default() },
        ..SiteConfig::default()
    };
    let rmse = |pairs: &[StereoPair], mode| {
        let maps = map_site(pairs, (0.0, 0.0), &Vector3::zeros(), "S frame", &config(mode)).unwrap();
        let s = score_dtm(&maps.dtm, 1.0, |n, e| site.world.elevation_m(n, e));
        (s.bands[0].rmse_m, maps.vertical_parallax)
    };
    let (corrected, parallax) = rmse(&pairs, ParallaxMode::Correct);
    let applied: Vec<_> =
        parallax.iter().map(|(name, _, a)| a.unwrap_or_else(|| panic!("{name}: none taken out"))).collect();
    for a in &applied {
        assert_eq!(*a, applied[0], "one fit per rig");
    }
    let at_centre = applied[0].at(centre.x, centre.y);
    assert!((at_centre - predicted).abs() < 0.1, "taken out {at_centre:+.3} px, predicted {predicted:+.3} px");
    let (with_truth, _) = rmse(&true_pairs, ParallaxMode::Estimate);
    let (plain, _) = rmse(&pairs, ParallaxMode::Estimate);
    assert!(plain > 2.0 * with_truth, "the parallax should show: {plain:.4} m against {with_truth:.4} m");
    // The horizon pair's far points, whose disparities are tenths of a pixel, stay far: none
    // within 5 m of the rover off the terrain (rows that disagree make their rays skew).
    let tri = mapping::stereo::triangulate_pairs(&pairs, &config(ParallaxMode::Correct).triangulate).unwrap();
    let stray = tri[2]
        .points
        .iter()
        .filter(|q| q.p.xy().norm() < 5.0 && (q.p.z + site.world.elevation_m(q.p.x, q.p.y)).abs() > 0.3)
        .count();
    assert_eq!(stray, 0, "points of the horizon pair near the rover and off the ground");
    eprintln!("0–5 m RMSE: {corrected:.4} m corrected, {with_truth:.4} m true models, {plain:.4} m uncorrected");
    assert!(
        corrected <= 1.1 * with_truth + 0.002,
        "0–5 m RMSE {corrected:.4} m corrected, {with_truth:.4} m with the true models, {plain:.4} m uncorrected"
    );
}
