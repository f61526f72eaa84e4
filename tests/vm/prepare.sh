#!/usr/bin/env bash
# Makes, on the host, the input files some scenarios need, into the folder $1 that becomes
# /tests/data in the VM. $HC is the honeycombd binary, $VMHELPER the helper. A step that
# cannot be done leaves a `<name>.missing` file saying why, for its scenario to report.
set -uo pipefail
data="$1"
mkdir -p "$data"

# Live detection: a few frames of the `clean` preset as raw GREY buffers for vivid's output
# device, and `honeycombd detect` on the same PNG files as the reference.
live="$data/live"
mkdir -p "$live" "$data/tmp"
if ! "$HC" synth --preset clean --seed 7 --count 3 --out "$data/tmp" >"$data/tmp/synth.log" 2>&1; then
  echo "honeycombd synth failed: $(tail -n 1 "$data/tmp/synth.log")" >"$data/live.missing"
else
  pngs=("$data/tmp"/*.png)
  if ! made="$("$VMHELPER" raw GREY "$live/frames.grey" "${pngs[@]}")"; then
    echo "$made" >"$data/live.missing"
  else
    echo "$made"
    # "3 GREY frames of 1280x960 written to ..." → "1280 960 3"
    echo "$made" | awk '{ split($5, s, "x"); print s[1], s[2], $1 }' >"$live/size"
    # An empty config: both sides use the default recipe, whatever /etc holds on this host.
    : >"$data/tmp/empty.toml"
    if ! "$HC" detect --config "$data/tmp/empty.toml" --json "$live/ref.json" "${pngs[@]}" \
      >"$data/tmp/detect.log" 2>&1; then
      echo "honeycombd detect failed: $(tail -n 1 "$data/tmp/detect.log")" >"$data/live.missing"
    fi
  fi
fi
rm -rf "$data/tmp"
