# `honeycombd devices` finds vivid's capture node and lists its formats, sizes and controls.
. /tests/lib.sh

vivid_load
out="$(honeycombd devices 2>&1)" || fail "honeycombd devices failed: $(echo "$out" | tail -n 1)"
echo "$out"
for want in "$CAP" YUYV GREY 640x480 1280x720 brightness; do
  echo "$out" | grep -q "$want" || fail "honeycombd devices does not list $want"
done
pass "lists $CAP with YUYV, GREY, 640x480, 1280x720 and its controls"
