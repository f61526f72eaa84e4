"""Perturbed copies of a truth directory, for measuring how a recipe generalises.

Each perturbation is a camera or lighting change the frames were not made with: another
scale (so other cell and wall sizes in pixels), more sensor noise, another gamma, stronger
JPEG compression, defocus, a quarter turn. The images are changed with OpenCV and the truth
is carried along exactly (pixel centres at integer coordinates, so scaling by s maps x to
(x + 0.5) * s - 0.5); nodes that end up closer than 2 px to the border are dropped with
their walls, as the truth format asks.

    python benches/perturb.py SRC_DIR OUT_DIR

writes OUT_DIR/NAME/STEM.png and STEM.truth.json for every perturbation NAME. Run by
benches/perturb_table.sh, which scores them with `honeycombd eval`.
"""

import json
import os
import sys

import cv2
import numpy as np


def scaled(s):
    def image(img):
        h, w = img.shape
        size = (round(w * s), round(h * s))
        return cv2.resize(img, size, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_CUBIC)

    def point(x, y, w, h):
        sx, sy = round(w * s) / w, round(h * s) / h
        return (x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5

    return image, point


def same_geometry(change):
    return change, lambda x, y, w, h: (x, y)


def noise(sigma):
    def change(img):
        rng = np.random.default_rng(7)
        return np.clip(img + rng.normal(0, sigma, img.shape), 0, 255).astype(np.uint8)

    return change


def gamma(g):
    table = np.array([255 * (i / 255) ** g for i in range(256)]).round().astype(np.uint8)
    return lambda img: cv2.LUT(img, table)


def jpeg(quality):
    def change(img):
        ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        assert ok
        return cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)

    return change


def blur(sigma):
    return lambda img: cv2.GaussianBlur(img, (0, 0), sigma)


def quarter_turn():
    # Clockwise: the pixel at (x, y) goes to (h - 1 - y, x).
    return (
        lambda img: cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE),
        lambda x, y, w, h: (h - 1 - y, x),
    )


PERTURBATIONS = {
    "scale_0.6": scaled(0.6),
    "scale_0.75": scaled(0.75),
    "scale_1.3": scaled(1.3),
    "scale_1.6": scaled(1.6),
    "noise_8": same_geometry(noise(8.0)),
    "gamma_0.5": same_geometry(gamma(0.5)),
    "gamma_2.0": same_geometry(gamma(2.0)),
    "jpeg_40": same_geometry(jpeg(40)),
    "blur_1.5": same_geometry(blur(1.5)),
    "turn_90": quarter_turn(),
}


def main(src, out):
    stems = sorted(f[: -len(".truth.json")] for f in os.listdir(src) if f.endswith(".truth.json"))
    for name, (change_image, change_point) in PERTURBATIONS.items():
        os.makedirs(os.path.join(out, name), exist_ok=True)
        for stem in stems:
            img = cv2.imread(os.path.join(src, stem + ".png"), cv2.IMREAD_GRAYSCALE)
            with open(os.path.join(src, stem + ".truth.json")) as f:
                truth = json.load(f)
            h, w = img.shape
            changed = change_image(img)
            nh, nw = changed.shape
            nodes = []
            for n in truth["nodes"]:
                x, y = change_point(n["x"], n["y"], w, h)
                if 2 <= x <= nw - 3 and 2 <= y <= nh - 3:
                    nodes.append({**n, "x": round(x, 4), "y": round(y, 4)})
            kept = {n["id"] for n in nodes}
            truth["nodes"] = nodes
            truth["edges"] = [e for e in truth["edges"] if e["a"] in kept and e["b"] in kept]
            truth["width"], truth["height"] = nw, nh
            if name.startswith("scale_"):
                s = float(name.split("_")[1])
                truth["cell_size_px"] *= s
                truth["wall_px"] *= s
            cv2.imwrite(os.path.join(out, name, stem + ".png"), changed)
            with open(os.path.join(out, name, stem + ".truth.json"), "w") as f:
                json.dump(truth, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
