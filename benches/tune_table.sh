#!/usr/bin/env bash
# Shows that `honeycombd tune` is at least as good as the defaults: for every synth preset it
# tunes the `graph` and the `paper` recipe on unlabelled frames of one set of seeds, then
# scores the defaults and the tuned parameters with `honeycombd eval` on held-out frames of
# other seeds (each seed is another block, camera and lighting). On the dev set it does what
# a user does with a new camera: tunes on the condition's own frames, unlabelled, and scores
# them. Prints a Markdown table per recipe and exits 1 when a tuned `graph` figure is worse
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

score() { # NAME TRUTH_DIR: both recipes, with defaults and with NAME's tuned configs
    local name=$1 dir=$2
    for recipe in graph paper; do
        "$bin" eval --truth-dir "$dir" --recipe $recipe --json >"$work/$name.$recipe.default.json"
        "$bin" eval --truth-dir "$dir" --recipe $recipe --config "$work/$name.$recipe.toml" \
            --json >"$work/$name.$recipe.tuned.json"
    done
}

tune() { # NAME FRAME...
    local name=$1
    shift
    for recipe in graph paper; do
        "$bin" tune --recipe $recipe "$@" --out "$work/$name.$recipe.toml" \
            2>"$work/$name.$recipe.tune.log"
    done
}

presets=$("$bin" synth --help | sed -n 's/.*What kind of frame (\(.*\)).*/\1/p' | tr -d ',')
for p in $presets; do
    "$bin" synth --preset "$p" --seed 900 --count 2 --out "$work/$p/tune" >/dev/null
    "$bin" synth --preset "$p" --seed 500 --count 2 --out "$work/$p/eval" >/dev/null
    tune "$p" "$work/$p/tune"/*.png
    score "$p" "$work/$p/eval"
    echo "preset $p" >>"$work/rows"
done
if [ -d "$dev" ]; then
    # A new camera's case: its own frames, unlabelled, tuned on and then scored.
    for truth in "$dev"/*_1.truth.json; do
        c=$(basename "$truth" _1.truth.json)
        mkdir -p "$work/dev-$c"
        cp "$dev/${c}"_[0-9]*.png "$dev/${c}"_[0-9]*.truth.json "$work/dev-$c/"
        tune "dev-$c" "$work/dev-$c"/*.png
        score "dev-$c" "$work/dev-$c"
        echo "dev $c" >>"$work/rows"
    done
fi

python3 - "$work" <<'PY'
import json, sys, tomllib
work = sys.argv[1]
# Higher is better for all but RMS and the false-line rate; a tuned figure may trail the
# default's by the last printed digit.
graph_keys = [("node_f1", "F1", 1), ("node_rms_px", "RMS", -1), ("edge_precision", "edge P", 1),
              ("edge_recall", "edge R", 1), ("wall_coverage", "cov", 1),
              ("false_line_rate", "false", -1)]
paper_keys = [("wall_coverage", "cov", 1), ("false_line_rate", "false", -1)]
example = tomllib.load(open("config/honeycombd.toml", "rb"))["recipe"]
def total(name):
    return json.load(open(f"{work}/{name}.json"))["total"]
def flat(table, prefix=""):
    for k, v in table.items():
        if isinstance(v, dict):
            yield from flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v
def changes(name, recipe):
    tuned = dict(flat(tomllib.load(open(f"{work}/{name}.{recipe}.toml", "rb"))["recipe"][recipe]))
    defaults = dict(flat(example[recipe]))
    return ", ".join(f"{k} {v}" for k, v in tuned.items() if v != defaults.get(k)) or "(defaults)"
rows = []
for line in open(f"{work}/rows"):
    kind, name = line.split()
    if kind == "preset":
        rows.append((f"preset {name}", name))
    else:
        rows.append((f"dev {name}", f"dev-{name}"))
worse = []
for recipe, keys, strict in [("graph", graph_keys, True), ("paper", paper_keys, False)]:
    print(f"\n`{recipe}` recipe, default / tuned:\n")
    print("| frames | " + " | ".join(h for _, h, _ in keys) + " | tuned parameters that differ |")
    print("| --- |" + " --- |" * (len(keys) + 1))
    for label, name in rows:
        d, t = total(f"{name}.{recipe}.default"), total(f"{name}.{recipe}.tuned")
        cells = []
        for k, _, sign in keys:
            cells.append(f"{d[k]:.3f} / {t[k]:.3f}")
            if strict and sign * (t[k] - d[k]) < -0.0015:
                worse.append(f"{recipe} {label}: {k} {d[k]:.4f} -> {t[k]:.4f}")
        print(f"| {label} | " + " | ".join(cells) + f" | {changes(name, recipe)} |")
for w in worse:
    print(f"tune_table: tuned is worse: {w}", file=sys.stderr)
sys.exit(1 if worse else 0)
PY
