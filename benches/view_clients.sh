#!/usr/bin/env bash
# Does the operator's view slow the pipeline? The daemon (`honeycombd replay --loop`) on a
# 1920x1080 YUYV recording with the view on, with 0, 1 and 8 clients attached: the 1 reads
# /stream.mjpg; the 8 are 6 stream readers, one poller of /metrics (as the page does, once a
# second) and one client that asks for the stream and never reads a byte.
#
# Two runs per case: paced at 60 frames/s as a camera delivers (lowest interval frames/s out,
# worst interval capture-to-sink p99), and as fast as possible (frames/s out over the run,
# the CPU the view takes from detection). Each figure is also given as a ratio to the case
# with no client. The pipeline's own statistics lines are the source of every figure.
#
#   benches/view_clients.sh [SECONDS]      (default 20 per run: 6 runs, about 2.5 minutes)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-20}
cargo build --release --quiet
bin=$PWD/target/release/honeycombd
work=$PWD/target/view-clients
rm -rf "$work"
mkdir -p "$work"

"$bin" synth --preset hd --seed 700 --count 6 --recording YUYV --out "$work/rec" >/dev/null
awk 'BEGIN { OFS = "\t" } /^#/ || /^seq/ { print; next } { $2 = int($1 * 1000000 / 60); print }' \
    "$work/rec/index.tsv" >"$work/index.tsv"
mv "$work/index.tsv" "$work/rec/index.tsv"
printf '[pipeline]\nstats_interval_s = 2.0\n[http]\nlisten = "127.0.0.1:0"\n' >"$work/config.toml"

# A client that sends its request and then never reads: its receive buffer fills at once.
never_reads() {
    python3 - "$1" "$seconds" <<'EOF'
import socket, sys, time
host, port = sys.argv[1].rsplit(":", 1)
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
s.connect((host, int(port)))
s.sendall(b"GET /stream.mjpg HTTP/1.1\r\n\r\n")
time.sleep(float(sys.argv[2]) + 5)
EOF
}

# run CLIENTS PACING: prints "frames/s-out p99-ms encoded" for one run.
run() {
    local clients=$1 pacing=$2 log="$work/log-$1-$2"
    "$bin" replay "$work/rec" --config "$work/config.toml" --loop $pacing --json /dev/null \
        2>"$log" &
    local pid=$! addr=
    for _ in $(seq 100); do
        addr=$(sed -n 's|.*view: http://\([^/]*\)/.*|\1|p' "$log")
        [ -n "$addr" ] && break
        sleep 0.1
    done
    [ -n "$addr" ] || { cat "$log" >&2; echo "no view address" >&2; kill $pid; return 1; }
    local helpers=()
    if [ "$clients" -ge 1 ]; then
        curl -s -o /dev/null -m "$seconds" "http://$addr/stream.mjpg" & helpers+=($!)
    fi
    if [ "$clients" -ge 8 ]; then
        for _ in 1 2 3 4 5; do
            curl -s -o /dev/null -m "$seconds" "http://$addr/stream.mjpg" & helpers+=($!)
        done
        (for _ in $(seq "$seconds"); do curl -s -o /dev/null "http://$addr/metrics"; sleep 1; done) &
        helpers+=($!)
        never_reads "$addr" & helpers+=($!)
    fi
    sleep 1
    local at_start
    at_start=$(curl -s "http://$addr/metrics" | awk '/^honeycombd_view_clients / { print $2 }')
    sleep "$seconds"
    local encoded
    encoded=$(curl -s "http://$addr/metrics" | awk '/^honeycombd_view_pictures_encoded_total / { print $2 }')
    kill -TERM $pid
    wait $pid
    kill "${helpers[@]}" 2>/dev/null || true
    wait "${helpers[@]}" 2>/dev/null || true
    # The first interval is warm-up; the rest are the run.
    sed -n 's/^.*pipeline: fps in [0-9.]* out \([0-9.]*\),.* p99 \([0-9.]*\) ms.*$/\1 \2/p' "$log" |
        sed 1d | awk -v enc="$encoded" -v cl="$at_start" -v pacing="$pacing" '
            { n++; sum += $1; if (n == 1 || $1 < low) low = $1; if ($2 > worst) worst = $2 }
            END { rate = (pacing == "--realtime") ? low : sum / n
                  printf "%.1f %.1f %d %d\n", rate, worst, enc, cl - 1 }'
}

printf '%-8s %-10s %12s %8s %12s %8s %9s %8s\n' clients pacing "frames/s" ratio "p99 ms" ratio encoded served
for pacing in --realtime ""; do
    base_rate= base_p99=
    for clients in 0 1 8; do
        read -r rate p99 encoded served < <(run "$clients" "$pacing")
        [ -n "$base_rate" ] || { base_rate=$rate; base_p99=$p99; }
        printf '%-8s %-10s %12s %8.3f %12s %8.3f %9s %8s\n' "$clients" "${pacing:---fast}" \
            "$rate" "$(awk -v a="$rate" -v b="$base_rate" 'BEGIN { print a / b }')" \
            "$p99" "$(awk -v a="$p99" -v b="$base_p99" 'BEGIN { print a / b }')" "$encoded" "$served"
    done
done
echo "frames/s: lowest 2 s interval when paced at 60/s, mean over the run when fast; p99: worst interval;"
echo "encoded: JPEG pictures the view made in the run; served: connections open besides the bench's own"
