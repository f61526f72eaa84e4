#!/usr/bin/env bash
# Makes, on the host, the input files some scenarios need, into the folder $1 that becomes
# /tests/data in the VM. $HC is the honeycombd binary, $VMHELPER the helper. A step that
# cannot be done leaves a `<name>.missing` file saying why, for its scenario to report.
set -uo pipefail
data="$1"
mkdir -p "$data"

# Live detection: the centres (640x480: the VM emulates its CPU, a whole 1280x960 frame takes
# seconds to detect there) of a few `clean` frames as raw GREY buffers for vivid's output
# device, and `honeycombd detect` on the same cropped PNG files as the reference.
live="$data/live"
tmp="$data/tmp"
mkdir -p "$live" "$tmp"
live_missing() {
  echo "$*" >"$data/live.missing"
  rm -rf "$tmp"
  exit 0
}
"$HC" synth --preset clean --seed 7 --count 3 --out "$tmp" >"$tmp/synth.log" 2>&1 ||
  live_missing "honeycombd synth failed: $(tail -n 1 "$tmp/synth.log")"
crops=()
for png in "$tmp"/*.png; do
  crop="$live/$(basename "$png" .png).640x480.png"
  made="$("$VMHELPER" crop 640 480 "$png" "$crop")" || live_missing "$made"
  crops+=("$crop")
done
[ ${#crops[@]} -gt 0 ] || live_missing "honeycombd synth wrote no PNG files"
made="$("$VMHELPER" raw GREY "$live/frames.grey" "${crops[@]}")" || live_missing "$made"
echo "$made"
echo "640 480 ${#crops[@]}" >"$live/size"
# An empty config: both sides use the default recipe, whatever /etc holds on this host.
: >"$tmp/empty.toml"
"$HC" detect --config "$tmp/empty.toml" --json "$live/ref.json" "${crops[@]}" >"$tmp/detect.log" 2>&1 ||
  live_missing "honeycombd detect failed: $(tail -n 1 "$tmp/detect.log")"
rm -rf "$tmp"

# Live calibration: chessboard views (vmhelper board: a 640x480 pinhole camera, fx 560) for
# vivid's output device, one raw GREY buffer per view, the table view (flat, whole) first;
# `honeycombd calibrate` on the same PNG files gives the reference the live result is held to.
board="$data/board"
mkdir -p "$board"
board_missing() {
  echo "$*" >"$data/board.missing"
  exit 0
}
poses=(
  "0.02 -0.01 0.0 320 240 700"
  "0.45 0.0 0.0 210 160 600"
  "-0.45 0.0 0.2 430 160 600"
  "0.0 0.45 0.0 210 320 600"
  "0.0 -0.45 -0.2 430 320 600"
  "0.35 0.35 0.1 320 240 560"
)
pngs=()
for k in "${!poses[@]}"; do
  png="$board/view_$k.png"
  # shellcheck disable=SC2086
  made="$("$VMHELPER" board "$png" 560 ${poses[$k]})" || board_missing "$made"
  made="$("$VMHELPER" raw GREY "$board/view_$k.grey" "$png")" || board_missing "$made"
  pngs+=("$png")
done
echo "${#pngs[@]}" >"$board/count"
: >"$board/empty.toml"
"$HC" calibrate --config "$board/empty.toml" --board chessboard:9x6:30 --out "$board/ref.toml" \
  "${pngs[@]}" >"$board/ref.log" 2>&1 ||
  board_missing "honeycombd calibrate on the board PNG files failed: $(tail -n 1 "$board/ref.log")"
