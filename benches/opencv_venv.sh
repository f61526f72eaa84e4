#!/usr/bin/env bash
# Prints the Python of the virtual environment that the OpenCV benches use
# (target/opencv-venv, with opencv-python-headless and numpy), making it on first use.
# Run from the repository root: python=$(benches/opencv_venv.sh)
set -euo pipefail
venv=target/opencv-venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c 'import cv2, numpy' 2>/dev/null; then
    python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet opencv-python-headless numpy >&2
fi
echo "$venv/bin/python"
