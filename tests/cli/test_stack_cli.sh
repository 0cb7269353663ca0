#!/usr/bin/env bash
# Stack commands as a user runs them: decompose -> info -> level edits ->
# compose on a generated mesh. Checks exit codes (0 ok, 1 usage, 2 bad input,
# 3 internal), messages naming the file, that a failed command writes nothing
# and leaves an edited stack byte-identical, and the round trip reported by
# decompose.
. "$(dirname "$0")/lib.sh"
LAMINA=$1
same() { # name file checksum-before
  if [ "$(cksum <"$2")" = "$3" ]; then pass=$((pass+1)); else
    fail=$((fail+1)); echo "FAIL $1: $2 changed"; fi
}
levels_of() { sed -n 's/^levels: //p' "$T/out"; }
D="--device c"

check "rebuild demo mesh" 0 "$LAMINA" rebuild --demo-level 3 $D -o "$T/x.off"

for c in decompose encode compose level; do
  check "$c --help" 0 "$LAMINA" "$c" --help
  grep_in "$c help lists --device" "$T/out" "--device"
done
grep_in "main help lists decompose" <("$LAMINA" --help) "decompose"

# usage errors: exit 1, nothing written
check "decompose missing -o" 1 "$LAMINA" decompose "$T/x.off"
check "decompose bad passes" 1 "$LAMINA" decompose "$T/x.off" -o "$T/a.h5" --passes 0
check "decompose bad t" 1 "$LAMINA" decompose "$T/x.off" -o "$T/a.h5" --t -1
check "decompose t past 1e4" 1 "$LAMINA" decompose "$T/x.off" -o "$T/a.h5" --t 1e19
check "decompose unknown option" 1 "$LAMINA" decompose "$T/x.off" -o "$T/a.h5" --frob
absent "nothing written on usage errors" "$T/a.h5"
# bad input: exit 2, message names the file, nothing written
check "decompose missing mesh" 2 "$LAMINA" decompose "$T/nope.off" -o "$T/a.h5" $D
grep_in "message names the mesh" "$T/err" "nope.off"
printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n' >"$T/bad.off"
check "decompose bad index" 2 "$LAMINA" decompose "$T/bad.off" -o "$T/a.h5" $D
grep_in "message names the bad mesh" "$T/err" "bad.off"
absent "nothing written on bad input" "$T/a.h5"

# decompose: the full composition is the input
check "decompose" 0 "$LAMINA" decompose "$T/x.off" -o "$T/s.h5" --passes 3 --t 1.5 $D
err=$(sed -n 's/^round trip max error \/ bbox diagonal: //p' "$T/out")
if awk -v e="$err" 'BEGIN{exit !(e != "" && e < 1e-8)}'; then pass=$((pass+1)); else
  fail=$((fail+1)); echo "FAIL decompose round trip: '$err'"; fi
check "info stack" 0 "$LAMINA" info "$T/s.h5"
grep_in "info lists 3 levels" "$T/out" "^levels: 3"
grep_in "info names the level" "$T/out" "implicit 1"
grep_in "info shows storage" "$T/out" "dense"
check "info missing stack" 2 "$LAMINA" info "$T/nope.h5"
grep_in "info message names the stack" "$T/err" "nope.h5"
printf 'not an hdf5 file' >"$T/junk.h5"
check "info junk stack" 2 "$LAMINA" info "$T/junk.h5"

# compose everything = the input; formats; a deformed base
check "compose all" 0 "$LAMINA" compose "$T/s.h5" -o "$T/all.off" $D
check "info composed mesh" 0 "$LAMINA" info "$T/all.off"
grep_in "composed sphere has genus 0" "$T/out" "genus: *0$"
check "compose vtkhdf" 0 "$LAMINA" compose "$T/s.h5" -o "$T/all.hdf" --levels 0,2 \
  --weight 1=1.8 --invert 2 --mask 0=0 $D
[ -s "$T/all.hdf" ] && pass=$((pass+1)) || { fail=$((fail+1)); echo "FAIL vtkhdf not written"; }
check "compose deformed base" 0 "$LAMINA" compose "$T/s.h5" -o "$T/def.ply" --base "$T/x.off" \
  --deform-factor linear $D
check "compose bad level" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --levels 0,9 $D
check "compose bad weight syntax" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --weight 1:2
check "compose bad deform factor" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --deform-factor big
check "compose weight out of range" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --weight 7=2 $D
check "compose unknown format" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.xyz" $D
check "compose subnormal weight" 0 "$LAMINA" compose "$T/s.h5" -o "$T/sub.off" --weight 0=1e-320 $D
check "compose incompatible base" 2 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --base "$T/bad.off" $D
grep_in "message names the base" "$T/err" "bad.off"
absent "nothing written by failed composes (off)" "$T/q.off"
absent "nothing written by failed composes (xyz)" "$T/q.xyz"

# level edits in place; failures leave the file byte-identical
check "insert" 0 "$LAMINA" level "$T/s.h5" insert 1 --name ident $D
[ "$(levels_of)" = 4 ] && pass=$((pass+1)) || { fail=$((fail+1)); echo "FAIL insert: $(levels_of) levels"; }
check "info after insert" 0 "$LAMINA" info "$T/s.h5"
grep_in "inserted level is listed" "$T/out" "ident"
check "compose with identity level" 0 "$LAMINA" compose "$T/s.h5" -o "$T/all2.off" $D
check "weight" 0 "$LAMINA" level "$T/s.h5" weight 3 2.0 $D
grep_in "weight shown" "$T/out" " 2 "
check "invert" 0 "$LAMINA" level "$T/s.h5" invert 0 $D
grep_in "inverted shown" "$T/out" "implicit 3 *yes *1 *yes"
check "invert back" 0 "$LAMINA" level "$T/s.h5" invert 0 $D
check "disable" 0 "$LAMINA" level "$T/s.h5" disable 2 $D
check "enable" 0 "$LAMINA" level "$T/s.h5" enable 2 $D
check "reorder" 0 "$LAMINA" level "$T/s.h5" reorder 0,2,1,3 $D
check "reorder back" 0 "$LAMINA" level "$T/s.h5" reorder 0,2,1,3 $D
check "remove" 0 "$LAMINA" level "$T/s.h5" remove 1 $D
[ "$(levels_of)" = 3 ] && pass=$((pass+1)) || { fail=$((fail+1)); echo "FAIL remove: $(levels_of) levels"; }
check "extract sphere" 0 "$LAMINA" level "$T/s.h5" extract 2 --sphere 0,0,1,0.5 --falloff 0.2 --name bump $D
grep_in "extracted level" "$T/out" "bump .*per-tri.*sparse"
printf '# faces\n0 1 2\n3\n' >"$T/faces.txt"
check "extract faces" 0 "$LAMINA" level "$T/s.h5" extract 0 --faces "$T/faces.txt" --at 0 $D
check "extract box" 0 "$LAMINA" level "$T/s.h5" extract 1 --box -1,-1,0,1,1,2 $D
check "sparse" 0 "$LAMINA" level "$T/s.h5" sparse 0 $D
check "dense" 0 "$LAMINA" level "$T/s.h5" dense 0 $D
check "rename" 0 "$LAMINA" level "$T/s.h5" rename 0 faces $D
check "collapse" 0 "$LAMINA" level "$T/s.h5" collapse 0 $D
n=$(levels_of)
check "compose edited stack" 0 "$LAMINA" compose "$T/s.h5" -o "$T/edited.stl" $D

before=$(cksum <"$T/s.h5")
check "remove out of range" 1 "$LAMINA" level "$T/s.h5" remove 42 $D
grep_in "message names the stack" "$T/err" "s.h5"
same "stack unchanged after a failed remove" "$T/s.h5" "$before"
check "collapse last" 1 "$LAMINA" level "$T/s.h5" collapse $((n - 1)) $D
check "reorder not a permutation" 1 "$LAMINA" level "$T/s.h5" reorder 0,0,1 $D
check "unknown operation" 1 "$LAMINA" level "$T/s.h5" frobnicate 1
check "weight missing value" 1 "$LAMINA" level "$T/s.h5" weight 1
check "extract without region" 1 "$LAMINA" level "$T/s.h5" extract 0
check "extract missing list" 2 "$LAMINA" level "$T/s.h5" extract 0 --faces "$T/nope.txt" $D
grep_in "message names the list" "$T/err" "nope.txt"
printf '0 1 x\n' >"$T/badlist.txt"
check "extract bad list" 2 "$LAMINA" level "$T/s.h5" extract 0 --vertices "$T/badlist.txt" $D
printf '0 1 999999\n' >"$T/range.txt"
check "extract ids out of range" 2 "$LAMINA" level "$T/s.h5" extract 0 --faces "$T/range.txt" $D
grep_in "the id list is named" "$T/err" "range.txt: region id 999999 (id number 3) is not a face"
printf '0 1\n' >"$T/two.txt"
check "extract vertices with no whole triangle" 1 "$LAMINA" level "$T/s.h5" extract 0 --vertices "$T/two.txt" $D
grep_in "vertex rule said" "$T/err" "a vertex list selects the triangles with all three corners listed"
check "level on missing stack" 2 "$LAMINA" level "$T/nope.h5" remove 0 $D
absent "no stack created by a failed edit" "$T/nope.h5"
same "stack unchanged after failed edits" "$T/s.h5" "$before"
[ "$(ls "$T" | grep -c '\.tmp')" = 0 ] && pass=$((pass+1)) || { fail=$((fail+1)); echo "FAIL temp files left: $(ls "$T")"; }

# base-first encoding
check "rebuild second mesh" 0 "$LAMINA" compose "$T/s.h5" -o "$T/detail.off" --weight 0=1.5 $D
check "encode" 0 "$LAMINA" encode "$T/x.off" "$T/detail.off" -o "$T/e.h5" $D
grep_in "encode makes one level" "$T/out" "^levels: 1"
check "encode incompatible" 2 "$LAMINA" encode "$T/x.off" "$T/bad.off" -o "$T/e2.h5" $D
grep_in "message names the detail" "$T/err" "bad.off"
absent "nothing written by a failed encode" "$T/e2.h5"
check "encode missing detail" 1 "$LAMINA" encode "$T/x.off" -o "$T/e2.h5"

# inputs an audit found mishandled (each once crashed, hung, or wrote over
# what it should not)
awk 'NR==2 {$2 = $2 + 1} {print} END {print "3 0 0 1"}' "$T/x.off" >"$T/rv.off"
check "decompose with a repeated-vertex face" 0 "$LAMINA" decompose "$T/rv.off" -o "$T/rv.h5" --passes 1 $D
cp "$T/x.off" "$T/keep.off"; keep=$(cksum <"$T/keep.off")
check "decompose -o not .h5" 1 "$LAMINA" decompose "$T/keep.off" -o "$T/keep.off" $D
same "decompose kept its input" "$T/keep.off" "$keep"
check "encode -o not .h5" 1 "$LAMINA" encode "$T/x.off" "$T/detail.off" -o "$T/e.ply" $D
check "deform -o = --base-out" 1 "$LAMINA" deform "$T/s.h5" --twist 0,0.3 -o "$T/a.off" --base-out "$T/./a.off" $D
check "compose -o = --base" 1 "$LAMINA" compose "$T/s.h5" -o "$T/keep.off" --base "$T/keep.off" $D
same "compose kept its base" "$T/keep.off" "$keep"
check "compose weight past 100" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --weight 1=1e300 $D
grep_in "weight range named" "$T/err" "outside \[-100, 100\]"
check "overflowing deformed base" 2 "$LAMINA" deform "$T/s.h5" --affine 1e100,0,0,0,0,1e100,0,0,0,0,1e100,0 -o "$T/q.off" $D
grep_in "overflow named" "$T/err" "deformed base is out of range"
check "affine determinant overflowing" 1 "$LAMINA" deform "$T/s.h5" --affine 1e300,0,0,0,0,1e300,0,0,0,0,1e300,0 -o "$T/q.off" $D
grep_in "determinant overflow named" "$T/err" "the linear part's determinant overflows"
printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n' >"$T/colin.off"
printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n' >"$T/tri.off"
check "encode degenerate base" 2 "$LAMINA" encode "$T/colin.off" "$T/tri.off" -o "$T/d.h5" $D
grep_in "the base's file named" "$T/err" "colin.off: the base"
check "encode all-degenerate detail" 2 "$LAMINA" encode "$T/tri.off" "$T/colin.off" -o "$T/d.h5" $D
absent "no stack from a degenerate detail" "$T/d.h5"
grep_in "a detail of zero area named" "$T/err" "colin.off: the detail has zero area everywhere"
printf 'OFF\n5 3 0\n0 0 0\n1 0 0\n0 1 0\n0 -1 0\n0 0 1\n3 0 1 2\n3 1 0 3\n3 0 1 4\n' >"$T/nm.off"
check "decompose a non-manifold mesh" 0 "$LAMINA" decompose "$T/nm.off" -o "$T/nm.h5" --passes 1 $D
grep_in "non-manifold input noted" "$T/err" "nm.off is not a clean manifold (1 non-manifold edges"
check "rebuild a clean mesh" 0 "$LAMINA" rebuild "$T/x.off" -o "$T/q.off" $D
if grep -q "clean manifold" "$T/err"; then ko_ "a clean mesh got the defects note"; else ok_; fi
check "rebuild a degenerate mesh" 2 "$LAMINA" rebuild "$T/colin.off" -o "$T/q.off" $D
grep_in "rebuild names the file" "$T/err" "colin.off: all 1 triangles are degenerate"
{ printf '\357\273\277'; cat "$T/tri.off"; } >"$T/bom.off"
check "mesh with a UTF-8 byte-order mark" 0 "$LAMINA" info "$T/bom.off"
check "compose a level twice" 1 "$LAMINA" compose "$T/s.h5" -o "$T/q.off" --levels 0,0 $D
check "rename to empty" 1 "$LAMINA" level "$T/s.h5" rename 0 "" $D
check "rename with a tab" 1 "$LAMINA" level "$T/s.h5" rename 0 "$(printf 'a\tb')" $D
check "extract an empty region" 1 "$LAMINA" level "$T/s.h5" extract 0 --sphere 100,100,100,0.1 $D
grep_in "empty region named" "$T/err" "selects no triangle"
check "id list from a device without end" 2 timeout 60 "$LAMINA" level "$T/s.h5" extract 0 --vertices /dev/zero $D
grep_in "endless list named" "$T/err" "no end: not an id list"
mkfifo "$T/ids.fifo"
check "id list from a FIFO nobody writes" 2 timeout 20 "$LAMINA" level "$T/s.h5" extract 0 --faces "$T/ids.fifo" $D
grep_in "writerless FIFO reads as empty" "$T/err" "no ids in the file"
check "recipe from a FIFO nobody writes" 1 timeout 20 "$LAMINA" decompose "$T/x.off" -o "$T/r.h5" --recipe "$T/ids.fifo" $D
check "id list from a pipe" 0 "$LAMINA" level "$T/s.h5" extract 0 --faces <(echo 1 2 3) --name piped $D
check "remove the piped level" 0 "$LAMINA" level "$T/s.h5" remove 1 $D
# two edits at once: the second waits for the first, both survive
cp "$T/s.h5" "$T/cc.h5"
"$LAMINA" level "$T/cc.h5" rename 0 first $D >/dev/null 2>&1 &
"$LAMINA" level "$T/cc.h5" weight 0 2 $D >/dev/null 2>&1 &
wait
"$LAMINA" info "$T/cc.h5" >"$T/cc.txt" 2>&1
ok_if "concurrent edits both kept" "$(grep -Eq '^ +0 +first +(yes|no) +2 ' "$T/cc.txt" && echo 1)"
check "decompose float32" 0 "$LAMINA" decompose "$T/x.off" -o "$T/f32.h5" --passes 2 --f32 $D
f32s() { h5dump -H "$1" | grep -c IEEE_F32; } # float32 datasets
n32=$(f32s "$T/f32.h5")
check "edit a float32 stack" 0 "$LAMINA" level "$T/f32.h5" rename 0 renamed $D
ok_if "an edit keeps float32 ($n32 float32 datasets)" "$([ "$n32" -gt 0 ] && [ "$(f32s "$T/f32.h5")" = "$n32" ] && echo 1)"
check "edit it to float64" 0 "$LAMINA" level "$T/f32.h5" rename 0 again --f64 $D
ok_if "--f64 stores float64" "$([ "$(f32s "$T/f32.h5")" = 0 ] && echo 1)"
check "edit it back to float32" 0 "$LAMINA" level "$T/f32.h5" rename 0 back --f32 $D
ok_if "--f32 stores float32" "$([ "$(f32s "$T/f32.h5")" = "$n32" ] && echo 1)"
mkfifo "$T/fifo.h5"
check "stack path is a FIFO" 2 timeout 20 "$LAMINA" info "$T/fifo.h5"
cp "$T/s.h5" "$T/hdr.h5"
printf '\132' | dd of="$T/hdr.h5" bs=1 seek=97 conv=notrunc status=none
check "root header corrupt" 2 "$LAMINA" compose "$T/hdr.h5" -o "$T/q.off" $D
if grep -q "infinite loop" "$T/err"; then ko_ "HDF5 printed at exit: $(head -c 200 "$T/err")"; else ok_; fi
before=$(cksum <"$T/s.h5")
(LAMINA_TEST_KILL_WRITE=after_levels:TERM "$LAMINA" level "$T/s.h5" insert 0 $D) >/dev/null 2>&1
ok_if "SIGTERM mid-write ends the process" "$([ $? = 143 ] && echo 1)"
same "stack intact after SIGTERM mid-write" "$T/s.h5" "$before"
[ "$(ls -a "$T" | grep -c '\.tmp')" = 0 ] && ok_ || ko_ "SIGTERM left a temp file: $(ls -a "$T")"

# the OpenCL device gives the same round trip
check "decompose (cl)" 0 "$LAMINA" decompose "$T/x.off" -o "$T/cl.h5" --passes 2 --device cl
err=$(sed -n 's/^round trip max error \/ bbox diagonal: //p' "$T/out")
if awk -v e="$err" 'BEGIN{exit !(e != "" && e < 1e-8)}'; then pass=$((pass+1)); else
  fail=$((fail+1)); echo "FAIL decompose round trip (cl): '$err'"; fi
check "compose (cl)" 0 "$LAMINA" compose "$T/cl.h5" -o "$T/cl.off" --weight 1=2 --device cl

finish
