//! The BAL format ("Bundle Adjustment in the Large", Agarwal et al. 2010) and Snavely's camera.
//!
//! File: `num_cameras num_points num_observations`, then per observation `camera point x y`, then
//! 9 numbers per camera (angle-axis `ω`, translation `t`, `f`, `k1`, `k2`) and 3 per point.
//! Projection: `P = R(ω)·X + t`, `p = −P.xy / P.z`, `r = 1 + k1|p|² + k2|p|⁴`, `pixel = f·r·p`.
//! The camera parameters are updated additively (as Ceres does), so `∂pixel/∂ω` is the derivative
//! of the Rodrigues map: `∂(R(ω)X)/∂ω = −R(ω)[X]ₓ J_r(ω)`, `J_r` the right Jacobian of SO(3).

use std::io::Read;
use std::path::Path;

use nalgebra::{Matrix2x3, Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use crate::error::{BundleError, Result};
use crate::problem::{CameraBlock, Observation, Prediction, Problem};

/// `|P.z|` below which a point is taken to lie on the focal plane (no projection).
const MIN_DEPTH: f64 = 1e-12;

/// Snavely's camera (9 parameters: `ω[3], t[3], f, k1, k2`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Snavely;

/// A BAL problem as read.
pub type BalProblem = Problem<9, Snavely>;

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// The right Jacobian of SO(3) at `ω`.
fn right_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let k = skew(w);
    if t2 < 1e-10 {
        return Matrix3::identity() - 0.5 * k + (1.0 / 6.0) * k * k;
    }
    let t = t2.sqrt();
    Matrix3::identity() - (1.0 - t.cos()) / t2 * k + (t - t.sin()) / (t2 * t) * k * k
}

/// A Snavely camera prepared for projection: `R(ω)`, `R(ω)·J_r(ω)` and the parameters.
#[derive(Debug, Clone, Copy)]
pub struct PreparedSnavely {
    r: Matrix3<f64>,
    r_jr: Matrix3<f64>,
    c: SVector<f64, 9>,
}

impl PreparedSnavely {
    fn transform(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + Vector3::new(self.c[3], self.c[4], self.c[5])
    }
}

impl CameraBlock<9> for Snavely {
    type Prepared = PreparedSnavely;

    fn prepare(&self, c: &SVector<f64, 9>) -> PreparedSnavely {
        let w = Vector3::new(c[0], c[1], c[2]);
        let r = *Rotation3::new(w).matrix();
        PreparedSnavely { r, r_jr: r * right_jacobian(&w), c: *c }
    }

    fn predict(&self, pc: &PreparedSnavely, _sensor: u32, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        let c = &pc.c;
        let p3 = pc.transform(x);
        if p3.z.abs() < MIN_DEPTH {
            return None;
        }
        let p = Vector2::new(-p3.x / p3.z, -p3.y / p3.z);
        let n = p.norm_squared();
        let r = 1.0 + c[7] * n + c[8] * n * n;
        Some(c[6] * r * p)
    }

    fn project(&self, pc: &PreparedSnavely, _sensor: u32, x: &Vector3<f64>) -> Option<Prediction<9>> {
        let c = &pc.c;
        let rx = pc.r * x;
        let p3 = rx + Vector3::new(c[3], c[4], c[5]);
        if p3.z.abs() < MIN_DEPTH {
            return None;
        }
        let iz = 1.0 / p3.z;
        let p = Vector2::new(-p3.x * iz, -p3.y * iz);
        let n = p.norm_squared();
        let (f, k1, k2) = (c[6], c[7], c[8]);
        let r = 1.0 + k1 * n + k2 * n * n;
        let pixel = f * r * p;
        // ∂pixel/∂p = f (r I + p · (∂r/∂p)ᵀ), ∂r/∂p = 2 (k1 + 2 k2 n) p.
        let dr = 2.0 * (k1 + 2.0 * k2 * n) * p;
        let d_pix_d_p = f * (nalgebra::Matrix2::identity() * r + p * dr.transpose());
        let d_p_d_p3 = Matrix2x3::new(-iz, 0.0, p3.x * iz * iz, 0.0, -iz, p3.y * iz * iz);
        let d_pix_d_p3 = d_pix_d_p * d_p_d_p3;
        // R[X]ₓ = [RX]ₓ R, so ∂P/∂ω = −[RX]ₓ R J_r.
        let d_p3_d_w = -skew(&rx) * pc.r_jr;
        let mut jc = SMatrix::<f64, 2, 9>::zeros();
        jc.fixed_view_mut::<2, 3>(0, 0).copy_from(&(d_pix_d_p3 * d_p3_d_w));
        jc.fixed_view_mut::<2, 3>(0, 3).copy_from(&d_pix_d_p3);
        jc.set_column(6, &(r * p));
        jc.set_column(7, &(f * n * p));
        jc.set_column(8, &(f * n * n * p));
        Some(Prediction { pixel, d_pixel_d_camera: jc, d_pixel_d_point: d_pix_d_p3 * pc.r })
    }

    fn retract(&self, c: &SVector<f64, 9>, d: &SVector<f64, 9>) -> SVector<f64, 9> {
        c + d
    }

    fn local(&self, c: &SVector<f64, 9>, mean: &SVector<f64, 9>) -> SVector<f64, 9> {
        c - mean
    }
}

/// Reads a BAL problem (`.txt`, or `.bz2`-compressed); errors name the file and line.
pub fn read_bal(path: &Path) -> Result<BalProblem> {
    let name = path.display().to_string();
    let io = |source| BundleError::Io { path: name.clone(), source };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut text = String::new();
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("bz2")) {
        bzip2_rs::DecoderReader::new(std::io::BufReader::new(file)).read_to_string(&mut text).map_err(io)?;
    } else {
        std::io::BufReader::new(file).read_to_string(&mut text).map_err(io)?;
    }
    parse_bal(&text, &name)
}

/// Parses BAL text; `name` is used in errors.
pub fn parse_bal(text: &str, name: &str) -> Result<BalProblem> {
    let mut tokens = text.lines().enumerate().flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t)));
    let mut last_line = 1;
    let err = |line: usize, what: String| BundleError::Parse { path: name.to_string(), line, what };
    let mut next = |what: &dyn Fn() -> String| -> Result<(usize, &str)> {
        match tokens.next() {
            Some((l, t)) => {
                last_line = l;
                Ok((l, t))
            }
            None => Err(err(last_line, format!("unexpected end of file: expected {}", what()))),
        }
    };
    fn int(line: usize, t: &str, what: &str, name: &str) -> Result<usize> {
        t.parse::<usize>().map_err(|_| BundleError::Parse {
            path: name.to_string(),
            line,
            what: format!("expected {what} (a non-negative integer), found {t:?}"),
        })
    }
    fn real(line: usize, t: &str, what: &str, name: &str) -> Result<f64> {
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(BundleError::Parse {
                path: name.to_string(),
                line,
                what: format!("expected {what} (a finite number), found {t:?}"),
            }),
        }
    }
    let (l, t) = next(&|| "the number of cameras".into())?;
    let nc = int(l, t, "the number of cameras", name)?;
    let (l, t) = next(&|| "the number of points".into())?;
    let np = int(l, t, "the number of points", name)?;
    let (l, t) = next(&|| "the number of observations".into())?;
    let no = int(l, t, "the number of observations", name)?;
    const MAX_ITEMS: usize = 1 << 28;
    if nc > MAX_ITEMS || np > MAX_ITEMS || no > MAX_ITEMS {
        return Err(err(l, format!("implausible sizes {nc} {np} {no}")));
    }
    let mut observations = Vec::with_capacity(no);
    for k in 0..no {
        let what = || format!("observation {k} (camera point x y)");
        let (l, t) = next(&what)?;
        let camera = int(l, t, "a camera index", name)?;
        if camera >= nc {
            return Err(err(l, format!("observation {k}: camera index {camera} out of range (have {nc})")));
        }
        let (l, t) = next(&what)?;
        let point = int(l, t, "a point index", name)?;
        if point >= np {
            return Err(err(l, format!("observation {k}: point index {point} out of range (have {np})")));
        }
        let (l, t) = next(&what)?;
        let x = real(l, t, "an x measurement", name)?;
        let (l, t) = next(&what)?;
        let y = real(l, t, "a y measurement", name)?;
        observations.push(Observation { camera, point, sensor: 0, pixel: [x, y], sigma_px: 1.0 });
    }
    let mut cameras = Vec::with_capacity(nc);
    for k in 0..nc {
        let mut c = SVector::<f64, 9>::zeros();
        for a in 0..9 {
            let (l, t) = next(&|| format!("parameter {a} of camera {k}"))?;
            c[a] = real(l, t, "a camera parameter", name)?;
        }
        cameras.push(c);
    }
    let mut points = Vec::with_capacity(np);
    for k in 0..np {
        let mut x = Vector3::zeros();
        for a in 0..3 {
            let (l, t) = next(&|| format!("coordinate {a} of point {k}"))?;
            x[a] = real(l, t, "a point coordinate", name)?;
        }
        points.push(x);
    }
    if let Some((l, t)) = tokens.next() {
        return Err(err(l, format!("trailing data after the last point: {t:?}")));
    }
    Problem::new(Snavely, cameras, points, observations)
}

/// Writes a problem in BAL format (used by the synthetic benchmark).
pub fn write_bal(problem: &BalProblem) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "{} {} {}", problem.cameras.len(), problem.points.len(), problem.observations.len());
    for o in &problem.observations {
        let _ = writeln!(s, "{} {} {:.17e} {:.17e}", o.camera, o.point, o.pixel[0], o.pixel[1]);
    }
    for c in &problem.cameras {
        for v in c.iter() {
            let _ = writeln!(s, "{v:.17e}");
        }
    }
    for p in &problem.points {
        for v in p.iter() {
            let _ = writeln!(s, "{v:.17e}");
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    #[test]
    fn jacobian_matches_central_differences() {
        let c = SVector::<f64, 9>::from_column_slice(&[0.3, -0.2, 0.1, 0.5, -0.4, -6.0, 500.0, -0.05, 0.01]);
        let x = Vector3::new(0.4, -0.3, 1.2);
        let pr = Snavely.project(&Snavely.prepare(&c), 0, &x).unwrap();
        let pred = |c: &SVector<f64, 9>, x: &Vector3<f64>| Snavely.predict(&Snavely.prepare(c), 0, x).unwrap();
        let h = 1e-6;
        for a in 0..9 {
            let mut d = SVector::<f64, 9>::zeros();
            d[a] = h * c[a].abs().max(1.0);
            let num = (pred(&(c + d), &x) - pred(&(c - d), &x)) / (2.0 * d[a]);
            let ana = pr.d_pixel_d_camera.column(a);
            // Tolerance: central differences are accurate to ~1e-7 relative here.
            assert!((num - ana).norm() < 1e-5 * (1.0 + ana.norm()), "camera param {a}: {num} vs {ana}");
        }
        for a in 0..3 {
            let mut d = Vector3::zeros();
            d[a] = h;
            let num = (pred(&c, &(x + d)) - pred(&c, &(x - d))) / (2.0 * h);
            let ana = pr.d_pixel_d_point.column(a);
            assert!((num - ana).norm() < 1e-5 * (1.0 + ana.norm()), "point coord {a}");
        }
    }

    #[test]
    fn reads_the_tiny_problem() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/bal/dubrovnik-3-7-pre.txt");
        let Ok(p) = read_bal(&path) else {
            // The shared data are beside the workspace in CI; nothing to check without them.
            assert!(!path.exists(), "{} exists but failed to read", path.display());
            return;
        };
        assert_eq!((p.cameras.len(), p.points.len(), p.observations.len()), (3, 7, 19));
    }

    #[test]
    fn malformed_files_name_the_line() {
        let good = "1 1 1\n0 0 1.5 2.5\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0.2\n0.3\n";
        assert!(parse_bal(good, "g").is_ok());
        let cases = [
            ("1 1 1\n0 0 1.5 x2.5\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0.2\n0.3\n", 2),
            ("1 1 1\n0 3 1.5 2.5\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0.2\n0.3\n", 2),
            ("1 1 1\n0 0 1.5 2.5\n0\n0\n0\n0\n0\n-5\nnan\n0\n0\n0.1\n0.2\n0.3\n", 9),
            ("1 1 1\n0 0 1.5 2.5\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0.2\n", 13),
            ("1 -1 1\n", 1),
            ("1 1 1\n0 0 1.5 2.5\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0.2\n0.3\n7\n", 15),
        ];
        for (text, line) in cases {
            match parse_bal(text, "m.txt") {
                Err(BundleError::Parse { line: l, path, .. }) => {
                    assert_eq!((l, path.as_str()), (line, "m.txt"), "{text:?}");
                }
                other => panic!("expected a parse error at line {line}, got {other:?}"),
            }
        }
    }

    #[test]
    fn write_then_read_round_trips() {
        let good = "2 1 2\n0 0 1.5 2.5\n1 0 -1 3\n0\n0\n0\n0\n0\n-5\n100\n0\n0\n0.1\n0\n0\n1\n0\n-5\n100\n0\n0\n0.1\n0.2\n0.3\n";
        let p = parse_bal(good, "g").unwrap();
        let q = parse_bal(&write_bal(&p), "w").unwrap();
        assert_eq!(p.cameras, q.cameras);
        assert_eq!(p.points, q.points);
        assert_eq!(p.observations, q.observations);
    }
}
