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
