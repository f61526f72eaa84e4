# vivid's disconnect button unplugs the camera: the daemon reports it lost and lets go of the
# device. vivid plugs a disconnected device back in once its last file is closed, so the
# module is removed right then (rmmod fails while the daemon still holds the device): the
# camera stays away, the daemon keeps running and retries without a busy loop, and after the
# module is loaded again (a re-plug) it streams again by itself.
. /tests/lib.sh

vivid_load
# The first re-open waits 1.5 s: time enough to remove the module before it.
streaming_daemon unplug "reopen_min_ms = 1500" "reopen_max_ms = 2000"
ctl "$CAP" disconnect=1
at="$(now)"
wait_for 10 reported_lost unplug || fail "no log line saying the camera was lost within 10 s of the disconnect: $(log_tail unplug)"
note "lost reported after $(since "$at") s"
vivid_unload || fail "rmmod vivid fails after the disconnect: the daemon still holds the device ($(grep '^vivid' /proc/modules | cut -d' ' -f1-3))"
note "vivid removed $(since "$at") s after the disconnect"
running unplug || fail "the daemon exited when the camera was unplugged: $(log_tail unplug)"

pid="$(pid_of unplug)"
sleep 0.5
ticks="$(cpu_ticks "$pid")"
note "threads: $(thread_ticks "$pid")"
sleep 3
used=$(($(cpu_ticks "$pid") - ticks))
note "threads 3 s later: $(thread_ticks "$pid")"
running unplug || fail "the daemon exited while the camera was away: $(log_tail unplug)"
# A busy retry loop burns a whole CPU (300 ticks in 3 s); back-off leaves it nearly idle.
[ "$used" -le 30 ] || fail "the daemon used $used/300 CPU ticks in 3 s while the camera was away (busy loop)"

vivid_load
replug="$(now)"
frames="$(lines "$T/unplug.jsonl")"
await_frames unplug $((frames + 3)) 30
again="$(since "$replug")"
grep -v 'fps in' "$T/unplug.out" | tail -n 5
term_ok unplug
pass "lost after disconnect, device released, $used CPU ticks in 3 s while away, streaming again $again s after the re-plug"
