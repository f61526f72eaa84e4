#!/usr/bin/env bash
# The daemon's long run: `honeycombd replay --loop --realtime` of a 1920x1080 YUYV recording
# offered at 60 frames/s, as a camera would, with JSON lines to a real sink (/dev/null), until
# FRAMES frames have gone in; then SIGTERM, as systemd stops it. Resident memory is read from
# /proc every SAMPLE seconds from outside the process, so what is measured is the daemon as it
# runs, not a harness around it. Prints the pipeline's statistics lines, the RSS series and
# a verdict line; exits 1 when the RSS level grew by more than 1 MB from the first to the last
# third of the run, or peaked over 64 MB.
#
#   benches/long_replay.sh [FRAMES] [SAMPLE]      (defaults: 100000 frames, 30 s)
#
# 10^5 frames at 60 frames/s take 28 minutes.
set -euo pipefail
cd "$(dirname "$0")/.."
frames=${1:-100000}
sample=${2:-30}
cargo build --release --quiet
bin=$PWD/target/release/honeycombd
work=$PWD/target/long-replay
rm -rf "$work"
mkdir -p "$work"

# Six different blocks, stored as the camera delivers them, re-timed from synth's 30 to
# 60 frames/s.
"$bin" synth --preset hd --seed 700 --count 6 --recording YUYV --out "$work/rec" >/dev/null
awk 'BEGIN { OFS = "\t" } /^#/ || /^seq/ { print; next } { $2 = int($1 * 1000000 / 60); print }' \
    "$work/rec/index.tsv" >"$work/index.tsv"
mv "$work/index.tsv" "$work/rec/index.tsv"
printf '[pipeline]\nstats_interval_s = %s\n' "$sample" >"$work/config.toml"

"$bin" replay "$work/rec" --config "$work/config.toml" --loop --realtime --json /dev/null \
    2>"$work/log" &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
echo "seconds rss_kb peak_kb frames_in" >"$work/rss"
start=$(date +%s)
while kill -0 $pid 2>/dev/null; do
    sleep "$sample"
    # VmHWM is the kernel's peak of the RSS, spikes between two samples included.
    rss=$(awk '/^VmRSS/ { r = $2 } /^VmHWM/ { h = $2 } END { print r + 0, h + 0 }' \
        /proc/$pid/status 2>/dev/null)
    done_in=$(sed -n 's/.*frames \([0-9]*\) in.*/\1/p' "$work/log" | tail -1)
    echo "$(($(date +%s) - start)) $rss ${done_in:-0}" >>"$work/rss"
    if [ "${done_in:-0}" -ge "$frames" ]; then
        kill -TERM $pid
        break
    fi
done
wait $pid
trap - EXIT

cat "$work/log"
cat "$work/rss"
# Each statistics line covers its interval; the worst interval is the run's figure.
sed -n 's/^<6>pipeline: fps in [0-9.]* out \([0-9.]*\),.* p99 \([0-9.]*\) ms$/\1 \2/p' "$work/log" |
    awk '{ n++; if (n == 1 || $1 < low) low = $1; if ($2 > worst) worst = $2 }
        END { printf "%d intervals: lowest frames/s out %.1f, worst capture-to-sink p99 %.1f ms\n", n, low, worst }'
# RSS steps by a whole frame buffer as buffers come and go, so the run's level is the highest
# sample of a stretch: the first third after warm-up (the first two samples, while buffers
# and pools reach their steady size) against the last third.
awk 'NR > 1 && $2 > 0 { n++; rss[n] = $2; peak = $3 } END {
    third = int((n - 2) / 3); early = 0; late = 0
    for (i = 3; i < 3 + third; i++) if (rss[i] > early) early = rss[i]
    for (i = n - third + 1; i <= n; i++) if (rss[i] > late) late = rss[i]
    printf "RSS level (highest sample) in the first third %.1f MB, in the last third %.1f MB (growth %+.1f MB), peak (VmHWM) %.1f MB\n",
        early / 1024, late / 1024, (late - early) / 1024, peak / 1024
    exit !(late - early <= 1024 && peak <= 64 * 1024)
}' "$work/rss"
