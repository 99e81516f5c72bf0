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
    /// The predicted covariance of the position in the S frame, m², when the solution has one.
    pub covariance_s_m2: Option<[[f64; 3]; 3]>,
}

impl StationEstimate {
    /// A station with its predicted covariance `c` (S frame, m²); `sigma_m` is √trace.
    pub fn with_covariance(site: u32, position_s_m: [f64; 3], c: &nalgebra::Matrix3<f64>) -> Self {
        Self {
            site,
            position_s_m,
            sigma_m: Some(c.trace().max(0.0).sqrt()),
            covariance_s_m2: Some(std::array::from_fn(|i| std::array::from_fn(|j| c[(i, j)]))),
        }
    }
}

/// χ² with 3 degrees of freedom at 95 %: the squared Mahalanobis radius of the 95 % ellipsoid.
pub const CHI2_3_95: f64 = 7.814_727_903_251_178;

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
    /// The predicted covariance of the position in the S frame, m², when the solution has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub covariance_s_m2: Option<[[f64; 3]; 3]>,
    /// Whether the error lies inside the predicted 95 % ellipsoid (`eᵀ C⁻¹ e ≤ χ²₃(95 %)`); absent
    /// without a covariance, for a singular one, and for the start of the traverse (the datum).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub inside_95pct: Option<bool>,
    /// The normalised squared error `eᵀ C⁻¹ e` behind `inside_95pct` (its mean is 3 over stations
    /// whose covariance is right, less where it is too large); absent where `inside_95pct` is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nees: Option<f64>,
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

impl LocalizationScore {
    /// Share of the stations with a 95 % test (`inside_95pct`) that pass it; `None` when none has one.
    pub fn inside_95_share(&self) -> Option<f64> {
        let flags: Vec<bool> = self.stations.iter().filter_map(|s| s.inside_95pct).collect();
        (!flags.is_empty()).then(|| flags.iter().filter(|b| **b).count() as f64 / flags.len() as f64)
    }

    /// Mean of the stations' `nees` (3 for a right covariance of a 3-D position); `None` when no
    /// station has one.
    pub fn mean_nees(&self) -> Option<f64> {
        let v: Vec<f64> = self.stations.iter().filter_map(|s| s.nees).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    }
}

/// Scores `estimates` against `truth` (matched by site id; sites missing from either are skipped).
pub fn score(estimates: &[StationEstimate], truth: &[StationTruth]) -> LocalizationScore {
    let mut stations = Vec::new();
    for t in truth {
        let Some(e) = estimates.iter().find(|e| e.site == t.site) else { continue };
        let d: f64 = (0..3).map(|k| (e.position_s_m[k] - t.position_s_m[k]).powi(2)).sum::<f64>().sqrt();
        let nees = e.covariance_s_m2.filter(|_| t.distance_m > 0.0).and_then(|c| {
            let c = nalgebra::Matrix3::from_fn(|i, j| c[i][j]);
            let err = nalgebra::Vector3::from_fn(|k, _| e.position_s_m[k] - t.position_s_m[k]);
            let d2 = err.dot(&(c.try_inverse()? * err));
            d2.is_finite().then_some(d2)
        });
        let inside_95pct = nees.map(|d2| d2 <= CHI2_3_95);
        stations.push(StationScore {
            site: t.site,
            distance_m: t.distance_m,
            range_from_lander_m: t.position_s_m[0].hypot(t.position_s_m[1]),
            error_m: d,
            sigma_m: e.sigma_m,
            covariance_s_m2: e.covariance_s_m2,
            inside_95pct,
            nees,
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
            StationEstimate { site: 1, position_s_m: [12.0, 0.0, 0.0], sigma_m: Some(0.5), covariance_s_m2: None },
            StationEstimate { site: 2, position_s_m: [30.0, 40.0, 1.0], sigma_m: None, covariance_s_m2: None },
            StationEstimate { site: 3, position_s_m: [60.0, 80.0, -0.5], sigma_m: None, covariance_s_m2: None },
            StationEstimate { site: 9, position_s_m: [0.0; 3], sigma_m: None, covariance_s_m2: None },
        ];
        let s = score(&est, &truth);
        assert_eq!(s.stations.len(), 3);
        // Site 1 (20 % at 10 m) is inside 20 m and left out; worst is site 2: 1 m / 50 m = 2 %.
        assert!((s.max_error_pct_of_distance.unwrap() - 2.0).abs() < 1e-12);
        assert!((s.final_error_m.unwrap() - 0.5).abs() < 1e-12);
        assert!((s.stations[1].range_from_lander_m - 50.0).abs() < 1e-12);
        assert_eq!(score(&[], &truth).max_error_pct_of_distance, None);
    }

    #[test]
    fn the_95_percent_test_is_the_predicted_ellipsoid() {
        // σ 1 m across (east), 0.1 m along (north) and up: an error of 2 m east is inside
        // (d² = 4 ≤ 7.815), though 2 m is more than 2.796·σ/√3 = 1.62 m of the trace's σ; 0.3 m
        // north is outside (d² = 9), though it is far inside that isotropic bound.
        let c = [[0.01, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.01]];
        let truth = [
            StationTruth { site: 0, position_s_m: [0.0; 3], distance_m: 0.0 },
            StationTruth { site: 1, position_s_m: [50.0, 0.0, 0.0], distance_m: 50.0 },
            StationTruth { site: 2, position_s_m: [90.0, 0.0, 0.0], distance_m: 90.0 },
            StationTruth { site: 3, position_s_m: [99.0, 0.0, 0.0], distance_m: 99.0 },
        ];
        let at = |site, p: [f64; 3], cov| StationEstimate {
            site,
            position_s_m: p,
            sigma_m: Some(1.0),
            covariance_s_m2: cov,
        };
        let est = [
            at(0, [0.0, 0.0, 0.001], Some(c)),
            at(1, [50.0, 2.0, 0.0], Some(c)),
            at(2, [90.3, 0.0, 0.0], Some(c)),
            at(3, [99.0, 0.0, 0.0], Some([[0.0; 3]; 3])),
        ];
        let scored = score(&est, &truth);
        let flags: Vec<Option<bool>> = scored.stations.iter().map(|s| s.inside_95pct).collect();
        // The datum and a singular covariance have nothing to test.
        assert_eq!(flags, [None, Some(true), Some(false), None]);
        // Their normalised squared errors, 2² / 1 and 0.3² / 0.01, and the mean of the two.
        let nees: Vec<Option<f64>> = scored.stations.iter().map(|s| s.nees).collect();
        assert!(nees[0].is_none() && nees[3].is_none());
        assert!((nees[1].unwrap() - 4.0).abs() < 1e-9 && (nees[2].unwrap() - 9.0).abs() < 1e-9, "{nees:?}");
        assert!((scored.mean_nees().unwrap() - 6.5).abs() < 1e-9);
    }
}
