# Live calibration: chessboard views are looped through vivid (HDMI out to in, as in `live`),
# one after the other, each held still for a few seconds; `honeycombd calibrate --device`
# must keep the table view first, then one view per pose (never the same pose twice), and on
# SIGTERM solve with what it kept and write a [calibration] section whose reprojection RMS
# is that of the same frames given as files (prepare.sh ran that on the host).
. /tests/lib.sh

[ -e "$DATA/board.missing" ] && fail "no board frames: $(cat "$DATA/board.missing")"
count="$(cat "$DATA/board/count")"
width=640 height=480
vivid_hdmi_loop "$width" "$height"

camera_config calib "$CAP" GREY "$width" "$height" 0
start calib honeycombd calibrate --device "$CAP" --config "$T/calib.toml" \
  --board chessboard:9x6:30 --views 12 --out "$T/cal.toml"
# Each view is shown for HOLD seconds: corner finding under TCG takes a good part of a second
# per frame, and a view is kept only when two frames in a row agree (the board held still).
HOLD=8
# The next view's stream starts as soon as the last one's ends: a frame without the loop's
# picture is noise, and corner finding on noise takes tens of seconds under TCG.
k=0
while [ "$k" -lt "$count" ]; do
  [ "$k" -gt 0 ] && { kill "$(pid_of out)" 2>/dev/null; wait_for 5 test -e "$T/out.rc"; }
  start out v4l2-ctl -d "$OUT" --stream-out-mmap --stream-from="$DATA/board/view_$k.grey" --stream-loop
  note "view $k on the loop at $(now) s"
  sleep "$HOLD"
  running calib || break
  k=$((k + 1))
done
# Stopped while the last view still loops, so it is not in the middle of a noise frame.
running calib && stop_term calib 30
kill "$(pid_of out)" 2>/dev/null
note "calibrate --device said: $(cat "$T/calib.out")"
kept="$(grep -c ' kept (' "$T/calib.out")"
[ "$(exit_status calib)" = 0 ] || fail "calibrate --device exited with status $(exit_status calib): $(log_tail calib)"
grep -q 'view_00 kept (the table view' "$T/calib.out" || fail "no table view kept: $(log_tail calib)"
[ "$kept" -ge "$count" ] || fail "$kept views kept of $count poses shown: $(log_tail calib)"
[ "$kept" -le "$count" ] || fail "$kept views kept of $count poses shown: a pose kept twice"
rms="$(sed -n 's/^reprojection_rms_px = //p' "$T/cal.toml")"
ref="$(sed -n 's/^reprojection_rms_px = //p' "$DATA/board/ref.toml")"
[ -n "$rms" ] || fail "no reprojection_rms_px in the section written: $(head -c 300 "$T/cal.toml")"
# The looped frames are the files' bytes: the same views give the same calibration.
awk -v a="$rms" -v b="$ref" 'BEGIN { exit !(a <= b + 0.02 && a < 0.3) }' ||
  fail "reprojection RMS $rms px live, $ref px from the same frames as files"
pass "$kept of $count board poses kept through vivid (table view first), reprojection RMS $rms px (files: $ref px)"
