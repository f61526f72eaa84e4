# Format negotiation: GREY and YUYV at 640x480 and 1280x720 at the configured rate, each
# checked on the driver's side while the daemon streams; MJPEG, which vivid lacks, must be
# refused with one line naming the formats the device offers.
. /tests/lib.sh

fps=10 # vivid's webcam input offers 10 fps at both sizes (12.5 at most at 1280x720)
vivid_load
done_cases=""
for format in GREY YUYV; do
  for size in 640x480 1280x720; do
    width="${size%x*}" height="${size#*x}"
    # Leave the driver in another mode first, so that a daemon that negotiates nothing fails.
    v4l2-ctl -d "$CAP" --set-fmt-video=width=320,height=180,pixelformat=UYVY -p 1 >/dev/null
    name="$format-$size"
    camera_config "$name" "$CAP" "$format" "$width" "$height" "$fps"
    daemon "$name"
    await_frames "$name" 1 20
    fmt="$(v4l2-ctl -d "$CAP" --get-fmt-video)"
    parm="$(v4l2-ctl -d "$CAP" --get-parm)"
    echo "$fmt"
    echo "$parm"
    echo "$fmt" | grep -q "Width/Height *: $width/$height" ||
      fail "$name: the driver is at $(echo "$fmt" | awk -F': ' '/Width\/Height/ { print $2 }')"
    echo "$fmt" | grep -q "Pixel Format *: '$format'" ||
      fail "$name: the driver's pixel format is $(echo "$fmt" | awk -F': ' '/Pixel Format/ { print $2 }')"
    echo "$parm" | grep -q "Frames per second: $fps.000" ||
      fail "$name: the driver runs at $(echo "$parm" | awk -F': ' '/Frames per second/ { print $2 }'), config says $fps"
    grep 'fps in' "$T/$name.out" | tail -n 1
    term_ok "$name"
    done_cases="$done_cases $name"
  done
done

camera_config mjpeg "$CAP" MJPEG 640 480 "$fps"
start mjpeg honeycombd run --config "$T/mjpeg.toml"
wait_for 10 test -e "$T/mjpeg.rc" || fail "with format MJPEG (not offered by vivid) the daemon did not exit within 10 s"
cat "$T/mjpeg.out"
[ "$(exit_status mjpeg)" != 0 ] || fail "with format MJPEG the daemon exited with status 0"
# The fatal line: `honeycombd: ` after the journal's error priority `<3>` (stderr is a file).
error="$(grep -E '^(<3>)?honeycombd: ' "$T/mjpeg.out")"
[ "$(echo "$error" | grep -c .)" = 1 ] || fail "with format MJPEG there is not exactly one error line: $(log_tail mjpeg)"
for offered in YUYV GREY; do
  echo "$error" | grep -q "$offered" || fail "the MJPEG error does not list the offered format $offered: $error"
done
echo "$error" | grep -Eq 'MJPE?G' || fail "the MJPEG error does not name the wanted format: $error"
# vivid offers some eighty formats: the start of the error is enough for the result line.
pass "negotiated$done_cases at $fps fps (checked with G_FMT/G_PARM); MJPEG refused: $(echo "${error#*honeycombd: }" | cut -c1-140)..."
