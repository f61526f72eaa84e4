#!/usr/bin/env bash
# Issue 13's end-to-end figure over several seeds: for each, `honeycombd synth --scene` →
# `honeycombd calibrate` → `honeycombd replay` of the block → serial link over ptys →
# `honeycombd controller-sim --json`, the controller's nodes against the truth in the table
# board's millimetres; and the same recording through the scale and homography forms fitted
# to the table view (tests/calib_scene.rs, the ignored `table` test). Prints two markdown
# tables (docs/results.md): one row per seed over every node the controller holds, junctions
# and degree 1-2 nodes apart; then the same nodes by distance to the image border and degree.
# Seed 7 lays its block at 0 mm.
#
#   benches/calib_table.sh [SEED...]        (default: 1 2 3 4 5 6 7)
#   CALIB_SIZE=640x480 benches/calib_table.sh 7   (default size 1280x960)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${*:-1 2 3 4 5 6 7}"
size="${CALIB_SIZE:-1280x960}"
mkdir -p "target/calib-scenes/$size"
log="target/calib-scenes/$size/table.log"
# The rows are the test's stdout; cargo's and the programs' messages go to the log.
CALIB_SEEDS="$seeds" CALIB_SIZE="$size" \
    nice cargo test --quiet --test calib_scene -- --ignored --exact table --nocapture 2>"$log" |
    grep '^|' || { echo "calib_table: failed, see $log" >&2; exit 1; }
