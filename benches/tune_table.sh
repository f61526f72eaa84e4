#!/usr/bin/env bash
# Shows that `honeycombd tune` is at least as good as the defaults: for every synth preset it
# tunes the `graph` recipe on unlabelled frames of one set of seeds, then scores the defaults
# and the tuned parameters with `honeycombd eval` on held-out frames of other seeds (each seed
# is another block, camera and lighting). On the dev set it does what a user does with a new
# camera: tunes on the condition's own frames, unlabelled, and scores them.
# Prints one Markdown table row per preset/condition and exits 1 when a tuned figure is worse
# than the default's beyond rounding.
#
#   benches/tune_table.sh [DEV_DIR]
#
# DEV_DIR holds STEM.png with STEM.truth.json (default ../shared/eval/dev; skipped if absent).
set -euo pipefail
cd "$(dirname "$0")/.."
dev=${1:-../shared/eval/dev}
work=target/tune-table
cargo build --release --quiet
bin=target/release/honeycombd
rm -rf "$work"
mkdir -p "$work"

score() { # NAME TRUTH_DIR [CONFIG]
    local name=$1 dir=$2
    if [ $# -ge 3 ]; then
        "$bin" eval --truth-dir "$dir" --recipe graph --config "$3" --json >"$work/$name.json"
    else
        "$bin" eval --truth-dir "$dir" --recipe graph --json >"$work/$name.json"
    fi
}

presets=$("$bin" synth --help | sed -n 's/.*What kind of frame (\(.*\)).*/\1/p' | tr -d ',')
for p in $presets; do
    "$bin" synth --preset "$p" --seed 900 --count 2 --out "$work/$p/tune" >/dev/null
    "$bin" synth --preset "$p" --seed 500 --count 2 --out "$work/$p/eval" >/dev/null
    "$bin" tune "$work/$p/tune"/*.png --out "$work/$p.toml" 2>"$work/$p.tune.log"
    score "$p.default" "$work/$p/eval"
    score "$p.tuned" "$work/$p/eval" "$work/$p.toml"
    echo "preset $p" >>"$work/rows"
done
if [ -d "$dev" ]; then
    # A new camera's case: its own frames, unlabelled, tuned on and then scored.
    for truth in "$dev"/*_1.truth.json; do
        c=$(basename "$truth" _1.truth.json)
        mkdir -p "$work/dev-$c"
        cp "$dev/${c}"_[0-9]*.png "$dev/${c}"_[0-9]*.truth.json "$work/dev-$c/"
        "$bin" tune "$work/dev-$c"/*.png --out "$work/dev-$c.toml" 2>"$work/dev-$c.tune.log"
        score "dev-$c.default" "$work/dev-$c"
        score "dev-$c.tuned" "$work/dev-$c" "$work/dev-$c.toml"
        echo "dev $c" >>"$work/rows"
    done
fi

python3 - "$work" <<'PY'
import json, sys, tomllib
work = sys.argv[1]
# Higher is better for all but RMS and the false-line rate; a tuned figure may trail the
# default's by the last printed digit.
keys = [("node_f1", "F1", 1), ("node_rms_px", "RMS", -1), ("edge_precision", "edge P", 1),
        ("edge_recall", "edge R", 1), ("wall_coverage", "cov", 1), ("false_line_rate", "false", -1)]
defaults = tomllib.load(open("config/honeycombd.toml", "rb"))["recipe"]["graph"]
def total(name):
    return json.load(open(f"{work}/{name}.json"))["total"]
def changes(toml):
    g = tomllib.load(open(f"{work}/{toml}.toml", "rb"))["recipe"]["graph"]
    return ", ".join(f"{k} {g[k]}" for k in g if g[k] != defaults.get(k)) or "(defaults)"
rows = []
for line in open(f"{work}/rows"):
    kind, name = line.split()
    if kind == "preset":
        rows.append((f"preset {name} (tuned on seeds 900-901, scored on 500-501)", name))
    else:
        rows.append((f"dev {name} (tuned on its own 2 frames)", f"dev-{name}"))
print("| frames | " + " | ".join(f"{h} default / tuned" for _, h, _ in keys) + " | tuned parameters that differ |")
print("| --- |" + " --- |" * (len(keys) + 1))
worse = []
for label, name in rows:
    d, t = total(f"{name}.default"), total(f"{name}.tuned")
    cells = []
    for k, _, sign in keys:
        cells.append(f"{d[k]:.3f} / {t[k]:.3f}")
        if sign * (t[k] - d[k]) < -0.0015:
            worse.append(f"{label}: {k} {d[k]:.4f} -> {t[k]:.4f}")
    print(f"| {label} | " + " | ".join(cells) + f" | {changes(name)} |")
for w in worse:
    print(f"tune_table: tuned is worse: {w}", file=sys.stderr)
sys.exit(1 if worse else 0)
PY
