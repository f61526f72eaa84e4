# SIGTERM ends `honeycombd record` early but whole: exit 0 within 2 s, and the recording it
# leaves is valid (replay reads every frame its index names).
. /tests/lib.sh

vivid_load
camera_config rec "$CAP" GREY 640 480 25
start rec honeycombd record --device "$CAP" --frames 100000 --out "$T/rec" --config "$T/rec.toml"
# The index holds a header line, a column line, then one line per frame.
wait_for 30 sh -c "[ \$(wc -l <'$T/rec/index.tsv' 2>/dev/null || echo 0) -ge 7 ]" ||
  fail "record wrote fewer than 5 frames in 30 s: $(log_tail rec)"
stop_term rec 2
[ -n "$STOP_RC" ] || fail "record still running 2 s after SIGTERM: $(log_tail rec)"
[ "$STOP_RC" = 0 ] || fail "record exited with status $STOP_RC on SIGTERM: $(log_tail rec)"
cat "$T/rec.out"
frames=$(($(wc -l <"$T/rec/index.tsv") - 2))
start replay honeycombd replay "$T/rec" --config "$T/rec.toml" --json "$T/replayed.jsonl"
wait_for 60 test -e "$T/replay.rc" || fail "replay of the recording did not end within 60 s"
[ "$(exit_status replay)" = 0 ] || fail "replay of the interrupted recording failed: $(log_tail replay)"
replayed="$(lines "$T/replayed.jsonl")"
[ "$replayed" = "$frames" ] || fail "the index names $frames frames, replay gave $replayed results"
pass "SIGTERM: exit 0 after $STOP_SECS s; the recording's $frames frames all replay"
