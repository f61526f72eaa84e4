# The daemon starts before the camera's driver is loaded (no /dev/video0 yet): it must not
# fail, it waits with the re-open back-off without a busy loop and says so once, and once vivid
# is loaded it streams by itself.
. /tests/lib.sh

grep -q '^vivid ' /proc/modules && fail "vivid is loaded before the scenario"
[ -e "$CAP" ] && fail "$CAP exists before vivid is loaded"
camera_config late "$CAP" GREY 640 480 25 "reopen_min_ms = 200" "reopen_max_ms = 800"
daemon late
wait_for 10 grep -q 'not there yet' "$T/late.out" ||
  fail "no log line saying the daemon waits for $CAP within 10 s: $(log_tail late)"
running late || fail "the daemon exited while $CAP was missing: $(log_tail late)"
pid="$(pid_of late)"
sleep 0.5
ticks="$(cpu_ticks "$pid")"
sleep 3
used=$(($(cpu_ticks "$pid") - ticks))
running late || fail "the daemon exited while $CAP was missing: $(log_tail late)"
[ "$used" -le 30 ] || fail "the daemon used $used/300 CPU ticks in 3 s while waiting (busy loop)"
waits="$(log_count late 'not there yet|re-open failed')"
[ "$waits" -le 2 ] || fail "$waits log lines while waiting for the same missing device (one per state change expected)"

vivid_load
loaded="$(now)"
await_frames late 3 30
again="$(since "$loaded")"
grep -v 'fps in' "$T/late.out" | tail -n 4
term_ok late
pass "waited for $CAP ($used CPU ticks in 3 s, $waits log line(s)), streaming $again s after vivid loaded"
