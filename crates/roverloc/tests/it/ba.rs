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
// The mission target (integrated BA within 1 % of distance at every station past 20 m, goal 0.2 %)
// is checked by `cargo xtask validate`, which exits non-zero on the miss. Today it is missed on
// `quick` (7.6 %, the onboard figure): the tie-point network finds no cross-site ties between the
// sites of quick (they look at each other from opposite directions), so nothing links the sites
// but the onboard priors. This test holds what the stage does today against truth: it runs, lowers
// the image residuals, and leaves no station worse than the onboard solution.
fn integrated_bundle_adjustment_of_quick_runs_and_is_no_worse_than_onboard() {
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
    let integrated = pct(&report, "ba_integrated");
    let onboard = pct(&report, "onboard");
    // No worse than onboard, to 1 mm at the last station and 0.01 points of the percentage.
    assert!(integrated <= onboard + 0.01, "integrated {integrated} % vs onboard {onboard} %");
    assert!(final_m(&report, "ba_integrated") <= final_m(&report, "onboard") + 1e-3);
    // The incremental solution exists for the same stations.
    let n = |s: &str| report["localization"][s]["stations"].as_array().map_or(0, Vec::len);
    assert_eq!(n("ba_incremental"), n("ba_integrated"));
    assert!(n("ba_integrated") >= 2);
    std::fs::remove_dir_all(dir).unwrap();
}
