#!/usr/bin/env bash
# Runs the `paper` recipe in honeycombd and in OpenCV (benches/opencv_reference.py) on the same
# frames, one thread each, and prints the time ratio honeycombd / OpenCV per stage and in
# total, plus both programs' segment counts and wall coverage, scored by the same
# `honeycombd eval` code, and compares every stage image before the Hough transform pixel
# for pixel, and the segments one by one. Fails when the outputs are not comparable: a
# stage image differs, the total segment count differs by more than 5 % or the total wall
# coverage by more than 3 points; and when the segments are not identical (honeycombd's
# Hough transform visits the pixels with OpenCV's generator and seed and votes with its
# float arithmetic, so it must return the very same segments in the same order).
#
#   benches/compare_opencv.sh [TRUTH_DIR] [RUNS]
#
# TRUTH_DIR holds STEM.png with STEM.truth.json (default ../shared/eval/dev). The virtual
# environment with opencv-python-headless and numpy is made once in target/opencv-venv.
set -euo pipefail
cd "$(dirname "$0")/.."
truth_dir=${1:-../shared/eval/dev}
runs=${2:-10}
work=target/opencv-compare
python=$(benches/opencv_venv.sh)
cargo build --release --quiet
bin=target/release/honeycombd

rm -rf "$work"
mkdir -p "$work/opencv" "$work/opencv_stages" "$work/honeycombd_stages"
frames=()
for truth in "$truth_dir"/*.truth.json; do
    [ -e "$truth" ] || { echo "compare_opencv: $truth_dir: no STEM.truth.json files" >&2; exit 2; }
    frames+=("${truth%.truth.json}.png")
done

"$python" benches/opencv_reference.py --runs "$runs" --out "$work/opencv" \
    --stages "$work/opencv_stages" "${frames[@]}" >"$work/opencv_timing.jsonl"
"$bin" detect --recipe paper --stages "$work/honeycombd_stages" --json "$work/honeycombd.json" \
    "${frames[@]}"
"$bin" bench --recipe paper --runs "$runs" --pipeline-frames 0 --json "${frames[@]}" >"$work/honeycombd_timing.jsonl"
"$bin" eval --truth-dir "$truth_dir" --detections "$work/opencv" --json >"$work/opencv_eval.json"
"$bin" eval --truth-dir "$truth_dir" --recipe paper --json >"$work/honeycombd_eval.json"

"$python" - "$work" <<'EOF'
import glob, json, os, sys, statistics
import cv2

work = sys.argv[1]
def lines(name):
    with open(os.path.join(work, name)) as f:
        return [json.loads(l) for l in f if l.strip()]
ours = {t["frame"]: t for t in lines("honeycombd_timing.jsonl") if "stages_ms" in t}
theirs = {t["frame"]: t for t in lines("opencv_timing.jsonl")}
ours_eval = json.load(open(os.path.join(work, "honeycombd_eval.json")))
theirs_eval = json.load(open(os.path.join(work, "opencv_eval.json")))
ours_cov = {i["stem"]: i for i in ours_eval["images"]}
theirs_cov = {i["stem"]: i for i in theirs_eval["images"]}

def fmt(v):
    return "-" if v is None else f"{v:.3f}"

stages = [s for s in next(iter(theirs.values()))["stages_ms"]]
print("median ms per frame, honeycombd / OpenCV (ratio < 1: honeycombd faster)")
print(f"{'frame':<24}" + "".join(f"{s:>20}" for s in stages))
ratios = {s: [] for s in stages}
for frame, t in theirs.items():
    o = ours[frame]
    row = f"{os.path.basename(frame):<24}"
    for s in stages:
        if s in o["stages_ms"]:
            a, b = o["stages_ms"][s]["median"], t["stages_ms"][s]["median"]
            ratios[s].append(a / b)
            row += f"{a:>8.2f}/{b:<7.2f}{a / b:>5.2f}"
        else:
            row += f"{'n/a':>20}"
    print(row)
print(f"{'geometric mean ratio':<24}" + "".join(
    f"{statistics.geometric_mean(r):>20.3f}" if r else f"{'n/a':>20}" for r in ratios.values()))

print()
print(f"{'frame':<24}{'segments ours':>14}{'segments cv':>12}{'coverage ours':>15}{'coverage cv':>12}")
problems = []
for frame, t in theirs.items():
    stem = os.path.splitext(os.path.basename(frame))[0]
    o = ours[frame]
    co, ct = ours_cov[stem]["wall_coverage"], theirs_cov[stem]["wall_coverage"]
    print(f"{stem:<24}{o['segments']:>14}{t['segments']:>12}{fmt(co):>15}{fmt(ct):>12}")
co, ct = ours_eval["total"]["wall_coverage"], theirs_eval["total"]["wall_coverage"]
so = sum(o["segments"] for o in ours.values())
st = sum(t["segments"] for t in theirs.values())
print(f"{'total':<24}{so:>14}{st:>12}{fmt(co):>15}{fmt(ct):>12}")
if abs(so - st) > 0.05 * st:
    problems.append(f"total segment counts differ by more than 5% ({so} vs {st})")

ours_segments = json.load(open(os.path.join(work, "honeycombd.json")))
if isinstance(ours_segments, dict):
    ours_segments = [ours_segments]
def as_tuples(detection):
    return [tuple(int(s[k]) for k in ("x1", "y1", "x2", "y2")) for s in detection["segments"]]
identical = 0
for frame, detection in zip(theirs, ours_segments):
    stem = os.path.splitext(os.path.basename(frame))[0]
    with open(os.path.join(work, "opencv", stem + ".json")) as f:
        if as_tuples(json.load(f)) == as_tuples(detection):
            identical += 1
        else:
            problems.append(f"{stem}: segments differ from OpenCV's")
print(f"frames whose segments are identical to OpenCV's, in order: {identical} of {len(theirs)}")

compared = differing = 0
for theirs_png in sorted(glob.glob(os.path.join(work, "opencv_stages", "*.png"))):
    stem_stage = os.path.basename(theirs_png)[:-4]
    for stem in ours_cov:
        if stem_stage.startswith(stem + "_"):
            stage = stem_stage[len(stem) + 1:]
            ours_png = os.path.join(work, "honeycombd_stages", f"{stem}.{stage}.png")
            a, b = cv2.imread(ours_png, cv2.IMREAD_GRAYSCALE), cv2.imread(theirs_png, cv2.IMREAD_GRAYSCALE)
            compared += 1
            if a is None or a.shape != b.shape or (a != b).any():
                differing += 1
                n = "missing" if a is None else int((a != b).sum()) if a.shape == b.shape else "size"
                problems.append(f"{stem} stage {stage}: images differ ({n} pixels)")
print(f"stage images before the Hough transform: {compared} compared, {differing} differ")
print(f"false-line rate: honeycombd {fmt(ours_eval['total']['false_line_rate'])}, "
      f"OpenCV {fmt(theirs_eval['total']['false_line_rate'])}")
if co is None or ct is None or abs(co - ct) > 0.03:
    problems.append("total wall coverage differs by more than 3 points")
for p in problems:
    print("NOT COMPARABLE:", p)
sys.exit(1 if problems else 0)
EOF
