"""OpenCV's calibration on the views of a `honeycombd synth --scene` scene, beside ours.

    python benches/calib_opencv.py SCENE_DIR...

Each SCENE_DIR holds what `honeycombd synth --scene` wrote (views/, table.png, truth.json)
and calibration.toml, the section `honeycombd calibrate` wrote from the same views. OpenCV:
findChessboardCorners + cornerSubPix (11x11 window) on the table view and every board view, calibrateCamera (k1, k2,
p1, p2, k3) on the views it found, solvePnP on the table view. Both calibrations are then
judged the same way against the scene's true camera: reprojection RMS on their own views,
each parameter's error, and the top-face nodes' true pixels mapped to the table board's
millimetres at the block's height against the true millimetres (the calibration's own
error, detection left out). One JSON line per scene on stdout.
"""

import glob
import json
import os
import sys
import tomllib

import cv2
import numpy as np


def camera_matrix(c):
    return np.array([[c["fx"], 0, c["cx"]], [0, c["fy"], c["cy"]], [0, 0, 1]], float)


def distortion(c):
    return np.array([c.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")], float)


def undistort(pixels, k, dist):
    """Normalized coordinates of distorted pixels, by Newton's method (numerical Jacobian),
    exact for both calibrations alike: cv2.undistortPoints stops after 5 fixed-point steps."""
    k1, k2, p1, p2, k3 = dist
    target = np.column_stack([(pixels[:, 0] - k[0, 2]) / k[0, 0], (pixels[:, 1] - k[1, 2]) / k[1, 1]])

    def distort(p):
        x, y = p[:, 0], p[:, 1]
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        return np.column_stack([
            x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y,
        ])

    p = target.copy()
    h = 1e-7
    for _ in range(30):
        f = distort(p) - target
        jx = (distort(p + [h, 0]) - distort(p - [h, 0])) / (2 * h)
        jy = (distort(p + [0, h]) - distort(p - [0, h])) / (2 * h)
        det = jx[:, 0] * jy[:, 1] - jy[:, 0] * jx[:, 1]
        p = p - np.column_stack([
            (jy[:, 1] * f[:, 0] - jy[:, 0] * f[:, 1]) / det,
            (jx[:, 0] * f[:, 1] - jx[:, 1] * f[:, 0]) / det,
        ])
    return p


def to_mm(pixels, k, dist, rvec, tvec, height_mm):
    """Pixels -> table board mm on the plane `height_mm` above the table (board z points
    into the table, away from the camera, so the top face is at z = -height)."""
    rays = undistort(np.asarray(pixels, float), k, dist)
    r, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec, float).reshape(3)
    centre = -r.T @ t
    d = (r.T @ np.column_stack([rays, np.ones(len(rays))]).T).T
    s = (-height_mm - centre[2]) / d[:, 2]
    return centre[:2] + s[:, None] * d[:, :2]


def node_error(nodes, k, dist, rvec, tvec, height_mm):
    px = [[n["x_px"], n["y_px"]] for n in nodes]
    truth = np.array([[n["x_mm"], n["y_mm"]] for n in nodes])
    e = np.linalg.norm(to_mm(px, k, dist, rvec, tvec, height_mm) - truth, axis=1)
    return float(np.sqrt(np.mean(e * e))), float(e.max())


def opencv_calibration(scene_dir, cols, rows, square):
    objp = np.zeros((cols * rows, 3), np.float32)
    objp[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    found = []
    # The same frames honeycombd calibrate is given: the table view and the board views.
    views = [os.path.join(scene_dir, "table.png")]
    views += sorted(glob.glob(os.path.join(scene_dir, "views", "*.png")))
    size = None

    def corners_of(path):
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(
            gray, (cols, rows), cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if not ok:
            return gray, None
        return gray, cv2.cornerSubPix(gray, c, (11, 11), (-1, -1), criteria).reshape(-1, 1, 2)

    for path in views:
        gray, c = corners_of(path)
        size = gray.shape[::-1]
        if c is not None:
            found.append((path, c))
    rms, k, dist, _, _ = cv2.calibrateCamera(
        [objp] * len(found), [c for _, c in found], size, None, None
    )
    _, table = corners_of(os.path.join(scene_dir, "table.png"))
    # The board's x axis along the image's +x, as honeycombd labels the table view.
    if table is not None and table[-1, 0, 0] < table[0, 0, 0]:
        table = table[::-1].copy()
    ok, rvec, tvec = cv2.solvePnP(objp, table, k, dist)
    return {
        "views_found": len(found),
        "views": len(views),
        "reprojection_rms_px": float(rms),
        "camera": {
            "fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2],
            **dict(zip(("k1", "k2", "p1", "p2", "k3"), dist.ravel().tolist())),
        },
        "rvec": rvec.ravel().tolist(),
        "tvec": tvec.ravel().tolist(),
    }


def main():
    for scene_dir in sys.argv[1:]:
        with open(os.path.join(scene_dir, "truth.json")) as f:
            truth = json.load(f)
        scene = truth["scene"]
        cols, rows = (int(v) for v in scene["board"].split(":")[1].split("x"))
        square = float(scene["board"].split(":")[2])
        h = scene["block_height_mm"]
        true_cam = scene["camera"]
        theirs = opencv_calibration(scene_dir, cols, rows, square)
        with open(os.path.join(scene_dir, "calibration.toml"), "rb") as f:
            ours_section = tomllib.load(f)["calibration"]
        ours_rms = ours_section.get("reprojection_rms_px")
        if ours_rms is None:  # written as a comment before it became a key
            rms_line = open(os.path.join(scene_dir, "calibration.toml")).readline()
            ours_rms = float(rms_line.split("reprojection RMS ")[1].split(" ")[0])
        ours = {
            "reprojection_rms_px": ours_rms,
            "camera": ours_section["camera"],
            "rvec": ours_section["table"]["rvec"],
            "tvec": ours_section["table"]["tvec"],
        }
        out = {"scene": scene_dir, "seed": scene["seed"], "views": theirs["views"]}
        for name, c in (("ours", ours), ("opencv", theirs)):
            cam = c["camera"]
            k, dist = camera_matrix(cam), distortion(cam)
            rms, worst = node_error(truth["nodes"], k, dist, c["rvec"], c["tvec"], h)
            out[name] = {
                "reprojection_rms_px": c["reprojection_rms_px"],
                "param_error": {
                    p: cam.get(p, 0.0) - true_cam.get(p, 0.0)
                    for p in ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")
                },
                "node_rms_mm": rms,
                "node_worst_mm": worst,
            }
        out["opencv"]["views_found"] = theirs["views_found"]
        print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
