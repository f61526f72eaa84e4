#!/usr/bin/env bash
# Our calibration beside OpenCV's on the same views (benches/calib_opencv.py, in the OpenCV
# venv of benches/opencv_venv.sh): for each seed, `honeycombd synth --scene` and
# `honeycombd calibrate`, then OpenCV's findChessboardCorners + cornerSubPix +
# calibrateCamera + solvePnP; reprojection RMS, parameter error against the true camera and
# the top-face nodes' error in mm, ours and OpenCV's. Prints a markdown table
# (docs/results.md).
#
#   benches/calib_opencv.sh [SEED...]   (default: 1 2 3 4 5; CALIB_SIZE=WxH, default 1280x960)
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${*:-1 2 3 4 5}"
size="${CALIB_SIZE:-1280x960}"
python=$(benches/opencv_venv.sh)
cargo build --quiet
bin=target/debug/honeycombd
# The scenes benches/calib_table.sh left, or new ones.
work=target/calib-scenes/$size
mkdir -p "$work"
dirs=()
for seed in $seeds; do
    dir="$work/scene_$seed"
    if [ ! -e "$dir/truth.json" ]; then
        rm -rf "$dir"
        nice "$bin" synth --scene "$dir" --seed "$seed" --size "$size" >&2
    fi
    board=$(jq -r .scene.board "$dir/truth.json")
    nice "$bin" calibrate --board "$board" --table "$dir/table.png" --out "$dir/calibration.toml" \
        "$dir"/views/*.png 2>"$dir/calibrate.log" || { cat "$dir/calibrate.log" >&2; exit 1; }
    dirs+=("$dir")
done
nice "$python" benches/calib_opencv.py "${dirs[@]}" >"$work/opencv.jsonl"
"$python" - "$work/opencv.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
print("| seed | views (OpenCV found) | reproj RMS px ours / OpenCV | node RMS mm ours / OpenCV "
      "| node worst mm ours / OpenCV | fx err px ours / OpenCV | cx, cy err px ours / OpenCV "
      "| k1 err ours / OpenCV | p1, p2 err ours / OpenCV |")
print("|---|---|---|---|---|---|---|---|---|")
for r in rows:
    o, c = r["ours"], r["opencv"]
    po, pc = o["param_error"], c["param_error"]
    print(f"| {r['seed']} | {r['views']} ({c['views_found']}) "
          f"| {o['reprojection_rms_px']:.3f} / {c['reprojection_rms_px']:.3f} "
          f"| {o['node_rms_mm']:.4f} / {c['node_rms_mm']:.4f} "
          f"| {o['node_worst_mm']:.4f} / {c['node_worst_mm']:.4f} "
          f"| {po['fx']:+.2f} / {pc['fx']:+.2f} "
          f"| {po['cx']:+.2f}, {po['cy']:+.2f} / {pc['cx']:+.2f}, {pc['cy']:+.2f} "
          f"| {po['k1']:+.4f} / {pc['k1']:+.4f} "
          f"| {po['p1']:+.1e}, {po['p2']:+.1e} / {pc['p1']:+.1e}, {pc['p2']:+.1e} |")
PY
