#!/usr/bin/env bash
# The `graph` recipe on light-table copies of a truth directory (benches/lighttable.py: the
# same lattices as a block on a backlit panel, foils 0.4-0.8 px, 10-30 levels below the panel
# once blurred, bands of inner face toward the borders, the bottom-edge lattice), one set per
# seed, scored with `honeycombd eval` with default parameters. Prints a Markdown table: the
# totals per seed and how many frames meet the targets of issue 15 (node F1 >= 0.995, RMS
# <= 0.3 px, |mean radial offset| <= 0.1 px, edge P and R >= 0.99). A measurement, not a
# test: it always exits 0 when it ran.
#
#   benches/lighttable_table.sh [TRUTH_DIR] [SEED...]      (default ../shared/eval/dev 1 2 3)
#
# Seed 1 was used while developing; the others are held out.
set -euo pipefail
cd "$(dirname "$0")/.."
src=${1:-../shared/eval/dev}
shift || true
seeds=${*:-1 2 3}
work=target/lighttable
python=$(benches/opencv_venv.sh)
cargo build --release --quiet
bin=target/release/honeycombd
rm -rf "$work"
echo "| seed | node F1 | node RMS px | mean radial px | edge P | edge R | frames meeting all targets | worst frame |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- |"
for seed in $seeds; do
    "$python" benches/lighttable.py "$src" "$work/$seed" "$seed"
    "$bin" eval --truth-dir "$work/$seed" --recipe graph --json >"$work/$seed.json"
    python3 - "$work/$seed.json" "$seed" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1]))
def ok(m):
    return (m["node_f1"] >= 0.995 and m["node_rms_px"] <= 0.3 and abs(m["node_radial_px"]) <= 0.1
            and m["edge_precision"] >= 0.99 and m["edge_recall"] >= 0.99)
def badness(m):
    return max(0.995 - m["node_f1"], (m["node_rms_px"] - 0.3) / 50, 0.99 - m["edge_recall"],
               0.99 - m["edge_precision"])
t, images = d["total"], d["images"]
worst = max(images, key=badness)
print(f"| {sys.argv[2]} | {t['node_f1']:.3f} | {t['node_rms_px']:.3f} | {t['node_radial_px']:.3f} "
      f"| {t['edge_precision']:.3f} | {t['edge_recall']:.3f} "
      f"| {sum(ok(m) for m in images)} of {len(images)} "
      f"| {worst['stem']} (F1 {worst['node_f1']:.3f}, RMS {worst['node_rms_px']:.3f}, R {worst['edge_recall']:.3f}) |")
EOF
done
