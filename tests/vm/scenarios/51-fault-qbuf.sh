# A failing VIDIOC_QBUF (vivid fails the next one once) costs at most that frame, counted as
# bad; the stream goes on.
. /tests/lib.sh

vivid_load
streaming_daemon qbuf
wait_for 5 stats_seen qbuf || fail "no statistics line (with its bad-frame counter) within 5 s: $(log_tail qbuf)"
before="$(bad_frames qbuf)"
ctl "$CAP" inject_vidioc_qbuf_error=1
frames="$(lines "$T/qbuf.jsonl")"
wait_for 10 more_bad qbuf "$before" ||
  fail "the bad-frame counter stayed at $before for 10 s after inject_vidioc_qbuf_error: $(log_tail qbuf)"
await_frames qbuf $((frames + 5)) 20
term_ok qbuf
pass "failed QBUF counted (bad frames $before -> $(bad_frames qbuf)), then $(($(lines "$T/qbuf.jsonl") - frames)) more frames"
