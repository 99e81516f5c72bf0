//! Integration tests of mars-frames: property tests of every round trip and composition.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use mars_frames::datum::VerticalDatum;
use mars_frames::local::{LocalFrame, SiteRegistry, lsc_to_s, s_to_lsc};
use mars_frames::pose::{Pose, Rover, S, Site};
use mars_frames::rotation::RotationModel;
use mars_frames::shape::{Ellipsoid, Planetocentric, Planetographic};
use mars_frames::time::epoch_from_tdb_seconds;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use proptest::prelude::*;

/// Every coordinate round trip must be exact to this, metres.
const MM: f64 = 1e-3;

fn lat_deg() -> impl Strategy<Value = f64> {
    prop_oneof![-90.0..=90.0f64, Just(90.0), Just(-90.0), Just(0.0), -1e-9..1e-9f64]
}

fn lon_deg() -> impl Strategy<Value = f64> {
    prop_oneof![0.0..360.0f64, Just(0.0), Just(359.999_999_999), Just(360.0), -1e-9..1e-9f64]
}

fn quat() -> impl Strategy<Value = UnitQuaternion<f64>> {
    (-3.2..3.2f64, -1.6..1.6f64, -3.2..3.2f64).prop_map(|(r, p, y)| UnitQuaternion::from_euler_angles(r, p, y))
}

fn vec3(scale: f64) -> impl Strategy<Value = Vector3<f64>> {
    (-scale..scale, -scale..scale, -scale..scale).prop_map(|(x, y, z)| Vector3::new(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn ocentric_xyz_round_trip(lat in lat_deg(), lon in lon_deg(), r in 1_000.0..3_500_000.0f64) {
        let c = Planetocentric::from_degrees(lat, lon, r).unwrap();
        let p = c.to_xyz();
        let back = Planetocentric::from_xyz(&p).unwrap();
        prop_assert!((back.to_xyz() - p).norm() < MM);
        prop_assert!((back.radius_m - r).abs() < MM);
        prop_assert!((back.lat_rad - c.lat_rad).abs() * r < MM);
        prop_assert!((0.0..std::f64::consts::TAU).contains(&back.lon_east_rad));
    }

    #[test]
    fn ographic_xyz_round_trip(lat in lat_deg(), lon in lon_deg(), h in -10_000.0..30_000.0f64) {
        let e = Ellipsoid::mars_iau();
        let g = Planetographic::from_degrees(lat, lon, h).unwrap();
        let p = e.to_xyz(&g);
        let back = e.to_planetographic(&p).unwrap();
        prop_assert!((back.height_m - h).abs() < MM, "h {} vs {}", back.height_m, h);
        prop_assert!((back.lat_rad - g.lat_rad).abs() * e.a_m < MM);
        // Longitude is undefined at the poles; elsewhere it must survive, across the 0/360 seam.
        if lat.abs() < 90.0 - 1e-9 {
            let dlon = (back.lon_west_rad - g.lon_west_rad).rem_euclid(std::f64::consts::TAU);
            let dlon = dlon.min(std::f64::consts::TAU - dlon);
            prop_assert!(dlon * (e.a_m + h) * g.lat_rad.cos() < MM);
        }
        prop_assert!((e.to_xyz(&back) - p).norm() < MM);
    }

    #[test]
    fn xyz_ographic_round_trip_everywhere_including_deep_inside(p in vec3(4_000_000.0), shrink in prop_oneof![Just(1.0), Just(1e-3), Just(1e-6), 0.0..1.0f64]) {
        let e = Ellipsoid::mars_iau();
        let p = p * shrink;
        let g = e.to_planetographic(&p).unwrap();
        prop_assert!(g.height_m.is_finite() && g.lat_rad.abs() <= std::f64::consts::FRAC_PI_2);
        prop_assert!((e.to_xyz(&g) - p).norm() < MM, "{:?} -> {:?}", p, g);
    }

    #[test]
    fn ocentric_ographic_agree_through_xyz(lat in lat_deg(), lon in lon_deg(), r in 3_300_000.0..3_430_000.0f64) {
        let c = Planetocentric::from_degrees(lat, lon, r).unwrap();
        let g = mars_frames::shape::ocentric_to_ographic(&c).unwrap();
        let c2 = mars_frames::shape::ographic_to_ocentric(&g).unwrap();
        prop_assert!((c2.to_xyz() - c.to_xyz()).norm() < MM);
        // East and west longitudes sum to 0 mod 360.
        if lat.abs() < 90.0 - 1e-9 {
            let s = (g.lon_west_rad + c.lon_east_rad).rem_euclid(std::f64::consts::TAU);
            prop_assert!(s.min(std::f64::consts::TAU - s) < 1e-9);
        }
    }

    #[test]
    fn local_frames_round_trip(lat in -90.0..=90.0f64, lon in lon_deg(), h in -10_000.0..30_000.0f64, d in vec3(5_000.0)) {
        let e = Ellipsoid::mars_iau();
        let origin = e.to_xyz(&Planetographic::from_degrees(lat, lon, h).unwrap());
        let f = LocalFrame::at(origin).unwrap();
        let p = origin + d;
        let s = f.mbf_to_s(&p);
        prop_assert!((f.s_to_mbf(&s) - p).norm() < MM);
        prop_assert!((s.norm() - d.norm()).abs() < MM);
        let l = f.mbf_to_lsc(&p);
        prop_assert!((l - s_to_lsc(&s)).norm() < 1e-9 && (lsc_to_s(&l) - s).norm() < 1e-9);
        prop_assert!((f.lsc_to_mbf(&l) - p).norm() < MM);
        // The pose forms agree with the point functions.
        prop_assert!((f.t_mbf_s().transform_point(&Point3::from(s)).coords - p).norm() < MM);
        prop_assert!((f.t_mbf_lsc().transform_point(&Point3::from(l)).coords - p).norm() < MM);
        // Down is minus the ellipsoid normal: a point 10 m above the origin is at z = −10.
        let g = e.to_planetographic(&origin).unwrap();
        let up = e.normal(g.lat_rad, g.lon_east_rad());
        prop_assert!((f.mbf_to_s(&(origin + up * 10.0)) - Vector3::new(0.0, 0.0, -10.0)).norm() < 1e-6);
    }

    #[test]
    fn pose_composition_and_inverse(q1 in quat(), t1 in vec3(100.0), q2 in quat(), t2 in vec3(100.0), p in vec3(50.0)) {
        let a: Pose<S, Site> = Pose::from_parts(q1, t1);
        let b: Pose<Site, Rover> = Pose::from_parts(q2, t2);
        let ab = a * b;
        let p = Point3::from(p);
        prop_assert!((ab.transform_point(&p) - a.transform_point(&b.transform_point(&p))).norm() < 1e-9);
        prop_assert!((ab.inverse().transform_point(&ab.transform_point(&p)) - p).norm() < 1e-9);
        prop_assert!(((ab * ab.inverse()).translation()).norm() < 1e-9);
    }

    #[test]
    fn site_registry_chains_equal_direct_composition(q1 in quat(), t1 in vec3(50.0), q2 in quat(), t2 in vec3(50.0)) {
        let mut reg = SiteRegistry::new(LocalFrame::at(Vector3::new(0.0, 3_396_190.0, 0.0)).unwrap());
        let a: Pose<S, Site> = Pose::from_parts(q1, t1);
        let b: Pose<Site, Site> = Pose::from_parts(q2, t2);
        reg.add_in_s(1, a).unwrap();
        reg.add_in_site(2, 1, b).unwrap();
        let direct = a * b;
        let chained = reg.t_s_site(2).unwrap();
        prop_assert!((direct.iso.to_homogeneous() - chained.iso.to_homogeneous()).norm() < 1e-9);
        let rel = reg.t_site_site(1, 2).unwrap();
        prop_assert!((rel.iso.to_homogeneous() - b.iso.to_homogeneous()).norm() < 1e-9);
    }

    #[test]
    fn rotation_is_orthonormal_and_inverts(t in -3.0e9..3.0e9f64, v in vec3(1.0e7)) {
        for model in [RotationModel::li2004(), RotationModel::iau2015()] {
            let m = model.m_mbf_icrf(epoch_from_tdb_seconds(t).unwrap());
            prop_assert!((m * m.transpose() - nalgebra::Matrix3::identity()).norm() < 1e-13);
            prop_assert!((m.determinant() - 1.0).abs() < 1e-13);
            prop_assert!((m.transpose() * (m * v) - v).norm() < 1e-6);
        }
    }

    #[test]
    fn datum_heights_round_trip(lat in -89.0..89.0f64, lon in lon_deg(), h in -10_000.0..30_000.0f64) {
        for datum in [VerticalDatum::mars_ellipsoid(), VerticalDatum::mola_sphere()] {
            let p = datum.point_at(lat.to_radians(), lon.to_radians(), h).unwrap();
            prop_assert!((datum.height_of(&p).unwrap() - h).abs() < MM);
        }
    }

    #[test]
    fn utc_parsing_never_panics(s in "\\PC{0,40}") {
        let _ = mars_frames::time::parse_utc(&s);
    }

    #[test]
    fn utc_format_parse_round_trip(t in -3.0e9..3.0e9f64) {
        let e = epoch_from_tdb_seconds(t).unwrap();
        let text = mars_frames::time::format_utc(e);
        let back = mars_frames::time::parse_utc(&text).unwrap();
        prop_assert!((back - e).to_seconds().abs() < 1e-3 + 1e-9, "{text}");
    }
}

#[test]
fn sun_elevation_agrees_with_the_mars24_zenith_formula() {
    // Mars24 D-5: cos Z = sin δs sin φ + cos δs cos φ cos H, with H the hour angle of the sun,
    // φ the planetographic latitude. Written here independently of the crate's vector form; the
    // crate also includes the site's parallax (< 0.001°).
    let solar = mars_frames::solar::MarsSolarTime::from_days(1463.07471);
    let e = Ellipsoid::mars_iau();
    for (lat, lon_e) in [(-14.64, 175.298), (45.0, 10.0), (-80.0, 300.0), (0.0, 0.0)] {
        let g = Planetographic::from_degrees(lat, 360.0 - lon_e, 0.0).unwrap();
        let site = e.to_xyz(&g);
        let sun = mars_frames::solar::sun_at(&solar, &LocalFrame::at(site).unwrap());
        let d = solar.declination_deg.to_radians();
        let hour_angle = (lon_e - solar.subsolar_lon_east_deg).to_radians();
        let phi = lat.to_radians();
        let cos_z = d.sin() * phi.sin() + d.cos() * phi.cos() * hour_angle.cos();
        let elevation = 90.0 - cos_z.acos().to_degrees();
        assert!((sun.elevation_deg - elevation).abs() < 1e-3, "{lat},{lon_e}: {} vs {elevation}", sun.elevation_deg);
    }
}

#[test]
fn rotation_models_serialise_and_read_back() {
    let m = RotationModel::iau2015();
    let text = ron::to_string(&m).unwrap();
    let back: RotationModel = ron::from_str(&text).unwrap();
    assert_eq!(m, back);
    assert!(RotationModel::by_name("iau1900").is_err());
}

/// One line of `tests/reference/sun_de421.txt` (made by `sun_de421.py` from JPL DE421 and the
/// IAU 2015 or li2004 rotation; see the script's docstring).
struct De421Sun {
    name: String,
    utc: String,
    rotation: String,
    values: [f64; 9],
}

fn de421_suns() -> Vec<De421Sun> {
    let text = include_str!("../reference/sun_de421.txt");
    text.lines()
        .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            let v: Vec<f64> = f[3..12].iter().map(|x| x.parse().unwrap()).collect();
            De421Sun {
                name: f[0].to_owned(),
                utc: f[1].to_owned(),
                rotation: f[2].to_owned(),
                values: v.try_into().unwrap(),
            }
        })
        .collect()
}

fn site_of(name: &str) -> (f64, f64) {
    // The planetocentric sites of the script's CASES.
    match name.split('-').next().unwrap() {
        "jezero" => (18.4447, 77.4508),
        "meridiani" => (-1.9462, 354.4734),
        "gusev" => (-14.5718, 175.4785),
        "gale" => (-4.5895, 137.4417),
        "north" => (68.2188, 234.2508),
        "south" => (-76.0, 195.0),
        other => panic!("{other}"),
    }
}

/// The errors (Ls, sub-solar ographic lat, ocentric lat, lon: deg; LTST: h; az, el: deg; distance:
/// AU) of a solar time against a DE421 line, angles wrapped.
fn sun_errors(solar: &mars_frames::solar::MarsSolarTime, case: &De421Sun) -> [f64; 8] {
    let e = Ellipsoid::mars_iau();
    let (lat, lon) = site_of(&case.name);
    let r = e.radius_at_planetocentric_lat(lat.to_radians());
    let site = Planetocentric::from_degrees(lat, lon, r).unwrap().to_xyz();
    let sun = mars_frames::solar::sun_at(solar, &LocalFrame::at(site).unwrap());
    let wrap = |d: f64, period: f64| (d + period / 2.0).rem_euclid(period) - period / 2.0;
    let v = &case.values;
    [
        wrap(solar.ls_deg - v[0], 360.0),
        solar.declination_deg - v[1],
        solar.subsolar_planetocentric_lat_deg() - v[2],
        wrap(solar.subsolar_lon_east_deg - v[3], 360.0),
        wrap(solar.ltst_hours(lon) - v[4], 24.0),
        wrap(sun.azimuth_deg - v[5], 360.0),
        sun.elevation_deg - v[6],
        solar.heliocentric_distance_au - v[7],
    ]
}

#[test]
fn the_sun_agrees_with_de421_to_a_hundredth_of_a_degree() {
    // Truth: JPL DE421 (LT+S Sun) with the IAU 2015 or the li2004 rotation, computed
    // independently by tests/reference/sun_de421.py (printed to 1e-6°). Tolerances: 1e-4° on Ls,
    // the sub-solar point and elevation, 1e-5 h on LTST (a hundredth of the 0.01° and
    // 0.001 h; measured worst 1.1e-5° and 7e-7 h), 1e-3° on azimuth (its error is the direction's
    // over cos el: 6e-5° at the 83.6° of Jezero 2021-09-15), and 1e-6 AU on the distance.
    use mars_frames::solar::MarsSolarTime;
    let tol = [1e-4, 1e-4, 1e-4, 1e-4, 1e-5, 1e-3, 1e-4, 1e-6];
    let names = [
        "Ls",
        "sub-solar lat (ographic)",
        "sub-solar lat (ocentric)",
        "sub-solar lon",
        "LTST",
        "azimuth",
        "elevation",
        "distance",
    ];
    let mut worst = [0.0f64; 8];
    let mut worst_mars24 = [0.0f64; 8];
    let mut failures = Vec::new();
    let cases = de421_suns();
    assert!(cases.len() >= 20);
    for case in &cases {
        let epoch = mars_frames::time::parse_utc(&case.utc).unwrap();
        let model = RotationModel::by_name(&case.rotation).unwrap();
        let err = sun_errors(&MarsSolarTime::at_with(epoch, &model), case);
        for k in 0..8 {
            worst[k] = worst[k].max(err[k].abs());
            if err[k].abs() >= tol[k] {
                failures.push(format!("{} ({}): {} off by {:.2e}", case.name, case.rotation, names[k], err[k]));
            }
        }
        let err = sun_errors(&MarsSolarTime::mars24(epoch), case);
        for k in 0..8 {
            worst_mars24[k] = worst_mars24[k].max(err[k].abs());
        }
    }
    println!("worst |error| against DE421, ephemeris Sun: {worst:?}");
    println!("worst |error| against DE421, Mars24: {worst_mars24:?}");
    assert!(failures.is_empty(), "{failures:#?}");
    // The test can fail: Mars24 itself misses the goal in sub-solar latitude and elevation.
    assert!(worst_mars24[1] > 0.05 && worst_mars24[6] > 0.05, "{worst_mars24:?}");
}
