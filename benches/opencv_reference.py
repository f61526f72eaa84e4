#!/usr/bin/env python3
"""The published `paper` recipe in OpenCV: the reference honeycombd is compared against.

grayscale -> static threshold -> three branches {skeleton; dilate 5x5 -> erode 3x3 ->
skeleton; dilate 5x5 -> erode 3x3 twice -> skeleton} -> bitwise OR -> HoughLinesP, on one
thread, with the same parameters as honeycombd's `[recipe.paper]` defaults (src/recipe.rs;
tests/eval.rs checks that the values below still match them).

For each frame it prints per-stage times (median and p95 over --runs runs, excluding reading
the file) as one JSON object per line, and with --out DIR writes DIR/STEM.json in
honeycombd's detection schema so `honeycombd eval --detections DIR` scores it with the same
code as honeycombd's own output. Run it through benches/compare_opencv.sh, which makes the
virtual environment.
"""

import argparse
import json
import math
import os
import statistics
import sys
import time

import cv2
import numpy as np

# Mirrors `PaperParams::default()` in src/recipe.rs.
THRESHOLD = 128
# Walls are brighter than the cell interiors: pixels above THRESHOLD become foreground.
WALLS_BRIGHT = True
HOUGH_RHO_PX = 1.0
HOUGH_THETA_DEG = 1.0
HOUGH_VOTES = 30
HOUGH_MIN_LENGTH_PX = 10.0
HOUGH_MAX_GAP_PX = 3.0
# The classic skeleton loop's structuring element.
SKELETON_KERNEL = cv2.MORPH_CROSS


def skeleton(binary):
    """The morphological skeleton exactly as published: open, subtract from the current image,
    OR the difference into the skeleton, erode; until the image is empty."""
    element = cv2.getStructuringElement(SKELETON_KERNEL, (3, 3))
    skel = np.zeros_like(binary)
    img = binary.copy()
    while cv2.countNonZero(img) > 0:
        opened = cv2.morphologyEx(img, cv2.MORPH_OPEN, element)
        skel = cv2.bitwise_or(skel, cv2.subtract(img, opened))
        img = cv2.erode(img, element)
    return skel


def detect(gray, timings):
    """Runs the recipe on a grey frame; appends (stage, ms) to `timings`; returns segments."""
    dilate_kernel = np.ones((5, 5), np.uint8)
    erode_kernel = np.ones((3, 3), np.uint8)

    def timed(stage, func, *args):
        start = time.perf_counter()
        out = func(*args)
        timings.append((stage, (time.perf_counter() - start) * 1e3))
        return out

    total_start = time.perf_counter()
    polarity = cv2.THRESH_BINARY if WALLS_BRIGHT else cv2.THRESH_BINARY_INV
    binary = timed("threshold", lambda: cv2.threshold(gray, THRESHOLD, 255, polarity)[1])
    skeleton_1 = timed("skeleton_1", skeleton, binary)
    closed_1 = timed(
        "morph_2", lambda: cv2.erode(cv2.dilate(binary, dilate_kernel), erode_kernel)
    )
    skeleton_2 = timed("skeleton_2", skeleton, closed_1)
    closed_2 = timed(
        "morph_3",
        lambda: cv2.erode(cv2.dilate(binary, dilate_kernel), erode_kernel, iterations=2),
    )
    skeleton_3 = timed("skeleton_3", skeleton, closed_2)
    union = timed(
        "union",
        lambda: cv2.bitwise_or(cv2.bitwise_or(skeleton_1, skeleton_2), skeleton_3),
    )
    lines = timed(
        "hough",
        lambda: cv2.HoughLinesP(
            union,
            HOUGH_RHO_PX,
            math.radians(HOUGH_THETA_DEG),
            HOUGH_VOTES,
            minLineLength=HOUGH_MIN_LENGTH_PX,
            maxLineGap=HOUGH_MAX_GAP_PX,
        ),
    )
    timings.append(("total", (time.perf_counter() - total_start) * 1e3))
    return [] if lines is None else [tuple(int(v) for v in l[0]) for l in lines]


def percentile(values, share):
    """Nearest-rank percentile, as honeycombd bench computes it."""
    ordered = sorted(values)
    rank = max(1, math.ceil(share * len(ordered)))
    return ordered[rank - 1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("frames", nargs="+", help="PNG/JPEG/PGM frames")
    parser.add_argument("--runs", type=int, default=20, help="timed runs per frame")
    parser.add_argument("--out", help="directory for STEM.json detection files")
    args = parser.parse_args()
    if args.runs < 1:
        sys.exit("opencv_reference: --runs must be at least 1")
    cv2.setNumThreads(1)
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    for path in args.frames:
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if gray is None or gray.size == 0:
            sys.exit(f"opencv_reference: {path}: cannot read image")
        per_stage = {}
        segments = []
        for _ in range(args.runs):
            timings = []
            segments = detect(gray, timings)
            for stage, ms in timings:
                per_stage.setdefault(stage, []).append(ms)
        stem = os.path.splitext(os.path.basename(path))[0]
        if args.out:
            detection = {
                "width": int(gray.shape[1]),
                "height": int(gray.shape[0]),
                "nodes": [],
                "edges": [],
                "segments": [
                    {"x1": x1, "y1": y1, "x2": x2, "y2": y2} for x1, y1, x2, y2 in segments
                ],
            }
            with open(os.path.join(args.out, stem + ".json"), "w") as f:
                json.dump(detection, f)
        print(
            json.dumps(
                {
                    "frame": path,
                    "width": int(gray.shape[1]),
                    "height": int(gray.shape[0]),
                    "runs": args.runs,
                    "segments": len(segments),
                    "stages_ms": {
                        stage: {
                            "median": statistics.median(ms),
                            "p95": percentile(ms, 0.95),
                        }
                        for stage, ms in per_stage.items()
                    },
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main()
