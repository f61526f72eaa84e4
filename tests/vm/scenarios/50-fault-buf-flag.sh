# A buffer the driver returns with V4L2_BUF_FLAG_ERROR is counted as a bad frame and the
# stream goes on without a re-open.
. /tests/lib.sh

vivid_load
streaming_daemon bufflag
wait_for 5 stats_seen bufflag || fail "no statistics line (with its bad-frame counter) within 5 s: $(log_tail bufflag)"
before="$(bad_frames bufflag)"
ctl "$CAP" inject_v4l2_buf_flag_error=1
frames="$(lines "$T/bufflag.jsonl")"
wait_for 10 more_bad bufflag "$before" ||
  fail "the bad-frame counter stayed at $before for 10 s after inject_v4l2_buf_flag_error: $(log_tail bufflag)"
await_frames bufflag $((frames + 5)) 20
term_ok bufflag
pass "error-flagged buffer counted (bad frames $before -> $(bad_frames bufflag)), then $(($(lines "$T/bufflag.jsonl") - frames)) more frames"
