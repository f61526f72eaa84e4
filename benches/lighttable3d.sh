#!/usr/bin/env bash
# The `graph` recipe on the ray-cast 3D frames of issue 15, per configuration: `synth
# --preset P --seed S --count 4` at 1280x960 for the dev seeds 11-14 and the held-out seeds
# 100-103, scored by `honeycombd eval` twice: without a calibration (the recipe estimates
# the bands' vanishing point from each frame) and with each frame's true camera
# (STEM.camera.toml, as a calibration would give it). Prints a Markdown table; a
# measurement, not a test.
#
#   benches/lighttable3d.sh [BIN] [PRESET...]    (default target/release/honeycombd, all 3D presets)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/honeycombd}
shift || true
presets=${*:-3d_above 3d_table 3d_deep 3d_tilt 3d_blur}
work=target/lighttable3d
mkdir -p "$work"
echo "| preset | seeds | calibration | node F1 | node RMS px | mean radial px | edge P | edge R |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- |"
for preset in $presets; do
    for first in 11 100; do
        dir=$work/$preset-$first
        [ -f "$dir/done" ] || { "$bin" synth --preset "$preset" --seed "$first" --count 4 --out "$dir" >/dev/null && touch "$dir/done"; }
        "$bin" eval --truth-dir "$dir" --recipe graph --json >"$dir.none.json"
        reports=()
        for toml in "$dir"/*.camera.toml; do
            stem=$(basename "$toml" .camera.toml)
            one=$dir/one/$stem
            mkdir -p "$one"
            ln -sf "$(realpath "$dir/$stem.png")" "$one/$stem.png"
            ln -sf "$(realpath "$dir/$stem.truth.json")" "$one/$stem.truth.json"
            "$bin" eval --truth-dir "$one" --recipe graph --config "$toml" --json >"$one.json"
            reports+=("$one.json")
        done
        python3 - "$preset" "$first" "$dir.none.json" "${reports[@]}" <<'PY'
import json, sys
preset, first, none, calibrated = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4:]
def row(label, images):
    c = lambda k: sum(i["counts"][k] for i in images)
    matched, truth, det_false = c("nodes_matched"), c("nodes_truth"), c("nodes_false")
    p = matched / max(1, matched + det_false)
    r = matched / max(1, truth)
    f1 = 2 * p * r / max(1e-12, p + r)
    n = [i["counts"]["nodes_matched"] for i in images]
    rms = (sum(k * i["node_rms_px"] ** 2 for k, i in zip(n, images) if k) / max(1, sum(n))) ** 0.5
    radial = sum(k * i["node_radial_px"] for k, i in zip(n, images) if k) / max(1, sum(n))
    # As eval counts them: detected edges at the border are counted neither way.
    ec, et = c("edges_correct"), c("edges_truth")
    ed = c("edges_detected") - c("edges_border_ignored")
    print(f"| {preset} | {first}-{first + 3} | {label} | {f1:.3f} | {rms:.3f} | {radial:+.3f} "
          f"| {ec / max(1, ed):.3f} | {ec / max(1, et):.3f} |")
row("none", json.load(open(none))["images"])
row("true camera", [json.load(open(f))["images"][0] for f in calibrated])
PY
    done
done
