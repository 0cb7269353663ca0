#!/usr/bin/env bash
# CLI contract: exit codes (0 ok, 1 usage, 2 bad input, 3 internal), messages
# on stderr naming the input, nothing written on failure, and the rebuild
# identity reported below 1e-10.
. "$(dirname "$0")/lib.sh"
LAMINA=$1

check "no args" 1 "$LAMINA"
check "help" 0 "$LAMINA" --help
grep_in "help lists rebuild" "$T/out" "rebuild"
check "version" 0 "$LAMINA" version
check "unknown command" 1 "$LAMINA" frobnicate
ok_if "unknown command: one line" "$([ "$(wc -l <"$T/err")" = 1 ] && echo 1)"
check "version takes no arguments" 1 "$LAMINA" version bogus
# numbers as typed: no blanks before, no hex, nothing empty
check "empty demo level" 1 "$LAMINA" rebuild --demo-level '' -o "$T/n.off"
check "demo level after a blank" 1 "$LAMINA" rebuild --demo-level ' 1' -o "$T/n.off"
check "hex thread count" 1 "$LAMINA" rebuild --threads 0x2 -o "$T/n.off"
check "rebuild --help" 0 "$LAMINA" rebuild --help
grep_in "rebuild help lists --device" "$T/out" "--device"
check "info --help" 0 "$LAMINA" info --help
check "unknown option" 1 "$LAMINA" rebuild --bogus
check "bad device" 1 "$LAMINA" rebuild --device gpu
check "bad threads" 1 "$LAMINA" rebuild --threads zero
check "info missing MESH" 1 "$LAMINA" info

check "info missing file" 2 "$LAMINA" info "$T/nope.off"
grep_in "message names the file" "$T/err" "nope.off"

printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n' >"$T/bad_index.off"
check "rebuild bad index" 2 "$LAMINA" rebuild "$T/bad_index.off" -o "$T/out_bad.off"
grep_in "message names the file" "$T/err" "bad_index.off"
absent "nothing written on bad input" "$T/out_bad.off"

printf 'OFF\n3 1 0\n0 0 0\n1 0 nan\n0 1 0\n3 0 1 2\n' >"$T/nan.off"
check "info NaN" 2 "$LAMINA" info "$T/nan.off"

check "rebuild unknown output format" 1 "$LAMINA" rebuild --demo-level 1 --device c -o "$T/out.xyz"
absent "nothing written for unknown format" "$T/out.xyz"

for dev in c cl; do
  check "rebuild demo ($dev)" 0 "$LAMINA" rebuild --demo-level 3 --device "$dev" -o "$T/demo_$dev.ply"
  err=$(sed -n 's/^max vertex error \/ bbox diagonal: //p' "$T/out")
  if awk -v e="$err" 'BEGIN{exit !(e != "" && e < 1e-10)}'; then pass=$((pass+1)); else
    fail=$((fail+1)); echo "FAIL rebuild identity ($dev): error '$err'"; fi
  check "info on the rebuilt mesh ($dev)" 0 "$LAMINA" info "$T/demo_$dev.ply"
  grep_in "rebuilt sphere has genus 0 ($dev)" "$T/out" "genus: *0$"
done


# lamina runs itself again with stop signals blocked (engine/ctx.c); once its
# handlers exist they are unblocked, so Ctrl-C still stops a long command
# (130), leaving nothing written
"$LAMINA" rebuild --demo-level 7 -o "$T/sig.off" >/dev/null 2>&1 &
pid=$!
ready=""
for _ in $(seq 1 500); do
  st=$(cat "/proc/$pid/status" 2>/dev/null) || break
  cgt=$(sed -n 's/^SigCgt:\s*//p' <<<"$st") blk=$(sed -n 's/^SigBlk:\s*//p' <<<"$st")
  # SIGINT (bit 1) caught, and none of SIGHUP SIGINT SIGUSR1 SIGTERM blocked
  if [ $((16#$cgt & 2)) != 0 ] && [ $((16#$blk & 16#4203)) = 0 ]; then ready=1; break; fi
  sleep 0.01
done
ok_if "a long command's stop signals are unblocked" "$ready"
kill -INT $pid; rc=0; wait $pid || rc=$?
ok_if "Ctrl-C stops it (130)" "$([ "$rc" = 130 ] && echo 1)"
absent "nothing written after Ctrl-C" "$T/sig.off"
finish
