//! The `tiepoints` section of `report.json`: per kind of tie (`intra_stereo`, `inter_stereo`,
//! `cross_site`) the number of ties, `error_px_rms` and `error_px_p95` against truth, and
//! `outlier_rate` (ties more than 2 px from truth that survived the checks).
//!
//! Scoring needs, for every tie, the true position in the second image of the first image's
//! pixel: the true camera models of both images and the true surface (a range image of the first).
//! Until the dataset's truth carries them (issue 11, the simulator's side), `roverloc run` leaves
//! the section out; the crate's tests score rendered scenes by ray-casting the simulator's world
//! (`crates/tiepoints/tests/it/rendered.rs`).

use std::collections::BTreeMap;

use serde::Serialize;
use tiepoints::{KindScore, Network, Tie, TruthOfTie, score_ties};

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
}

/// Scores a network; `truth` gives each tie's true position in its second image (scoring only:
/// the network was built without it).
pub fn score(network: &Network, truth: impl Fn(&Tie) -> TruthOfTie) -> TiepointsReport {
    TiepointsReport {
        kinds: score_ties(&network.ties, truth),
        pairs: network.pairs.len(),
        points: network.points,
        observations: network.observations.len(),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use tiepoints::TieKind;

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
}
