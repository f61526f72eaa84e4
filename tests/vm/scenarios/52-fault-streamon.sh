# A failing VIDIOC_STREAMON (vivid fails the next one once) makes the daemon re-open the
# camera after a back-off, and frames flow.
. /tests/lib.sh

vivid_load
# Armed before the daemon starts: its first STREAMON fails.
ctl "$CAP" inject_vidioc_streamon_error=1
camera_config streamon "$CAP" GREY 640 480 25
start_at="$(now)"
daemon streamon
await_frames streamon 3 30
took="$(since "$start_at")"
[ "$(log_count streamon "$REOPEN")" -gt 0 ] ||
  fail "frames flow but no log line says the camera was re-opened after the STREAMON error: $(log_tail streamon)"
term_ok streamon
pass "STREAMON error, re-open logged ($(grep -Ei "$REOPEN" "$T/streamon.out" | head -n 1 | cut -c1-120)), frames after $took s"
