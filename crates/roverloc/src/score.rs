//! Scoring a localization solution against truth: the figures of the MER paper.
//!
//! A station is a site: the rover's position when it arrived there. Its error is the 3-D distance
//! between the estimated and the true position in the S frame; the primary figure is that error
//! divided by the path length travelled to the station, over stations past
//! [`MIN_DISTANCE_FOR_PCT_M`] (the paper's "1 % of the distance travelled").

use serde::Serialize;

/// Stations closer than this (path length) are left out of the percentage figure, metres.
pub const MIN_DISTANCE_FOR_PCT_M: f64 = 20.0;

/// An estimated station position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationEstimate {
    /// Site id.
    pub site: u32,
    /// Estimated position in the S frame, metres.
    pub position_s_m: [f64; 3],
    /// Predicted 1-σ of the 3-D position (sqrt of the covariance trace), when the solution has one.
    pub sigma_m: Option<f64>,
}

/// A true station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationTruth {
    /// Site id.
    pub site: u32,
    /// True position in the S frame, metres.
    pub position_s_m: [f64; 3],
    /// Path length travelled to it, metres.
    pub distance_m: f64,
}

/// One scored station (a JSON contract: field names are fixed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StationScore {
    /// Site id.
    pub site: u32,
    /// Path length travelled to it, metres.
    pub distance_m: f64,
    /// Straight-line horizontal distance from the lander (S-frame origin), metres.
    pub range_from_lander_m: f64,
    /// 3-D error against truth, metres.
    pub error_m: f64,
    /// Predicted 1-σ, metres, when the solution has one.
    pub sigma_m: Option<f64>,
    /// Estimated position in the S frame, metres (for the report's plan view).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_s_m: Option<[f64; 3]>,
    /// True position in the S frame, metres (for the report's plan view).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth_s_m: Option<[f64; 3]>,
}

/// A scored solution (a JSON contract: field names are fixed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LocalizationScore {
    /// Every station the solution estimated and truth knows.
    pub stations: Vec<StationScore>,
    /// max(error / distance) × 100 over stations past 20 m; `None` when there is none.
    pub max_error_pct_of_distance: Option<f64>,
    /// Error at the last station, metres.
    pub final_error_m: Option<f64>,
}

/// Scores `estimates` against `truth` (matched by site id; sites missing from either are skipped).
pub fn score(estimates: &[StationEstimate], truth: &[StationTruth]) -> LocalizationScore {
    let mut stations = Vec::new();
    for t in truth {
        let Some(e) = estimates.iter().find(|e| e.site == t.site) else { continue };
        let d: f64 = (0..3).map(|k| (e.position_s_m[k] - t.position_s_m[k]).powi(2)).sum::<f64>().sqrt();
        stations.push(StationScore {
            site: t.site,
            distance_m: t.distance_m,
            range_from_lander_m: t.position_s_m[0].hypot(t.position_s_m[1]),
            error_m: d,
            sigma_m: e.sigma_m,
            position_s_m: Some(e.position_s_m),
            truth_s_m: Some(t.position_s_m),
        });
    }
    stations.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
    let max_error_pct_of_distance = stations
        .iter()
        .filter(|s| s.distance_m > MIN_DISTANCE_FOR_PCT_M)
        .map(|s| 100.0 * s.error_m / s.distance_m)
        .max_by(f64::total_cmp);
    let final_error_m = stations.last().map(|s| s.error_m);
    LocalizationScore { stations, max_error_pct_of_distance, final_error_m }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentages_skip_near_stations_and_take_the_worst() {
        let truth = [
            StationTruth { site: 0, position_s_m: [0.0, 0.0, 0.0], distance_m: 0.0 },
            StationTruth { site: 1, position_s_m: [10.0, 0.0, 0.0], distance_m: 10.0 },
            StationTruth { site: 2, position_s_m: [30.0, 40.0, 0.0], distance_m: 50.0 },
            StationTruth { site: 3, position_s_m: [60.0, 80.0, 0.0], distance_m: 100.0 },
        ];
        let est = [
            StationEstimate { site: 1, position_s_m: [12.0, 0.0, 0.0], sigma_m: Some(0.5) },
            StationEstimate { site: 2, position_s_m: [30.0, 40.0, 1.0], sigma_m: None },
            StationEstimate { site: 3, position_s_m: [60.0, 80.0, -0.5], sigma_m: None },
            StationEstimate { site: 9, position_s_m: [0.0; 3], sigma_m: None },
        ];
        let s = score(&est, &truth);
        assert_eq!(s.stations.len(), 3);
        // Site 1 (20 % at 10 m) is inside 20 m and left out; worst is site 2: 1 m / 50 m = 2 %.
        assert!((s.max_error_pct_of_distance.unwrap() - 2.0).abs() < 1e-12);
        assert!((s.final_error_m.unwrap() - 0.5).abs() < 1e-12);
        assert!((s.stations[1].range_from_lander_m - 50.0).abs() < 1e-12);
        assert_eq!(score(&[], &truth).max_error_pct_of_distance, None);
    }
}
