//! Telemetry and truth streams as CSV: a header line naming every column (with its unit), then one
//! record per line. Readers check the header, the number of fields, that every number is finite
//! and that times increase, and name the file and line of anything wrong.
//!
//! Wheel order everywhere: LF, LM, LR, RF, RM, RR (left/right, front/middle/rear); steered wheels:
//! LF, LR, RF, RR. Vectors are in the rover frame (+X forward, +Y right, +Z down) unless named.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DatasetError, Result};
use crate::manifest::PoseRecord;

/// One IMU interval: integrated increments over `dt_s` ending at `tdb_s`, rover frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// End of the interval, TDB seconds past J2000.0.
    pub tdb_s: f64,
    /// Length of the interval, seconds.
    pub dt_s: f64,
    /// Integrated angular rate (delta angle) about X, Y, Z, radians.
    pub delta_angle_rad: [f64; 3],
    /// Integrated specific force (delta velocity) along X, Y, Z, m/s.
    pub delta_velocity_m_s: [f64; 3],
}

/// Wheel encoders and steering at one time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EncoderSample {
    /// TDB seconds past J2000.0.
    pub tdb_s: f64,
    /// Cumulative encoder counts per wheel (LF, LM, LR, RF, RM, RR), positive forward.
    pub wheel_counts: [i64; 6],
    /// Steering angles of LF, LR, RF, RR, radians, positive turning right (about +Z down).
    pub steer_rad: [f64; 4],
}

/// A sun observation (Pancam sun finding).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SunObservation {
    /// TDB seconds past J2000.0.
    pub tdb_s: f64,
    /// Unit vector toward the sun in the rover frame, as measured.
    pub direction_rover: [f64; 3],
    /// Its 1-σ angular uncertainty, radians.
    pub sigma_rad: f64,
}

/// The true rover pose at one time (truth only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RoverPoseTruth {
    /// TDB seconds past J2000.0.
    pub tdb_s: f64,
    /// The rover pose in the S frame, `t_s_rover`.
    pub t_s_rover: PoseRecord,
}

/// The true rover pose at an image (truth only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImagePoseTruth {
    /// Image id.
    pub image: String,
    /// The rover pose in the S frame, `t_s_rover`.
    pub t_s_rover: PoseRecord,
}

/// Header of the IMU file.
pub const IMU_HEADER: &str = "tdb_s,dt_s,dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dv_x_m_s,dv_y_m_s,dv_z_m_s";
/// Header of the encoder file.
pub const ENCODER_HEADER: &str =
    "tdb_s,count_lf,count_lm,count_lr,count_rf,count_rm,count_rr,steer_lf_rad,steer_lr_rad,steer_rf_rad,steer_rr_rad";
/// Header of the sun-observation file.
pub const SUN_HEADER: &str = "tdb_s,sun_x_rover,sun_y_rover,sun_z_rover,sigma_rad";
/// Header of the rover-pose truth file.
pub const ROVER_TRUTH_HEADER: &str = "tdb_s,north_m,east_m,down_m,qw,qx,qy,qz";
/// Header of the image-pose truth file.
pub const IMAGE_TRUTH_HEADER: &str = "image,north_m,east_m,down_m,qw,qx,qy,qz";

/// Shortest text that reads back to the same f64.
fn num(out: &mut String, v: f64) {
    let _ = write!(out, "{v}");
}

fn row(out: &mut String, values: &[f64]) {
    for (k, v) in values.iter().enumerate() {
        if k > 0 {
            out.push(',');
        }
        num(out, *v);
    }
    out.push('\n');
}

/// The IMU file's text.
pub fn imu_to_csv(samples: &[ImuSample]) -> String {
    let mut out = format!("{IMU_HEADER}\n");
    for s in samples {
        let [a, b, c] = s.delta_angle_rad;
        let [d, e, f] = s.delta_velocity_m_s;
        row(&mut out, &[s.tdb_s, s.dt_s, a, b, c, d, e, f]);
    }
    out
}

/// The encoder file's text.
pub fn encoders_to_csv(samples: &[EncoderSample]) -> String {
    let mut out = format!("{ENCODER_HEADER}\n");
    for s in samples {
        num(&mut out, s.tdb_s);
        for c in s.wheel_counts {
            let _ = write!(out, ",{c}");
        }
        for a in s.steer_rad {
            out.push(',');
            num(&mut out, a);
        }
        out.push('\n');
    }
    out
}

/// The sun file's text.
pub fn sun_to_csv(samples: &[SunObservation]) -> String {
    let mut out = format!("{SUN_HEADER}\n");
    for s in samples {
        let [x, y, z] = s.direction_rover;
        row(&mut out, &[s.tdb_s, x, y, z, s.sigma_rad]);
    }
    out
}

/// The rover-pose truth file's text.
pub fn rover_truth_to_csv(samples: &[RoverPoseTruth]) -> String {
    let mut out = format!("{ROVER_TRUTH_HEADER}\n");
    for s in samples {
        let n = s.t_s_rover.numbers();
        row(&mut out, &[s.tdb_s, n[0], n[1], n[2], n[3], n[4], n[5], n[6]]);
    }
    out
}

/// The image-pose truth file's text.
pub fn image_truth_to_csv(samples: &[ImagePoseTruth]) -> String {
    let mut out = format!("{IMAGE_TRUTH_HEADER}\n");
    for s in samples {
        out.push_str(&s.image);
        out.push(',');
        row(&mut out, &s.t_s_rover.numbers());
    }
    out
}

/// A parsed CSV file: its data lines, each with its 1-based line number and fields.
pub(crate) struct Table<'a> {
    file: String,
    pub(crate) rows: Vec<(usize, Vec<&'a str>)>,
}

pub(crate) fn table<'a>(text: &'a str, file: &str, header: &str) -> Result<Table<'a>> {
    let mut lines = text.lines().enumerate();
    let bad = |line: usize, message: String| DatasetError::Csv { file: file.to_string(), line, message };
    match lines.next() {
        Some((_, first)) if first.trim() == header => {}
        Some((_, first)) => return Err(bad(1, format!("header {first:?} is not {header:?}"))),
        None => return Err(bad(1, "empty file (no header)".into())),
    }
    let width = header.split(',').count();
    let mut rows = Vec::new();
    for (i, line) in lines {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != width {
            return Err(bad(i + 1, format!("{} fields, expected {width}", fields.len())));
        }
        rows.push((i + 1, fields));
    }
    Ok(Table { file: file.to_string(), rows })
}

impl Table<'_> {
    fn f64(&self, line: usize, fields: &[&str], k: usize, header: &str) -> Result<f64> {
        let name = header.split(',').nth(k).unwrap_or("?");
        let v: f64 = fields[k].parse().map_err(|_| DatasetError::Csv {
            file: self.file.clone(),
            line,
            message: format!("{name} = {:?} is not a number", fields[k]),
        })?;
        if !v.is_finite() {
            return Err(DatasetError::Csv { file: self.file.clone(), line, message: format!("{name} is not finite") });
        }
        Ok(v)
    }

    fn check_time(&self, line: usize, previous: &mut Option<f64>, t: f64) -> Result<()> {
        if let Some(p) = *previous
            && t <= p
        {
            return Err(DatasetError::TimeNotIncreasing {
                file: self.file.clone(),
                record: format!("line {line}"),
                time_s: t,
                previous_s: p,
            });
        }
        *previous = Some(t);
        Ok(())
    }
}

/// Reads the IMU file's text (`file` names it in errors).
pub fn imu_from_csv(text: &str, file: &str) -> Result<Vec<ImuSample>> {
    let t = table(text, file, IMU_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    let mut prev = None;
    for (line, f) in &t.rows {
        let v: Vec<f64> = (0..8).map(|k| t.f64(*line, f, k, IMU_HEADER)).collect::<Result<_>>()?;
        t.check_time(*line, &mut prev, v[0])?;
        if v[1] <= 0.0 {
            return Err(DatasetError::Csv { file: file.into(), line: *line, message: "dt_s must be positive".into() });
        }
        out.push(ImuSample {
            tdb_s: v[0],
            dt_s: v[1],
            delta_angle_rad: [v[2], v[3], v[4]],
            delta_velocity_m_s: [v[5], v[6], v[7]],
        });
    }
    Ok(out)
}

/// Reads the encoder file's text.
pub fn encoders_from_csv(text: &str, file: &str) -> Result<Vec<EncoderSample>> {
    let t = table(text, file, ENCODER_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    let mut prev = None;
    for (line, f) in &t.rows {
        let tdb = t.f64(*line, f, 0, ENCODER_HEADER)?;
        t.check_time(*line, &mut prev, tdb)?;
        let mut counts = [0i64; 6];
        for (k, c) in counts.iter_mut().enumerate() {
            *c = f[1 + k].parse().map_err(|_| DatasetError::Csv {
                file: file.into(),
                line: *line,
                message: format!("wheel count {:?} is not an integer", f[1 + k]),
            })?;
        }
        let mut steer = [0.0; 4];
        for (k, s) in steer.iter_mut().enumerate() {
            *s = t.f64(*line, f, 7 + k, ENCODER_HEADER)?;
        }
        out.push(EncoderSample { tdb_s: tdb, wheel_counts: counts, steer_rad: steer });
    }
    Ok(out)
}

/// Reads the sun file's text.
pub fn sun_from_csv(text: &str, file: &str) -> Result<Vec<SunObservation>> {
    let t = table(text, file, SUN_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    let mut prev = None;
    for (line, f) in &t.rows {
        let v: Vec<f64> = (0..5).map(|k| t.f64(*line, f, k, SUN_HEADER)).collect::<Result<_>>()?;
        t.check_time(*line, &mut prev, v[0])?;
        let norm = (v[1] * v[1] + v[2] * v[2] + v[3] * v[3]).sqrt();
        if (norm - 1.0).abs() > 1e-6 || v[4] < 0.0 {
            return Err(DatasetError::Csv {
                file: file.into(),
                line: *line,
                message: format!("sun direction norm {norm} is not 1, or sigma_rad {} < 0", v[4]),
            });
        }
        out.push(SunObservation { tdb_s: v[0], direction_rover: [v[1], v[2], v[3]], sigma_rad: v[4] });
    }
    Ok(out)
}

fn pose_from(t: &Table<'_>, line: usize, f: &[&str], first: usize, header: &str) -> Result<PoseRecord> {
    let v: Vec<f64> = (first..first + 7).map(|k| t.f64(line, f, k, header)).collect::<Result<_>>()?;
    let q = [v[3], v[4], v[5], v[6]];
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 1e-6 {
        return Err(DatasetError::Csv {
            file: t.file.clone(),
            line,
            message: format!("quaternion norm {norm} is not 1"),
        });
    }
    Ok(PoseRecord { position_m: [v[0], v[1], v[2]], quaternion_wxyz: q })
}

/// Reads the rover-pose truth file's text.
pub fn rover_truth_from_csv(text: &str, file: &str) -> Result<Vec<RoverPoseTruth>> {
    let t = table(text, file, ROVER_TRUTH_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    let mut prev = None;
    for (line, f) in &t.rows {
        let tdb = t.f64(*line, f, 0, ROVER_TRUTH_HEADER)?;
        t.check_time(*line, &mut prev, tdb)?;
        out.push(RoverPoseTruth { tdb_s: tdb, t_s_rover: pose_from(&t, *line, f, 1, ROVER_TRUTH_HEADER)? });
    }
    Ok(out)
}

/// Reads the image-pose truth file's text.
pub fn image_truth_from_csv(text: &str, file: &str) -> Result<Vec<ImagePoseTruth>> {
    let t = table(text, file, IMAGE_TRUTH_HEADER)?;
    let mut out = Vec::with_capacity(t.rows.len());
    for (line, f) in &t.rows {
        out.push(ImagePoseTruth {
            image: f[0].to_string(),
            t_s_rover: pose_from(&t, *line, f, 1, IMAGE_TRUTH_HEADER)?,
        });
    }
    Ok(out)
}

/// Reads a whole text file, naming it in the error.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|source| DatasetError::Io { path: path.to_path_buf(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_are_exact() {
        let imu = vec![
            ImuSample {
                tdb_s: 1.0e8,
                dt_s: 0.125,
                delta_angle_rad: [1e-7, -2e-7, 3.3e-5],
                delta_velocity_m_s: [0.001, -0.002, -0.46375],
            },
            ImuSample {
                tdb_s: 1.0e8 + 0.125,
                dt_s: 0.125,
                delta_angle_rad: [0.1, 0.2, 0.3],
                delta_velocity_m_s: [1.0 / 3.0, 0.0, 0.0],
            },
        ];
        assert_eq!(imu_from_csv(&imu_to_csv(&imu), "imu.csv").unwrap(), imu);
        let enc =
            vec![EncoderSample { tdb_s: 5.0, wheel_counts: [1, -2, 3, 4, 5, 6], steer_rad: [0.1, -0.1, 0.2, -0.2] }];
        assert_eq!(encoders_from_csv(&encoders_to_csv(&enc), "e.csv").unwrap(), enc);
        let sun = vec![SunObservation { tdb_s: 5.0, direction_rover: [0.6, 0.0, -0.8], sigma_rad: 0.003 }];
        assert_eq!(sun_from_csv(&sun_to_csv(&sun), "s.csv").unwrap(), sun);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let text = format!("{IMU_HEADER}\n1,0.125,0,0,0,0,0,0\n2,0.125,0,0,NaN,0,0,0\n");
        let e = imu_from_csv(&text, "telemetry/imu.csv").unwrap_err().to_string();
        assert!(e.contains("telemetry/imu.csv") && e.contains("line 3") && e.contains("dtheta_z_rad"), "{e}");
        let text = format!("{IMU_HEADER}\n2,0.125,0,0,0,0,0,0\n1,0.125,0,0,0,0,0,0\n");
        let e = imu_from_csv(&text, "imu.csv").unwrap_err();
        assert!(matches!(e, DatasetError::TimeNotIncreasing { .. }), "{e}");
        let e = imu_from_csv("time,x\n", "imu.csv").unwrap_err().to_string();
        assert!(e.contains("header"), "{e}");
        let e = sun_from_csv(&format!("{SUN_HEADER}\n1,1,1,1,0.1\n"), "sun.csv").unwrap_err().to_string();
        assert!(e.contains("norm"), "{e}");
        let e = encoders_from_csv(&format!("{ENCODER_HEADER}\n1,1,2,3\n"), "enc.csv").unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("4 fields"), "{e}");
    }
}
