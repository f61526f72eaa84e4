# vivid's disconnect button unplugs the camera: the daemon reports it lost, keeps running,
# retries without a busy loop and lets go of the device (rmmod succeeds); after the module is
# loaded again (a re-plug) it streams again by itself.
. /tests/lib.sh

vivid_load
# Back-off capped at 2 s, so the re-plug is noticed soon.
streaming_daemon unplug "reopen_max_ms = 2000"
pid="$(pid_of unplug)"
ticks="$(cpu_ticks "$pid")"
sleep 2
note "CPU while streaming: $(($(cpu_ticks "$pid") - ticks)) ticks in 2 s; threads: $(thread_ticks "$pid")"
ctl "$CAP" disconnect=1
at="$(now)"
wait_for 10 reported_lost unplug ||
  fail "no log line saying the camera was lost within 10 s of the disconnect: $(log_tail unplug)"
running unplug || fail "the daemon exited when the camera was unplugged: $(log_tail unplug)"

# Frames still in the workers are finished first (slow under TCG); then nothing is left to do.
settled() {
  _was="$(lines "$T/unplug.jsonl")"
  sleep 1.5
  [ "$(lines "$T/unplug.jsonl")" = "$_was" ]
}
wait_for 10 settled || fail "JSON lines kept coming for 10 s after the camera was lost ($(lines "$T/unplug.jsonl") now): $(log_tail unplug)"
note "lost reported after $(since "$at") s, $(lines "$T/unplug.jsonl") JSON lines"
pid="$(pid_of unplug)"
ticks="$(cpu_ticks "$pid")"
note "threads when lost: $(thread_ticks "$pid")"
sleep 3
used=$(($(cpu_ticks "$pid") - ticks))
note "threads 3 s later: $(thread_ticks "$pid")"
note "CPU while lost: $used ticks in 3 s"
# A busy retry loop burns a whole CPU (300 ticks in 3 s); back-off leaves it nearly idle.
[ "$used" -le 30 ] || fail "the daemon used $used/300 CPU ticks in 3 s while the camera was lost (busy loop)"

# The daemon must have closed the vanished device, else the module stays in use.
vivid_unload || fail "rmmod vivid fails: the daemon still holds the unplugged device ($(cat /proc/modules | grep '^vivid' | cut -d' ' -f1-3))"
vivid_load
replug="$(now)"
frames="$(lines "$T/unplug.jsonl")"
await_frames unplug $((frames + 3)) 30
note "streaming again $(since "$replug") s after the re-plug"
term_ok unplug
pass "lost after disconnect ($used ticks CPU in 3 s lost), device released, streaming again $(since "$replug") s after re-plug"
