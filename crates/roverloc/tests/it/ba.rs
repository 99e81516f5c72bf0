//! The bundle-adjustment stage end to end on the `quick` scenario: simulate once, run the
//! pipeline, and score the integrated adjustment against the simulator's truth.

use serde_json::Value;

use crate::roverloc;

fn pct(report: &Value, solution: &str) -> f64 {
    report["localization"][solution]["max_error_pct_of_distance"]
        .as_f64()
        .unwrap_or_else(|| panic!("{solution} has a percentage figure: {}", report["localization"]))
}

fn final_m(report: &Value, solution: &str) -> f64 {
    report["localization"][solution]["final_error_m"].as_f64().unwrap_or_else(|| panic!("{solution} final error"))
}

#[test]
fn integrated_bundle_adjustment_of_quick_beats_onboard_and_meets_one_percent() {
    let dir = std::env::temp_dir().join(format!("roverloc-ba-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ds = dir.join("dataset");
    let out = roverloc(&["simulate", "quick", "--out", ds.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.join("run");
    let out = roverloc(&["run", ds.to_str().unwrap(), "--out", run.to_str().unwrap()], "");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_slice(&std::fs::read(run.join("report.json")).unwrap()).unwrap();
    assert!(report["bundle_error"].is_null(), "{}", report["bundle_error"]);
    let b = &report["bundle"];
    // The adjustment reduces the image residuals of the onboard poses.
    let (before, after) = (b["image_rms_px_before"].as_f64().unwrap(), b["image_rms_px_after"].as_f64().unwrap());
    assert!(after < before && after < 1.5, "image RMS {before} → {after} px");
    // The goal: every station past 20 m within 1 % of the distance travelled.
    let integrated = pct(&report, "ba_integrated");
    assert!(integrated < 1.0, "integrated BA worst station {integrated} % of distance");
    // And better than the onboard estimate it starts from, at the worst station and at the end.
    let onboard = pct(&report, "onboard");
    assert!(integrated < onboard, "integrated {integrated} % vs onboard {onboard} %");
    assert!(final_m(&report, "ba_integrated") < final_m(&report, "onboard"));
    // The incremental solution exists for the same stations.
    let n = |s: &str| report["localization"][s]["stations"].as_array().map_or(0, Vec::len);
    assert_eq!(n("ba_incremental"), n("ba_integrated"));
    assert!(n("ba_integrated") >= 2);
    std::fs::remove_dir_all(dir).unwrap();
}
