# A failing VIDIOC_STREAMON while the camera is being re-opened: a fatal streaming error makes
# the daemon re-open the camera, vivid fails that re-open's STREAMON once, and the daemon must
# back off, try again and get frames flowing.
. /tests/lib.sh

vivid_load
streaming_daemon streamon
before="$(log_count streamon "$REOPEN")"
ctl "$CAP" inject_vidioc_streamon_error=1
ctl "$CAP" inject_fatal_streaming_error=1
frames="$(lines "$T/streamon.jsonl")"
at="$(now)"
wait_for 15 log_grew streamon "$REOPEN" "$before" ||
  fail "no log line about re-opening the camera within 15 s of the fatal error: $(log_tail streamon)"
await_frames streamon $((frames + 5)) 30
took="$(since "$at")"
grep -Ei "$REOPEN|streamon" "$T/streamon.out" | grep -v 'fps in' | tail -n 5
term_ok streamon
pass "fatal error, then a failing STREAMON on re-open: $(($(log_count streamon "$REOPEN") - before)) re-open log lines, 5 more frames within $took s"
