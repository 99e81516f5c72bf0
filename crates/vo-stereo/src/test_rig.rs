//! The camera pair the unit tests share.

use camera::{Cahv, CameraModel};
use nalgebra::{Matrix3, Point2, Vector3};

/// A front-Hazcam-like pair at 256²: 10 cm baseline along +Y, 45° down, f = 119 px, pinhole.
#[allow(clippy::unwrap_used)]
pub fn hazcams() -> (CameraModel, CameraModel) {
    let h = std::f64::consts::FRAC_1_SQRT_2;
    // Columns: the optical x (right), y (down the image) and z (the axis) in the rover frame.
    let r = Matrix3::new(0.0, -h, h, 1.0, 0.0, 0.0, 0.0, h, h);
    let pp = Point2::new(127.5, 127.5);
    let l = Cahv::from_optical_frame(Vector3::new(0.0, -0.05, 0.0), &r, 119.0, 119.0, pp).unwrap();
    let rt = Cahv::from_optical_frame(Vector3::new(0.0, 0.05, 0.0), &r, 119.0, 119.0, pp).unwrap();
    (CameraModel::Cahv(l), CameraModel::Cahv(rt))
}
