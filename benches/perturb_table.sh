#!/usr/bin/env bash
# How the `graph` recipe generalises beyond the frames it was developed on: perturbed copies
# of a truth directory (benches/perturb.py: another scale, more noise, another gamma, strong
# JPEG, defocus, a quarter turn), scored with `honeycombd eval` with default parameters.
# Prints a Markdown table: the totals per perturbation and how many frames meet every
# target (node F1 >= 0.995, RMS <= 0.5 px, edge P and R >= 0.99, coverage >= 0.99,
# false-line rate <= 0.01). A measurement, not a test: it always exits 0 when it ran.
#
#   benches/perturb_table.sh [TRUTH_DIR]      (default ../shared/eval/dev)
#
# The virtual environment with opencv-python-headless and numpy is shared with
# benches/compare_opencv.sh (benches/opencv_venv.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
src=${1:-../shared/eval/dev}
work=target/perturb
python=$(benches/opencv_venv.sh)
cargo build --release --quiet
bin=target/release/honeycombd
rm -rf "$work"
"$python" benches/perturb.py "$src" "$work"

echo "| perturbation | node F1 | node RMS px | edge P | edge R | wall coverage | false-line rate | frames meeting all targets | worst frame |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for dir in "$src" "$work"/*/; do
    name=$(basename "$dir")
    [ "$dir" = "$src" ] && name="none"
    "$bin" eval --truth-dir "$dir" --recipe graph --json >"$work/$name.json"
    python3 - "$work/$name.json" "$name" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1]))
def ok(m):
    return (m["node_f1"] >= 0.995 and m["node_rms_px"] <= 0.5 and m["edge_precision"] >= 0.99
            and m["edge_recall"] >= 0.99 and m["wall_coverage"] >= 0.99 and m["false_line_rate"] <= 0.01)
def badness(m):
    return max(0.995 - m["node_f1"], (m["node_rms_px"] - 0.5) / 50, 0.99 - m["edge_recall"],
               0.99 - m["edge_precision"], 0.99 - m["wall_coverage"])
t, images = d["total"], d["images"]
worst = max(images, key=badness)
print(f"| {sys.argv[2]} | {t['node_f1']:.3f} | {t['node_rms_px']:.3f} | {t['edge_precision']:.3f} "
      f"| {t['edge_recall']:.3f} | {t['wall_coverage']:.3f} | {t['false_line_rate']:.3f} "
      f"| {sum(ok(m) for m in images)} of {len(images)} "
      f"| {worst['stem']} (F1 {worst['node_f1']:.3f}, RMS {worst['node_rms_px']:.3f}, R {worst['edge_recall']:.3f}) |")
EOF
done
