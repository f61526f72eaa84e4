# Controls from the config are set on the device and read back from the driver.
. /tests/lib.sh

vivid_load
# vivid's defaults are 128; other values show that the daemon set them.
camera_config controls "$CAP" GREY 640 480 10 "[camera.controls]" "brightness = 200" "contrast = 90"
daemon controls
await_frames controls 2 20
brightness="$(getctl "$CAP" brightness)"
contrast="$(getctl "$CAP" contrast)"
[ "$brightness" = 200 ] || fail "brightness is $brightness in the driver, config says 200"
[ "$contrast" = 90 ] || fail "contrast is $contrast in the driver, config says 90"
term_ok controls
pass "brightness 200 and contrast 90 from the config read back from the driver while streaming"
