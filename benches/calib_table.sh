#!/usr/bin/env bash
# Issue 13's end-to-end figure over several seeds: for each, `honeycombd synth --scene` →
# `honeycombd calibrate` → `honeycombd replay` of the block → serial link over ptys →
# `honeycombd controller-sim --json`, the controller's nodes against the truth in the table
# board's millimetres; and the same recording through the scale and homography forms fitted
# to the table view (tests/calib_scene.rs, the ignored `table` test). Prints one markdown
# table row per seed (docs/results.md).
#
#   benches/calib_table.sh [SEED...]        (default: 1 2 3 4 5)
#   CALIB_SIZE=640x480 benches/calib_table.sh 7   (default size 1280x960)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${*:-1 2 3 4 5}"
CALIB_SEEDS="$seeds" CALIB_SIZE="${CALIB_SIZE:-1280x960}" \
    nice cargo test --quiet --test calib_scene -- --ignored --exact table --nocapture 2>&1 |
    grep '^|'
