# A fatal streaming error (the queue refuses every further buffer) makes the daemon re-open
# the camera after a back-off, and frames flow again.
. /tests/lib.sh

vivid_load
streaming_daemon fatal
before="$(log_count fatal "$REOPEN")"
ctl "$CAP" inject_fatal_streaming_error=1
frames="$(lines "$T/fatal.jsonl")"
at="$(now)"
wait_for 15 log_grew fatal "$REOPEN" "$before" ||
  fail "no log line about re-opening the camera within 15 s of inject_fatal_streaming_error: $(log_tail fatal)"
await_frames fatal $((frames + 5)) 30
took="$(since "$at")"
running fatal || fail "the daemon exited after the fatal streaming error: $(log_tail fatal)"
term_ok fatal
pass "fatal streaming error, re-open logged, 5 more frames within $took s"
