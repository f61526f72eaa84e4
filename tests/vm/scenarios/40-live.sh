# Live detection on honeycomb frames: synthetic frames are written to vivid's output device
# and looped into its capture device (HDMI in and out, the only pairing vivid loops), the
# daemon captures them, and its nodes must be those of `honeycombd detect` on the same frames.
. /tests/lib.sh
RECIPE=default

[ -e "$DATA/live.missing" ] && fail "no input frames: $(cat "$DATA/live.missing")"
read -r width height count <"$DATA/live/size"
vivid_hdmi_loop "$width" "$height"

# Each frame repeated for about half a second of vivid's 60 fps, so a slow daemon still sees
# them change; the output loops the file forever.
bytes=$((width * height))
i=0
while [ "$i" -lt "$count" ]; do
  dd if="$DATA/live/frames.grey" of="$T/frame$i" bs="$bytes" skip="$i" count=1 2>/dev/null
  r=0
  while [ "$r" -lt 30 ]; do cat "$T/frame$i"; r=$((r + 1)); done >>"$T/loop.grey"
  i=$((i + 1))
done
start output v4l2-ctl -d "$OUT" --stream-out-mmap --stream-from="$T/loop.grey" --stream-loop

# The loop must carry the frames byte for byte before the daemon is asked to see them.
v4l2-ctl -d "$CAP" --set-fmt-video="width=$width,height=$height,pixelformat=GREY" >/dev/null
v4l2-ctl -d "$CAP" --stream-mmap --stream-count=2 --stream-to="$T/probe" || fail "v4l2-ctl cannot capture from $CAP"
dd if="$T/probe" of="$T/probe1" bs="$bytes" skip=1 count=1 2>/dev/null
looped=""
i=0
while [ "$i" -lt "$count" ]; do
  cmp -s "$T/probe1" "$T/frame$i" && looped=yes
  i=$((i + 1))
done
[ -n "$looped" ] || fail "vivid's loop does not deliver the written frames unchanged (v4l2-ctl probe)"

camera_config live "$CAP" GREY "$width" "$height" 0
daemon live
await_frames live 8 40
# The frames in flight are finished before the exit, and under TCG each takes the default
# recipe seconds: the 2 s limit is checked by the camera-path scenarios, here only status 0.
term_ok live 20
check="$(vmhelper match "$DATA/live/ref.json" "$T/live.jsonl" --tol 0.5 --min-frames 8 --min-distinct 2)" ||
  fail "$check"
pass "${width}x${height} GREY looped through vivid: $check; SIGTERM exit after $STOP_SECS s"
