#!/bin/sh
# The serial link's delivery targets of issue 14, five minutes per line condition: a
# 2000-node map and its changes over two kernel pty pairs joined by a line paced at 115200
# baud, random byte errors both ways at 1e-4 and 1e-3, and one damaged byte in every 997
# daemon -> controller. Prints bytes per node and per wall, the whole-map time at 115200 and
# 921600 baud and the delivered versions per minute, each version checked against the
# daemon's. The line is paced by the clock, so the dev profile measures the same as release.
set -eu
cd "$(dirname "$0")/.."
LINE_SECONDS="${LINE_SECONDS:-300}" exec cargo bench --bench protocol --profile dev
