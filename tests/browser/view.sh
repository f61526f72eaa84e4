#!/usr/bin/env bash
# The operator's view in a real browser: runs `honeycombd demo` (the bundled recording looped
# → pipeline → serial link over a pty → reference controller, with the view on localhost),
# loads the page in Debian's headless chromium (tests/browser/view.mjs, with playwright-core
# from npm), checks the picture and the numbers, and saves docs/img/view.png.
# Installs chromium and playwright-core when missing. Takes about half a minute.
set -euo pipefail
cd "$(dirname "$0")/../.."

.ci/install chromium
if [ ! -d tests/browser/node_modules/playwright-core ]; then
  (cd tests/browser && npm ci --no-audit --no-fund --loglevel=error)
fi
cargo build --quiet
bin=target/debug/honeycombd

log=$(mktemp)
"$bin" demo --seconds 0 --overlay "$(mktemp -d)/overlay.png" >"$log" 2>&1 &
demo=$!
trap 'kill $demo 2>/dev/null || true; rm -f "$log"' EXIT
url=
for _ in $(seq 100); do
  url=$(sed -n 's|^view: \(http://[^ ]*\).*|\1|p' "$log")
  [ -n "$url" ] && break
  kill -0 $demo 2>/dev/null || { cat "$log"; echo "view.sh: FAIL: demo exited" >&2; exit 1; }
  sleep 0.1
done
[ -n "$url" ] || { cat "$log"; echo "view.sh: FAIL: demo printed no view address" >&2; exit 1; }
echo "view.sh: demo serves $url"
# Let the first statistics interval pass so every number is there.
sleep 2
timeout 120 node tests/browser/view.mjs "$url" docs/img/view.png
kill -INT $demo
wait $demo || { cat "$log"; echo "view.sh: FAIL: demo did not stop cleanly on SIGINT" >&2; exit 1; }
tail -n 3 "$log"
echo "view.sh: OK"
