#!/usr/bin/env python3
"""The published `paper` recipe in OpenCV: the reference honeycombd is compared against.

grayscale -> static threshold -> three branches {skeleton; dilate 5x5 -> erode 3x3 ->
skeleton; dilate 5x5 -> erode 3x3 twice -> skeleton} -> bitwise OR -> HoughLinesP, on one
thread, with the same parameters as honeycombd's `[recipe.paper]` defaults (src/recipe/mod.rs;
tests/eval.rs checks that the values below still match them). Stage names are those of
honeycombd's trace, so the comparison pairs stage with stage.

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

# Mirrors `PaperParams::default()` in src/recipe/mod.rs and `HoughParams::default()` in
# src/recipe/vision/hough.rs.
LEVEL = 110
# "bright": walls brighter than LEVEL are foreground (THRESH_BINARY); else THRESH_BINARY_INV.
POLARITY = "bright"
HOUGH_RHO = 1.0
HOUGH_THETA_DEG = 1.0
HOUGH_THRESHOLD = 12
HOUGH_MIN_LINE_LENGTH = 4
HOUGH_MAX_LINE_GAP = 6


def skeleton(binary):
    """The morphological skeleton exactly as published: open, subtract from the current image,
    OR the difference into the skeleton, erode; until the image is empty. Like honeycombd it
    also stops when an erosion changes nothing (foreground on every border never empties
    under OpenCV's border rule); every further difference would be empty."""
    element = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    skel = np.zeros_like(binary)
    img = binary.copy()
    while cv2.countNonZero(img) > 0:
        opened = cv2.morphologyEx(img, cv2.MORPH_OPEN, element)
        skel = cv2.bitwise_or(skel, cv2.subtract(img, opened))
        eroded = cv2.erode(img, element)
        if np.array_equal(eroded, img):
            break
        img = eroded
    return skel


def detect(gray, timings, images=None):
    """Runs the recipe on a grey frame; appends (stage, ms) to `timings`, stages named as
    honeycombd's trace names them; returns the segments. With `images`, a dict, also keeps
    each stage's image under its stage name."""
    dilate_kernel = np.ones((5, 5), np.uint8)
    erode_kernel = np.ones((3, 3), np.uint8)

    def timed(stage, func):
        start = time.perf_counter()
        out = func()
        timings.append((stage, (time.perf_counter() - start) * 1e3))
        if images is not None and isinstance(out, np.ndarray) and out.dtype == np.uint8:
            images[stage] = out
        return out

    total_start = time.perf_counter()
    polarity = cv2.THRESH_BINARY if POLARITY == "bright" else cv2.THRESH_BINARY_INV
    binary = timed("01_threshold", lambda: cv2.threshold(gray, LEVEL, 255, polarity)[1])
    branch_1 = timed("02_b1_01_skeleton", lambda: skeleton(binary))
    dilated_2 = timed("02_b2_01_dilate", lambda: cv2.dilate(binary, dilate_kernel))
    eroded_2 = timed("02_b2_02_erode", lambda: cv2.erode(dilated_2, erode_kernel))
    branch_2 = timed("02_b2_03_skeleton", lambda: skeleton(eroded_2))
    dilated_3 = timed("02_b3_01_dilate", lambda: cv2.dilate(binary, dilate_kernel))
    eroded_3 = timed(
        "02_b3_02_erode", lambda: cv2.erode(dilated_3, erode_kernel, iterations=2)
    )
    branch_3 = timed("02_b3_03_skeleton", lambda: skeleton(eroded_3))
    union = timed(
        "02_union",
        lambda: cv2.bitwise_or(cv2.bitwise_or(branch_1, branch_2), branch_3),
    )
    lines = timed(
        "03_hough",
        lambda: cv2.HoughLinesP(
            union,
            HOUGH_RHO,
            math.radians(HOUGH_THETA_DEG),
            HOUGH_THRESHOLD,
            minLineLength=HOUGH_MIN_LINE_LENGTH,
            maxLineGap=HOUGH_MAX_LINE_GAP,
        ),
    )
    timings.append(("total", (time.perf_counter() - total_start) * 1e3))
    if lines is None:
        return []
    return [tuple(int(v) for v in line) for line in lines.reshape(-1, 4)]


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
    parser.add_argument("--stages", help="directory for STEM_STAGE.png stage images")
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
        if args.stages:
            os.makedirs(args.stages, exist_ok=True)
            images = {}
            detect(gray, [], images)
            for stage, img in images.items():
                cv2.imwrite(os.path.join(args.stages, f"{stem}_{stage}.png"), img)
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
