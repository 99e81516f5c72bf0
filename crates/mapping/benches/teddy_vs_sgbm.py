#!/usr/bin/env python3
"""Side-by-side disparity benchmark: roverloc's dense matcher against OpenCV StereoSGBM.

Runs both on the same rectified pair in the same run, scores both with one scoring function (the
same rule as `mapping::disparity::score`: over pixels with known truth, density = matched / known,
bad = |d - truth| > 1 px among matched, MAE over matched, and MAE over the good ones), and prints a
table (markdown) plus one JSON line per method.

Needs `pip install opencv-python-headless` (never part of CI). Usage, from the workspace root:

    cargo build --release -p roverloc
    python3 crates/mapping/benches/teddy_vs_sgbm.py [--pair DIR] [--runs 5]

DIR holds im2.ppm (left), im6.ppm (right), disp2.pgm (truth x 4, 0 = unknown); default
../shared/data/stereo/teddy. SGBM uses the README's settings (block 5, P1 = 8*25, P2 = 32*25,
uniqueness 10, speckle 100/2, disp12MaxDiff 1, full 8-path mode, 64 disparities, gray input).
Times: median of --runs runs, matching only (images in memory) for both.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np


def score(disp, truth, threshold=1.0):
    known = np.isfinite(truth) & (truth > 0)
    matched = known & np.isfinite(disp)
    err = np.abs(disp[matched] - truth[matched])
    good = err <= threshold
    n_known, n_matched = int(known.sum()), int(matched.sum())
    return {
        "known_px": n_known,
        "matched_px": n_matched,
        "density": n_matched / max(n_known, 1),
        "bad_fraction": float((~good).sum()) / max(n_matched, 1),
        "mae_px": float(err.mean()) if n_matched else float("nan"),
        "mae_good_px": float(err[good].mean()) if good.any() else float("nan"),
    }


def run_sgbm(left_path, right_path, num_disp, runs):
    left = cv2.imread(left_path, cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(right_path, cv2.IMREAD_GRAYSCALE)
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=num_disp,
        blockSize=block,
        P1=8 * block * block,
        P2=32 * block * block,
        disp12MaxDiff=1,
        uniquenessRatio=10,
        speckleWindowSize=100,
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_HH,
    )
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        raw = sgbm.compute(left, right)
        times.append(time.perf_counter() - t0)
    disp = raw.astype(np.float32) / 16.0
    disp[raw < 0] = np.nan
    return disp, statistics.median(times)


def run_roverloc(binary, left_path, right_path, num_disp, runs, extra):
    times, summary = [], None
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "disp.tif")
        for _ in range(runs):
            cmd = [binary, "disparity", left_path, right_path, "--max-disparity", str(num_disp), "--out", out, "--json"]
            res = subprocess.run(cmd + extra, check=True, capture_output=True, text=True)
            summary = json.loads(res.stdout.strip().splitlines()[-1])
            times.append(summary["match_s"])
        disp = cv2.imread(out, cv2.IMREAD_UNCHANGED).astype(np.float32)
    return disp, statistics.median(times), summary


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.abspath(os.path.join(here, "..", "..", ".."))
    ap = argparse.ArgumentParser()
    ap.add_argument("--pair", default=os.path.join(root, "..", "shared", "data", "stereo", "teddy"))
    ap.add_argument("--binary", default=os.path.join(root, "target", "release", "roverloc"))
    ap.add_argument("--num-disparities", type=int, default=64)
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    left, right = os.path.join(args.pair, "im2.ppm"), os.path.join(args.pair, "im6.ppm")
    truth = cv2.imread(os.path.join(args.pair, "disp2.pgm"), cv2.IMREAD_UNCHANGED).astype(np.float32) / 4.0

    rows = []
    d, t = run_sgbm(left, right, args.num_disparities, args.runs)
    rows.append(("OpenCV StereoSGBM " + cv2.__version__, score(d, truth), t))
    for label, extra in (("roverloc SGM (no LSM)", ["--no-lsm"]), ("roverloc SGM + LSM", [])):
        d, t, _ = run_roverloc(args.binary, left, right, args.num_disparities, args.runs, extra)
        rows.append((label, score(d, truth), t))

    print("| method | density | bad 1.0 | MAE px | MAE of good px | time s |")
    print("|---|---|---|---|---|---|")
    for label, s, t in rows:
        print(
            f"| {label} | {100 * s['density']:.1f} % | {100 * s['bad_fraction']:.1f} % | {s['mae_px']:.3f} | "
            f"{s['mae_good_px']:.3f} | {t:.3f} |"
        )
    for label, s, t in rows:
        print(json.dumps({"method": label, "time_s": t, **s}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
