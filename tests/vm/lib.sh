# Helpers for the scenario scripts, sourced by each (busybox sh inside the test VM).
#
# A scenario ends with `pass REASON` or `fail REASON` (one line: it is what CI shows); what it
# prints besides goes to its own log, whose tail /init shows when the scenario fails.

CAP=/dev/video0
OUT=/dev/video1
DATA=/tests/data
# Capture + output nodes of one instance, at fixed numbers so scripts need not look them up.
VIVID_BASE="n_devs=1 node_types=0x101 vid_cap_nr=0 vid_out_nr=1"
T="/tmp/$SCENARIO"
mkdir -p "$T"

pass() {
  echo "PASS $*" >"$RESULT"
  echo "PASS $*"
  exit 0
}
fail() {
  echo "FAIL $*" >"$RESULT"
  echo "FAIL $*"
  exit 1
}
note() { echo "-- $*"; }

# Seconds since boot, with hundredths.
now() { cut -d' ' -f1 /proc/uptime; }
# Seconds from $1 (a `now` value) to now.
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }'; }

# wait_for SECONDS COMMAND...: runs COMMAND every 0.1 s until it succeeds (status 0) or
# SECONDS have passed by the clock (status 1), however long COMMAND itself takes.
wait_for() {
  _until="$(awk -v a="$(now)" -v s="$1" 'BEGIN { printf "%.2f", a + s }')"
  shift
  while :; do
    if "$@"; then return 0; fi
    awk -v a="$(now)" -v b="$_until" 'BEGIN { exit !(a >= b) }' && return 1
    sleep 0.1
  done
}

# vivid_load [PARAM=VALUE...]: loads vivid as capture + output and waits for both nodes.
vivid_load() {
  # shellcheck disable=SC2086
  insmod /modules/vivid.ko $VIVID_BASE "$@" || fail "insmod vivid $* failed"
  wait_for 5 test -c "$CAP" -a -c "$OUT" || fail "vivid loaded but $CAP and $OUT did not appear"
  note "vivid loaded: $VIVID_BASE $*"
}

# vivid_hdmi_loop WIDTH HEIGHT: loads vivid with one HDMI input and one HDMI output (the only
# pairing vivid loops) set to the same progressive DV timings, so the loop copies GREY
# frames written to $OUT into $CAP without scaling, and with no on-screen text over them.
vivid_hdmi_loop() {
  local width="$1" height="$2" dev index
  vivid_load num_inputs=1 input_types=0x03 num_outputs=1 output_types=0x01
  for dev in "$CAP" "$OUT"; do
    index="$(v4l2-ctl -d "$dev" --list-dv-timings | awk -v w="$width" -v h="$height" '
      /Index:/ { i = $2 } /Active width:/ { aw = $3 } /Active height:/ { ah = $3 }
      /Frame format: progressive/ && aw == w && ah == h && !found { print i; found = 1 }')"
    [ -n "$index" ] || fail "vivid has no progressive ${width}x${height} DV timings on $dev"
    v4l2-ctl -d "$dev" --set-dv-bt-timings "index=$index" >/dev/null ||
      fail "cannot set DV timings $index on $dev"
  done
  v4l2-ctl -d "$OUT" --set-fmt-video-out="width=$width,height=$height,pixelformat=GREY" ||
    fail "vivid output refuses GREY ${width}x${height}"
  ctl "$CAP" loop_video=1
  ctl "$CAP" osd_text_mode=2
}

# vivid_unload: removes vivid, retrying while a process still holds one of its devices.
vivid_unload() {
  wait_for 5 rmmod vivid 2>/dev/null
}

# ctl DEVICE NAME=VALUE: sets a V4L2 control, failing the scenario when the driver refuses.
ctl() {
  v4l2-ctl -d "$1" -c "$2" || fail "v4l2-ctl -d $1 -c $2 failed"
}

# getctl DEVICE NAME: prints a control's current value.
getctl() {
  v4l2-ctl -d "$1" -C "$2" | awk -F': ' '{ print $2 }'
}

# start NAME COMMAND...: runs COMMAND in the background with its output in $T/NAME.out; its
# pid is $T/NAME.pid (the command's own, for signals) and its exit status lands in $T/NAME.rc.
start() {
  _name="$1"
  shift
  rm -f "$T/$_name.rc" "$T/$_name.pid"
  (
    sh -c 'echo $$ >"$0"; exec "$@"' "$T/$_name.pid" "$@" >"$T/$_name.out" 2>&1
    echo $? >"$T/$_name.rc"
  ) &
  wait_for 5 test -s "$T/$_name.pid" || fail "could not start $*"
  cat "$T/$_name.pid" >>/tmp/pids
}
pid_of() { cat "$T/$1.pid"; }
running() { [ ! -e "$T/$1.rc" ]; }
exit_status() { cat "$T/$1.rc" 2>/dev/null; }

# stop_term NAME LIMIT: sends SIGTERM and waits up to LIMIT seconds for the exit; sets
# STOP_SECS and STOP_RC (empty when it did not exit in time, and then it is killed).
stop_term() {
  _start="$(now)"
  kill -TERM "$(pid_of "$1")" 2>/dev/null
  STOP_RC=""
  if wait_for "$2" test -e "$T/$1.rc"; then
    STOP_RC="$(exit_status "$1")"
  else
    kill -KILL "$(pid_of "$1")" 2>/dev/null
  fi
  STOP_SECS="$(since "$_start")"
}

# cpu_ticks PID: user + system clock ticks (1/100 s) the process has used so far.
cpu_ticks() {
  awk '{ print $14 + $15 }' "/proc/$1/stat"
}

# thread_ticks PID: "name:ticks" of each thread of the process, to tell which one is busy.
thread_ticks() {
  for _task in /proc/"$1"/task/*; do
    printf '%s:%s ' "$(cat "$_task/comm")" "$(awk '{ print $14 + $15 }' "$_task/stat")"
  done
}

# lines FILE: number of complete lines in FILE (0 when it does not exist).
lines() {
  if [ -e "$1" ]; then wc -l <"$1" | tr -d ' '; else echo 0; fi
}

# log_tail NAME: the last few lines of a background command's output, on one line.
log_tail() {
  tail -n 3 "$T/$1.out" 2>/dev/null | tr '\n' ' ' | cut -c1-300
}

# The recipe of the scenarios that test the camera path, not detection: a threshold no pixel
# of vivid's test pattern passes, then Hough on the empty image. Under TCG the default recipe
# costs ten to thirty times its native time per frame, which would make frame rates and the
# 2 s SIGTERM limit measure the emulator. `live` sets RECIPE=default to run the real one.
RECIPE=camera_only

# camera_config FILE DEVICE FORMAT WIDTH HEIGHT FPS [EXTRA...]: writes a daemon config that
# captures from DEVICE, writes JSON lines to $T/FILE.jsonl and logs statistics every second;
# EXTRA lines go verbatim into the [camera] section (further keys, or a [camera.controls]
# table). FPS 0 leaves the rate out of the config.
camera_config() {
  _file="$1" _device="$2" _format="$3" _width="$4" _height="$5" _fps="$6"
  shift 6
  {
    echo "[camera]"
    echo "device = \"$_device\""
    echo "format = \"$_format\""
    echo "width = $_width"
    echo "height = $_height"
    [ "$_fps" = 0 ] || echo "fps = $_fps"
    for _line in "$@"; do echo "$_line"; done
    echo
    echo "[output]"
    echo "json = \"$T/$_file.jsonl\""
    echo
    echo "[pipeline]"
    echo "stats_interval_s = 1.0"
    if [ "$RECIPE" = camera_only ]; then
      echo
      echo "[recipe]"
      echo "name = \"camera_only\""
      echo "[recipe.custom.camera_only]"
      echo 'stages = [{ op = "threshold", level = 255, polarity = "bright" }, { op = "hough" }]'
    fi
  } >"$T/$_file.toml"
  note "config $T/$_file.toml: $(tr '\n' ' ' <"$T/$_file.toml")"
}

# daemon NAME: starts `honeycombd run` on $T/NAME.toml (see camera_config).
daemon() {
  start "$1" honeycombd run --config "$T/$1.toml"
}

# await_frames NAME COUNT SECONDS: waits until the daemon NAME has written COUNT JSON lines
# in all; fails the scenario, saying why, when it exits or the time runs out first.
await_frames() {
  _n=0
  _limit=$(($3 * 10))
  while [ "$_n" -lt "$_limit" ]; do
    [ "$(lines "$T/$1.jsonl")" -ge "$2" ] && return 0
    running "$1" || fail "honeycombd run exited (status $(exit_status "$1")) before $2 frames: $(log_tail "$1")"
    sleep 0.1
    _n=$((_n + 1))
  done
  fail "honeycombd run wrote $(lines "$T/$1.jsonl") of $2 JSON lines in $3 s: $(log_tail "$1")"
}

# term_ok NAME [LIMIT]: SIGTERM must end the daemon with status 0 within LIMIT seconds (the
# brief's 2 s unless given).
term_ok() {
  stop_term "$1" "${2:-2}"
  [ -n "$STOP_RC" ] || fail "honeycombd run still running ${2:-2} s after SIGTERM: $(log_tail "$1")"
  [ "$STOP_RC" = 0 ] || fail "honeycombd run exited with status $STOP_RC on SIGTERM: $(log_tail "$1")"
  note "SIGTERM: exit 0 after $STOP_SECS s"
}

# log_count NAME REGEX: lines of the daemon's log (stderr and stdout) matching REGEX (any case),
# not counting the statistics lines, which repeat the camera's state every second.
log_count() {
  grep -v 'fps in .* out' "$T/$1.out" 2>/dev/null | grep -Eic "$2" || true
}

# log_grew NAME REGEX BEFORE: status 0 when more than BEFORE log lines match REGEX.
log_grew() {
  [ "$(log_count "$1" "$2")" -gt "$3" ]
}

# Log lines the scenarios look for: a re-open of the camera, and its loss (in a log line of
# its own or as the camera state of a statistics line).
REOPEN='re-?open|retry|back-?off'
LOST='lost|disconnect|unplug|vanish|no such device'

# bad_frames NAME: the bad-frame counter of the daemon's latest statistics line (the config
# asks for one a second), empty before the first.
bad_frames() {
  grep -Eo 'bad [0-9]+' "$T/$1.out" 2>/dev/null | tail -n 1 | cut -d' ' -f2
}

# reported_lost NAME: status 0 once the log says the camera is lost.
reported_lost() {
  grep -Eiq "$LOST" "$T/$1.out" 2>/dev/null
}

# stats_seen NAME: status 0 once the daemon has logged a statistics line.
stats_seen() {
  [ -n "$(bad_frames "$1")" ]
}

# more_bad NAME BEFORE: status 0 once the bad-frame counter is above BEFORE.
more_bad() {
  _bad="$(bad_frames "$1")"
  [ -n "$_bad" ] && [ "$_bad" -gt "$2" ]
}

# streaming_daemon NAME [EXTRA...]: vivid's webcam input at 640x480 GREY, 25 fps, and a daemon
# on it (EXTRA as for camera_config) that has written a few frames.
streaming_daemon() {
  _name="$1"
  shift
  camera_config "$_name" "$CAP" GREY 640 480 25 "$@"
  set -- "$_name"
  daemon "$1"
  await_frames "$1" 3 20
}
