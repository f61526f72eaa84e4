# The VM itself: vivid loads as capture + output, offers the formats the other scenarios
# use, and the release binary runs with the libraries copied into the initramfs.
. /tests/lib.sh

vivid_load
caps="$(v4l2-ctl -d "$CAP" --info)"
echo "$caps"
echo "$caps" | grep -q 'Video Capture' || fail "$CAP is not a capture device"
v4l2-ctl -d "$OUT" --info | grep -q 'Video Output' || fail "$OUT is not an output device"
formats="$(v4l2-ctl -d "$CAP" --list-formats)"
echo "$formats"
for f in YUYV GREY; do
  echo "$formats" | grep -q "'$f'" || fail "vivid offers no $f capture format"
done
version="$(honeycombd --version 2>&1)" || fail "honeycombd does not run in the VM: $version"
note "$version"
pass "vivid capture $CAP + output $OUT with YUYV and GREY; $version runs"
