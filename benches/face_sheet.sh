#!/usr/bin/env bash
# The `graph` recipe on frames lit from above with a face sheet bonded under the cells
# (issues 13 and 15): the `3d_above` frames of seeds 11-50 that draw one (`bottom_skin`,
# 30 % of seeds) and the block frame 0 of calibration scenes (`synth --scene`, the same
# block and lighting seen through the scene's camera) that draw one. Each frame is scored by
# `honeycombd eval` with its true camera (STEM.camera.toml, the scene's camera.toml). Scenes
# are taken from target/calib-scenes/1280x960 (benches/calib_table.sh writes them there) and
# drawn when missing. Prints a Markdown table; a measurement, not a test.
#
#   benches/face_sheet.sh [BIN] [SCENE_SEED...]   (default target/debug/honeycombd; scenes 4 6 11 15 23 25 29 30)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/debug/honeycombd}
shift || true
scenes=${*:-4 6 11 15 23 25 29 30}
work=target/face-sheet
mkdir -p "$work/one" target/calib-scenes/1280x960
above=$work/3d_above
[ -f "$above/done" ] || { "$bin" synth --preset 3d_above --seed 11 --count 40 --out "$above" >/dev/null && touch "$above/done"; }
# One directory per frame, scored with its own camera: STEM, its set, truth, camera.
frames=()
for truth in "$above"/*.truth.json; do
    stem=$(basename "$truth" .truth.json)
    frames+=("$stem 3d_above $truth $above/$stem.camera.toml $above/$stem.png")
done
for seed in $scenes; do
    scene=target/calib-scenes/1280x960/scene_$seed
    [ -f "$scene/truth.json" ] || "$bin" synth --scene "$scene" --seed "$seed" --size 1280x960 >/dev/null
    png=$work/scene_$seed.png
    [ -f "$png" ] || python3 - "$scene/block/00000000.grey" "$scene/block/00000000.truth.json" "$png" <<'PY'
import json, sys
from PIL import Image
grey, truth, out = sys.argv[1:]
t = json.load(open(truth))
Image.frombytes("L", (t["width"], t["height"]), open(grey, "rb").read()).save(out)
PY
    frames+=("scene_$seed scene $scene/block/00000000.truth.json $scene/camera.toml $png")
done
echo "| frame | set | face sheet albedo | cell mm / block mm | node P | node R | node F1 | node RMS px | mean radial px | edge P | edge R |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for f in "${frames[@]}"; do
    read -r stem set truth camera png <<<"$f"
    python3 -c "import json,sys; sys.exit(0 if json.load(open('$truth'))['params'].get('bottom_skin') else 1)" || continue
    one=$work/one/$stem
    mkdir -p "$one"
    ln -sf "$(realpath "$png")" "$one/$stem.png"
    ln -sf "$(realpath "$truth")" "$one/$stem.truth.json"
    "$bin" eval --truth-dir "$one" --recipe graph --config "$camera" --json >"$one.json"
    python3 - "$stem" "$set" "$truth" "$one.json" <<'PY'
import json, sys
stem, set_, truth, report = sys.argv[1:]
p = json.load(open(truth))["params"]
i = json.load(open(report))["images"][0]
print(f"| {stem} | {set_} | {p['bottom_skin']:.2f} | {p['cell_mm']:.1f} / {p['depth_mm']:.1f} "
      f"| {i['node_precision']:.3f} | {i['node_recall']:.3f} | {i['node_f1']:.3f} "
      f"| {i['node_rms_px']:.3f} | {i['node_radial_px']:+.3f} | {i['edge_precision']:.3f} "
      f"| {i['edge_recall']:.3f} |")
PY
done
