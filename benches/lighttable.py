"""Light-table copies of a truth directory: the same lattices drawn as a block on a backlit
panel, the way issue 15 describes the hard case, so the graph recipe can be measured on it
before (and besides) the ray-traced frames of `honeycombd synth`.

What a light table shows, from the physics of the set-up:

* the panel, ~240, with a low-frequency unevenness;
* each foil's top edge: an opaque strip 0.4-0.8 px wide, blurred by the optics' PSF
  (Gaussian, sigma 0.6-1.0 px), so a faint line 10-30 levels below the panel;
* each wall's inner face, seen from a camera above the block: the wall's own plane between
  its top edge and its bottom edge, which perspective puts closer to the principal point by
  the factor Z / (Z + H) (Z the camera's distance to the top face, H the block height). The
  face mirrors the panel, so it is nearly as bright, mottled; its far side is the bottom edge,
  a fainter dark line (the ghost lattice, shrunk toward the centre).

Truth is carried over unchanged: the top-face junctions. Walls leaving the frame (not in the
truth) are drawn along the direction the other two walls of their node imply.

    python benches/lighttable.py SRC_DIR OUT_DIR [SEED]

writes OUT_DIR/STEM.png and STEM.truth.json for every truth in SRC_DIR. Run by
benches/lighttable_table.sh, which scores them with `honeycombd eval`.
"""

import json
import os
import sys

import cv2
import numpy as np


def walls_of(truth):
    """Top-edge segments: the truth edges, plus one wall out of every node that lacks one."""
    nodes = {n["id"]: (n["x"], n["y"], n["degree"]) for n in truth["nodes"]}
    adj = {i: [] for i in nodes}
    segs = []
    for e in truth["edges"]:
        a, b = nodes[e["a"]], nodes[e["b"]]
        segs.append((a[0], a[1], b[0], b[1]))
        adj[e["a"]].append(e["b"])
        adj[e["b"]].append(e["a"])
    lengths = [np.hypot(s[2] - s[0], s[3] - s[1]) for s in segs]
    typical = float(np.median(lengths)) if lengths else 20.0
    for i, (x, y, degree) in nodes.items():
        if len(adj[i]) == 2 and degree == 3:
            u = np.zeros(2)
            for j in adj[i]:
                d = np.array([nodes[j][0] - x, nodes[j][1] - y])
                u += d / np.linalg.norm(d)
            if np.linalg.norm(u) > 1e-6:
                u = -u / np.linalg.norm(u)
                segs.append((x, y, x + 1.5 * typical * u[0], y + 1.5 * typical * u[1]))
    return segs


def coverage(img_shape, segs, width, weight=None):
    """Share of each pixel covered by strips of `width` px along `segs` (by distance)."""
    h, w = img_shape
    out = np.zeros((h, w), np.float32)
    for k, (x1, y1, x2, y2) in enumerate(segs):
        x0, x3 = int(max(0, min(x1, x2) - 3)), int(min(w - 1, max(x1, x2) + 3))
        y0, y3 = int(max(0, min(y1, y2) - 3)), int(min(h - 1, max(y1, y2) + 3))
        if x3 < x0 or y3 < y0:
            continue
        ys, xs = np.mgrid[y0 : y3 + 1, x0 : x3 + 1].astype(np.float32)
        dx, dy = x2 - x1, y2 - y1
        ll = dx * dx + dy * dy
        t = np.clip(((xs - x1) * dx + (ys - y1) * dy) / max(ll, 1e-9), 0, 1)
        d = np.hypot(xs - x1 - t * dx, ys - y1 - t * dy)
        wk = width if np.isscalar(width) else width[k]
        c = np.clip(0.5 * wk + 0.5 - d, 0, 1) if wk >= 1 else np.clip(1 - d, 0, 1) * wk
        c *= 1.0 if weight is None else weight[k]
        out[y0 : y3 + 1, x0 : x3 + 1] = np.maximum(out[y0 : y3 + 1, x0 : x3 + 1], c)
    return out


def faces(img_shape, segs, centre, shrink):
    """1 inside each wall's projected plane (top edge to its bottom edge), else 0."""
    h, w = img_shape
    mask = np.zeros((h, w), np.uint8)
    cx, cy = centre
    for x1, y1, x2, y2 in segs:
        quad = [
            (x1, y1),
            (x2, y2),
            (cx + (x2 - cx) * shrink, cy + (y2 - cy) * shrink),
            (cx + (x1 - cx) * shrink, cy + (y1 - cy) * shrink),
        ]
        pts = np.round(np.array(quad) * 16).astype(np.int32)
        cv2.fillConvexPoly(mask, pts, 1, lineType=cv2.LINE_AA, shift=4)
    return mask.astype(np.float32)


def render(truth, rng):
    h, w = truth["height"], truth["width"]
    segs = walls_of(truth)
    centre = ((w - 1) / 2 + rng.uniform(-20, 20), (h - 1) / 2 + rng.uniform(-20, 20))
    # Band width at the corner 5-11 px: shrink = 1 - band / half diagonal.
    corner = np.hypot(w / 2, h / 2)
    band = rng.uniform(5, 11)
    shrink = 1 - band / corner
    panel = rng.uniform(232, 246)
    low = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 80)
    img = panel + 6 * low / (np.abs(low).max() + 1e-6)
    # Inner faces: the mirrored panel, 85-97 % as bright, mottled at a few pixels.
    face = faces((h, w), segs, centre, shrink)
    mottle = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), 2.5)
    face_level = rng.uniform(0.85, 0.97) + 0.05 * mottle / (np.abs(mottle).std() * 3 + 1e-6)
    img = img * (1 - face) + img * face_level * face
    # Bottom edges: fainter dark lines where the foils meet the panel.
    bottoms = [
        (
            centre[0] + (x1 - centre[0]) * shrink,
            centre[1] + (y1 - centre[1]) * shrink,
            centre[0] + (x2 - centre[0]) * shrink,
            centre[1] + (y2 - centre[1]) * shrink,
        )
        for x1, y1, x2, y2 in segs
    ]
    # Top edges: opaque foils, lit by the room (140-200), so 10-30 levels below the panel
    # once blurred; the bottom edges half as dark.
    top_level = rng.uniform(140, 200)
    img -= 0.5 * (panel - top_level) * coverage((h, w), bottoms, rng.uniform(0.4, 0.8))
    top = coverage((h, w), segs, rng.uniform(0.4, 0.8, len(segs)))
    img = img * (1 - top) + top_level * top
    sigma = rng.uniform(0.6, 1.0)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), sigma)
    img += rng.normal(0, rng.uniform(1.0, 2.5), img.shape)
    out = np.clip(np.round(img), 0, 255).astype(np.uint8)
    params = {
        "light_table": True,
        "principal_point": centre,
        "band_at_corner_px": band,
        "foil_px": [0.4, 0.8],
        "psf_sigma": sigma,
        "panel": panel,
    }
    return out, params


def main():
    src, dst = sys.argv[1], sys.argv[2]
    seed = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    os.makedirs(dst, exist_ok=True)
    for name in sorted(os.listdir(src)):
        if not name.endswith(".truth.json"):
            continue
        stem = name[: -len(".truth.json")]
        with open(os.path.join(src, name)) as f:
            truth = json.load(f)
        rng = np.random.default_rng([seed, sum(stem.encode())])
        img, params = render(truth, rng)
        cv2.imwrite(os.path.join(dst, stem + ".png"), img)
        truth["params"] = {"source": truth.get("preset"), **params}
        truth["preset"] = "light_table"
        with open(os.path.join(dst, stem + ".truth.json"), "w") as f:
            json.dump(truth, f)


if __name__ == "__main__":
    main()
