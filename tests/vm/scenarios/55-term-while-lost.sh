# SIGTERM while the camera is away and the daemon is backing off: exit 0 within 2 s.
. /tests/lib.sh

vivid_load
streaming_daemon lost "reopen_min_ms = 1500" "reopen_max_ms = 2000"
ctl "$CAP" disconnect=1
wait_for 10 reported_lost lost || fail "no log line saying the camera was lost within 10 s of the disconnect: $(log_tail lost)"
# Removed before the daemon's first re-open, the camera stays away (see disconnect).
vivid_unload || fail "rmmod vivid fails after the disconnect: the daemon still holds the device"
sleep 1
term_ok lost
pass "SIGTERM while the camera was away: exit 0 after $STOP_SECS s"
