# SIGTERM while the camera is lost and the daemon is backing off: exit 0 within 2 s.
. /tests/lib.sh

vivid_load
streaming_daemon lost
ctl "$CAP" disconnect=1
wait_for 10 reported_lost lost ||
  fail "no log line saying the camera was lost within 10 s of the disconnect: $(log_tail lost)"
sleep 1
term_ok lost
pass "SIGTERM while the camera was lost: exit 0 after $STOP_SECS s"
