#!/usr/bin/env bash
# Side-by-side BAL benchmark: roverloc's bundle adjuster and Ceres 2.1 (../shared/peers/bal_ceres.cc)
# on the same problems, in one run, alternating, 2 threads each. Not part of CI (Ceres is not a
# dependency). Usage, from the workspace root:
#   CERES=/work/wt/ceres-build/bal_ceres crates/bundle/benches/bal_vs_ceres.sh [ROUNDS]
# The peer: apt-get install -y --no-install-recommends libceres-dev g++, then
#   g++ -O3 -DNDEBUG -std=c++17 -I/usr/include/eigen3 ../shared/peers/bal_ceres.cc -o bal_ceres \
#       -lceres -lglog -lpthread
# Builds the release binary and the synthetic (unseen) problem first. Prints one JSON line per run.
set -euo pipefail
ROUNDS=${1:-3}
CERES=${CERES:-/work/wt/ceres-build/bal_ceres}
ROOT=$(cd "$(dirname "$0")/../../.." && pwd)
DATA="$ROOT/../shared/data/bal"
OUT="$ROOT/target/bal-bench"
mkdir -p "$OUT"
cargo build --release -q -p roverloc --bin roverloc
cargo run --release -q -p bundle --example synth_bal -- "$OUT/synth-400.txt" 7 400 40000
PROBLEMS=("$DATA/problem-49-7776-pre.txt.bz2" "$OUT/synth-400.txt")
export RAYON_NUM_THREADS=2
for r in $(seq 1 "$ROUNDS"); do
  for p in "${PROBLEMS[@]}"; do
    echo "{\"solver\":\"roverloc\",\"round\":$r,\"result\":$("$ROOT/target/release/roverloc" bundle --bal "$p" --json)}"
    echo "{\"solver\":\"ceres\",\"round\":$r,\"file\":\"$p\",\"result\":$("$CERES" "$p" sparse_schur 50 2 1e-6 2>/dev/null | tr -d '\n')}"
  done
done
