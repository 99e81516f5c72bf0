//! `A` is used as given, as JPL's cmod does (`x = (P − C)·H / (P − C)·A` for any `A`): projection,
//! rescaling, moving by a pose, linearisation and rectification of models whose `|A|` is not 1.
//! Expected values are JPL's arithmetic written out here, not the crate's.

use camera::{CahvoreType, CameraModel, Coverage, ImageSize, RectifyConfig, StereoRig};
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};

use crate::common::{
    cahv, general_cahvore, navcam_left, strong_cahvor, strong_fisheye, with_axes_scaled, with_axis_scaled,
};

/// Tolerance of a projection against the arithmetic written out here, pixels.
const PX: f64 = 1e-9;

/// JPL's cmod_cahv / cmod_cahvor 3d-to-2d, from Gennery (2001), with `A` and `O` as given.
fn jpl_cahvor(
    c: &Vector3<f64>,
    a: &Vector3<f64>,
    h: &Vector3<f64>,
    v: &Vector3<f64>,
    o: &Vector3<f64>,
    r: &Vector3<f64>,
    p: &Vector3<f64>,
) -> Point2<f64> {
    let pc = p - c;
    let omega = pc.dot(o);
    let lambda = pc - omega * o;
    let tau = lambda.dot(&lambda) / (omega * omega);
    let mu = r[0] + r[1] * tau + r[2] * tau * tau;
    let pp = pc + mu * lambda;
    Point2::new(pp.dot(h) / pp.dot(a), pp.dot(v) / pp.dot(a))
}

fn points(model: &CameraModel, size: ImageSize) -> Vec<Vector3<f64>> {
    let mut out = Vec::new();
    for &(u, w) in &[(0.5, 0.5), (0.0, 0.0), (1.0, 1.0), (0.1, 0.9), (0.95, 0.2)] {
        let px = Point2::new(u * (size.width - 1) as f64, w * (size.height - 1) as f64);
        let ray = model.unproject(&px).unwrap();
        for t in [0.7, 5.0, 80.0] {
            out.push(ray.at(t));
        }
    }
    out
}

#[test]
fn projection_is_jpl_arithmetic_with_a_as_given() {
    let size = ImageSize::new(1024, 1024);
    for factor in [1.0 + 5e-4, 1.0 - 9e-6] {
        let m = with_axes_scaled(strong_cahvor(), factor, 1.0 + 8e-6);
        let CameraModel::Cahvor(c) = m else { unreachable!() };
        let mut worst_normalised: f64 = 0.0;
        for p in points(&m, size) {
            let want = jpl_cahvor(&c.c, &c.a, &c.h, &c.v, &c.o, &c.r, &p);
            let got = m.project(&p).unwrap();
            assert!((got - want).norm() < PX, "{factor}: {got} vs {want}");
            // What normalising A did: off by x·(|A| − 1).
            let normalised = jpl_cahvor(&c.c, &c.a.normalize(), &c.h, &c.v, &c.o, &c.r, &p);
            worst_normalised = worst_normalised.max((normalised - want).norm());
        }
        println!("|A| = {factor}: normalising A would move pixels by up to {worst_normalised:.2e} px");
        assert!(worst_normalised > 1000.0 * (factor - 1.0_f64).abs());
    }
    // CAHV: the linear part alone.
    let m = with_axis_scaled(cahv(), 1.0 + 5e-4);
    let CameraModel::Cahv(c) = m else { unreachable!() };
    for p in points(&m, ImageSize::new(640, 480)) {
        let want = jpl_cahvor(&c.c, &c.a, &c.h, &c.v, &c.a, &Vector3::zeros(), &p);
        assert!((m.project(&p).unwrap() - want).norm() < PX);
    }
}

#[test]
fn rescaling_and_moving_keep_a_as_given() {
    let size = ImageSize::new(1024, 1024);
    let iso =
        Isometry3::from_parts(Translation3::new(3.0, -2.0, 0.5), UnitQuaternion::from_euler_angles(0.3, -0.1, 2.0));
    for m in [with_axis_scaled(strong_cahvor(), 1.0 + 5e-4), with_axes_scaled(strong_fisheye(), 1.0 - 5e-4, 1.0)] {
        for (sx, sy) in [(0.5, 0.5), (0.25, 2.0)] {
            let r = m.rescaled(sx, sy);
            for p in points(&m, size) {
                let q = m.project(&p).unwrap();
                // JPL convention: x' = (x + ½)·s − ½.
                let want = Point2::new((q.x + 0.5) * sx - 0.5, (q.y + 0.5) * sy - 0.5);
                assert!((r.project(&p).unwrap() - want).norm() < PX, "{}", m.kind());
            }
        }
        let moved = m.transformed(&iso);
        for p in points(&m, size) {
            let q = m.project(&p).unwrap();
            let got = moved.project(&iso.transform_point(&p.into()).coords).unwrap();
            assert!((got - q).norm() < PX, "{}", m.kind());
        }
    }
}

#[test]
fn linearisation_and_rectification_with_a_as_given() {
    let size = ImageSize::new(1024, 1024);
    // (The 196° fisheye has no linear field; the perspective CAHVORE stands for CAHVORE here.)
    let perspective = general_cahvore(CahvoreType::Perspective);
    for m in [with_axis_scaled(strong_cahvor(), 1.0 + 5e-4), with_axes_scaled(perspective, 1.0 - 5e-4, 1.0 + 3e-4)] {
        let lin = m.linearized(size, size, Coverage::Inside).unwrap();
        // The input's centre ray images at the output's centre, and every output border pixel sees
        // inside the input (the fit itself), to 1e-6 px.
        let centre_ray = m.unproject(&size.centre()).unwrap();
        let q = lin.project(&centre_ray.at(1000.0)).unwrap();
        assert!((q - size.centre()).norm() < 1e-3, "{}: {q}", m.kind());
        for &(x, y) in &[(0.0, 0.0), (1023.0, 0.0), (0.0, 1023.0), (1023.0, 1023.0), (511.5, 0.0)] {
            let ray = lin.unproject(&Point2::new(x, y)).unwrap();
            let back = m.project(&ray.at(1000.0)).unwrap();
            assert!(
                back.x > -0.5 - 1e-6 && back.y > -0.5 - 1e-6 && back.x < 1023.5 && back.y < 1023.5,
                "{}: {back}",
                m.kind()
            );
        }
    }
    // A stereo pair whose left and right |A| differ: a point lands on one row in both.
    let left = with_axis_scaled(navcam_left(), 1.0 + 5e-4);
    let iso = Isometry3::translation(0.0, 0.2, 0.0);
    let right = with_axis_scaled(navcam_left().transformed(&iso), 1.0 - 5e-4);
    let rig = StereoRig::new(left, right, 1024, 1024).unwrap();
    let rect = rig.rectify(&RectifyConfig::default()).unwrap();
    for p in points(&left, size).into_iter().filter(|p| (p - left.centre()).norm() > 2.0) {
        let (l, r) = (rect.left.project(&p).unwrap(), rect.right.project(&p).unwrap());
        assert!((l.y - r.y).abs() < 1e-6, "{l} {r}");
    }
}

/// CAHVORE with `|O| ≠ 1` and a moving pupil: JPL's formulas then bend a pixel's rays slightly;
/// `unproject` returns the line through the points at 1 m and 100 m that project exactly. At the
/// labels' rounding (`|O| − 1 = 1e-5`) and the strong fisheye's pupil motion (e0 = 2 mm), points
/// from 0.5 m out project back within 0.01 px (measured 2.1e-3 px), and exactly (1e-6 px) at 1 m
/// and 100 m.
#[test]
fn cahvore_rays_with_o_as_given_and_a_moving_pupil() {
    let m = with_axes_scaled(strong_fisheye(), 1.0, 1.0 + 1e-5);
    let mut worst: f64 = 0.0;
    for &(x, y) in &[(0.0, 0.0), (511.5, 511.5), (1023.0, 300.0), (100.0, 900.0)] {
        let px = Point2::new(x, y);
        let ray = m.unproject(&px).unwrap();
        for t in [1.0, 100.0] {
            assert!((m.project(&ray.at(t)).unwrap() - px).norm() < 1e-6);
        }
        for t in [0.5, 3.0, 1000.0] {
            worst = worst.max((m.project(&ray.at(t)).unwrap() - px).norm());
        }
    }
    println!("CAHVORE |O| − 1 = 1e-5, e0 = 2 mm: worst round trip from 0.5 m out {worst:.2e} px");
    assert!(worst < 0.01, "{worst}");
}
