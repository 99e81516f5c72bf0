//! Models shared by the tests.

use camera::mer::{Eye, MastHead, MerCamera};
use camera::{Cahv, Cahvore, CahvoreType, CameraModel, ImageSize, Pinhole};
use nalgebra::{Isometry3, Point2, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A named model with the size of its image.
pub struct Case {
    pub name: &'static str,
    pub model: CameraModel,
    pub size: ImageSize,
}

pub fn r_world_cam() -> Rotation3<f64> {
    Rotation3::from_euler_angles(-1.2, 0.35, 2.1)
}

pub fn cahv() -> CameraModel {
    Cahv::from_optical_frame(
        Vector3::new(0.3, -1.2, -1.5),
        r_world_cam().matrix(),
        1000.0,
        990.0,
        Point2::new(320.4, 240.9),
    )
    .unwrap()
    .into()
}

/// A CAHVOR with noticeable barrel distortion (≈ 10 px at the corners) and `O` off `A`.
pub fn strong_cahvor() -> CameraModel {
    let CameraModel::Cahvor(m) = navcam_left() else { unreachable!() };
    let o = (m.o + 0.01 * m.h.normalize().cross(&m.a)).normalize();
    camera::Cahvor::new(m.c, m.a, m.h, m.v, o, Vector3::new(1e-4, -0.04, 0.004)).unwrap().into()
}

pub fn navcam_left() -> CameraModel {
    let spec = MerCamera::Navcam.spec().unwrap();
    MastHead::mer().unwrap().model_for(&spec, Eye::Left, 0.4, -0.35).unwrap()
}

pub fn hazcam_left() -> CameraModel {
    MerCamera::FrontHazcam.spec().unwrap().body_model(Eye::Left).unwrap()
}

/// A very strong fisheye: f = 300 px on a 1024² image, ≈ 196° across, a large pupil motion.
pub fn strong_fisheye() -> CameraModel {
    let r = r_world_cam();
    let (x, y, a) = (r * Vector3::x(), r * Vector3::y(), r * Vector3::z());
    let o = (a + 0.02 * x - 0.01 * y).normalize();
    Cahvore::new(
        Vector3::new(1.0, 0.5, -0.8),
        a,
        300.0 * x + 511.5 * a,
        302.0 * y + 510.0 * a,
        o,
        Vector3::new(0.0, 0.03, -0.003),
        Vector3::new(0.002, 0.01, -0.004),
        CahvoreType::Fisheye,
    )
    .unwrap()
    .into()
}

/// A general-type CAHVORE (linearity 0.6) and a perspective-type one with pupil motion.
pub fn general_cahvore(kind: CahvoreType) -> CameraModel {
    let r = r_world_cam();
    let (x, y, a) = (r * Vector3::x(), r * Vector3::y(), r * Vector3::z());
    Cahvore::new(
        Vector3::new(-0.4, 0.2, -1.1),
        a,
        420.0 * x + 511.5 * a,
        420.0 * y + 511.5 * a,
        (a - 0.005 * x).normalize(),
        Vector3::new(0.0, -0.02, 0.001),
        Vector3::new(0.001, 0.003, -0.001),
        kind,
    )
    .unwrap()
    .into()
}

pub fn pinhole() -> CameraModel {
    Pinhole {
        t_world_cam: Isometry3::from_parts(
            Translation3::new(2.0, -1.0, -1.4),
            UnitQuaternion::from_rotation_matrix(&r_world_cam()),
        ),
        fx: 700.0,
        fy: 702.0,
        cx: 319.7,
        cy: 241.2,
        k: [-0.15, 0.04, -0.003],
        p: [0.0008, -0.0005],
    }
    .into()
}

/// `model` with its axis `A` scaled by `factor` and nothing else changed: JPL's models carry `A`
/// as printed (|A| − 1 up to ~1e-5), and every operation must use it as given.
pub fn with_axis_scaled(model: CameraModel, factor: f64) -> CameraModel {
    with_axes_scaled(model, factor, 1.0)
}

/// `model` with `A` scaled by `fa` and `O` by `fo` (JPL keeps both as printed).
pub fn with_axes_scaled(model: CameraModel, fa: f64, fo: f64) -> CameraModel {
    let mut m = model;
    match &mut m {
        CameraModel::Cahv(c) => c.a *= fa,
        CameraModel::Cahvor(c) => {
            c.a *= fa;
            c.o *= fo;
        }
        CameraModel::Cahvore(c) => {
            c.a *= fa;
            c.o *= fo;
        }
        CameraModel::Pinhole(_) => {}
    }
    m.validate().unwrap();
    m
}

/// The strong fisheye without pupil motion (E = 0).
pub fn fixed_pupil_fisheye() -> CameraModel {
    let CameraModel::Cahvore(m) = strong_fisheye() else { unreachable!() };
    Cahvore { e: Vector3::zeros(), ..m }.into()
}

/// Every model under test.
pub fn cases() -> Vec<Case> {
    let mer = ImageSize::new(1024, 1024);
    vec![
        Case { name: "cahv", model: cahv(), size: ImageSize::new(640, 480) },
        Case { name: "navcam cahvor", model: navcam_left(), size: mer },
        Case { name: "strong cahvor", model: strong_cahvor(), size: mer },
        Case { name: "hazcam cahvore fisheye", model: hazcam_left(), size: mer },
        Case { name: "strong fisheye cahvore", model: strong_fisheye(), size: mer },
        Case { name: "general cahvore", model: general_cahvore(CahvoreType::General { p: 0.6 }), size: mer },
        Case { name: "general cahvore L<0", model: general_cahvore(CahvoreType::General { p: -0.25 }), size: mer },
        Case { name: "perspective cahvore", model: general_cahvore(CahvoreType::Perspective), size: mer },
        Case { name: "pinhole brown", model: pinhole(), size: ImageSize::new(640, 480) },
        // |A| ≠ 1, a hundred times what labels' rounding gives, so that any |A| = 1 left in a
        // formula shows (a pixel moves by x·(|A| − 1) ≈ 0.5 px).
        Case {
            name: "strong cahvor |A|,|O|≠1",
            model: with_axes_scaled(strong_cahvor(), 1.0 + 5e-4, 1.0 - 3e-4),
            size: mer,
        },
        // With O not of unit length and a moving pupil the rays of JPL's formulas bend (see
        // axis_as_given.rs); the real models' E is ~1e-8 m. Here E = 0: the rays are straight.
        Case {
            name: "fisheye cahvore |A|,|O|≠1",
            model: with_axes_scaled(fixed_pupil_fisheye(), 1.0 - 5e-4, 1.0 + 3e-4),
            size: mer,
        },
    ]
}
