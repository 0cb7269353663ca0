#!/usr/bin/env bash
# `lamina deform` as a user runs it, on a stack decomposed from a generated
# mesh: a handle edit (handle vertices translated exactly, fixed ones kept),
# global rigid maps and a uniform scale giving the rigidly moved / scaled
# detailed surface, warps, outputs, and bad options (exit 1 or 2, a message
# naming the option or file, nothing written).
. "$(dirname "$0")/lib.sh"
LAMINA=$1
# max |A(b) - a| over vertices of two OFF files with the same connectivity,
# relative to a's bounding-box diagonal; A = 3x4 matrix (row-major, 12 args)
off_maxdiff() { # a.off b.off m00 ... m23
  awk -v M="$3 $4 $5 $6 $7 $8 $9 ${10} ${11} ${12} ${13} ${14}" '
    function abs(x) { return x < 0 ? -x : x }
    BEGIN { split(M, m, " ") }
    FNR == 1 { file++; next }                       # "OFF"
    FNR == 2 { split($0, h, " "); nv = h[1]; next }
    FNR - 2 > nv { next }
    file == 1 { i = FNR - 3; ax[i] = $1; ay[i] = $2; az[i] = $3
      for (k = 1; k <= 3; k++) { if (i == 0 || $k < lo[k]) lo[k] = $k; if (i == 0 || $k > hi[k]) hi[k] = $k } }
    file == 2 { i = FNR - 3
      x = m[1]*$1 + m[2]*$2 + m[3]*$3 + m[4]; y = m[5]*$1 + m[6]*$2 + m[7]*$3 + m[8]
      z = m[9]*$1 + m[10]*$2 + m[11]*$3 + m[12]
      d = abs(x - ax[i]) + abs(y - ay[i]) + abs(z - az[i]); if (d > e) e = d }
    END { dg = sqrt((hi[1]-lo[1])^2 + (hi[2]-lo[2])^2 + (hi[3]-lo[3])^2); printf "%.3e\n", e / dg }' "$1" "$2"
}
lt() { awk -v a="$1" -v b="$2" 'BEGIN { print (a != "" && a + 0 < b + 0) ? 1 : 0 }'; }
D="--device c"
I="1,0,0,0,0,1,0,0,0,0,1,0"

check "deform --help" 0 "$LAMINA" deform --help
for o in --handle --fixed --translate --rotate --scale --matrix --method --affine --taper \
         --twist --bend --axis --deform-factor --levels --base-out -o --device; do
  grep_in "help lists $o" "$T/out" "^ *$o"
done
grep_in "main help lists deform" <("$LAMINA" --help) "deform STACK"

check "rebuild demo mesh" 0 "$LAMINA" rebuild --demo-level 3 $D -o "$T/x.off"
check "decompose" 0 "$LAMINA" decompose "$T/x.off" -o "$T/s.h5" --passes 2 $D
check "compose original" 0 "$LAMINA" compose "$T/s.h5" -o "$T/all.off" $D
# the identity map writes the stack's own base
check "identity affine" 0 "$LAMINA" deform "$T/s.h5" --affine $I -o "$T/id.off" --base-out "$T/base.off" $D
ok_if "identity affine gives the composition" "$(lt "$(off_maxdiff "$T/all.off" "$T/id.off" 1 0 0 0 0 1 0 0 0 0 1 0)" 1e-12)"

# handle edit: handle vertices move by exactly the translation, fixed ones stay
for m in harmonic biharmonic; do
  check "handle translate ($m)" 0 "$LAMINA" deform "$T/s.h5" --handle sphere:0,0,1,0.4 \
    --fixed sphere:0,0,-1,0.6 --translate 0,0.1,0.3 --method $m -o "$T/h.off" --base-out "$T/hb.off" $D
  grep_in "handle line ($m)" "$T/out" "^handle: .*($m)"
  nh=$(sed -n 's/^handle: \([0-9]*\) vertices, fixed: \([0-9]*\).*/\1/p' "$T/out")
  nf=$(sed -n 's/^handle: \([0-9]*\) vertices, fixed: \([0-9]*\).*/\2/p' "$T/out")
  counts=$(awk 'FNR == 1 { f++; next } FNR == 2 { split($0, h, " "); nv = h[1]; next } FNR - 2 > nv { next }
    f == 1 { b[FNR] = $0; next }
    { split(b[FNR], p, " "); dx = $1 - p[1]; dy = $2 - p[2] - 0.1; dz = $3 - p[3] - 0.3
      if (dx*dx + dy*dy + dz*dz < 1e-24) mv++
      if ($1 == p[1] && $2 == p[2] && $3 == p[3]) st++ }
    END { print mv + 0, st + 0 }' "$T/base.off" "$T/hb.off")
  ok_if "handle moved / fixed kept ($m: $nh $nf vs $counts)" \
    "$(awk -v c="$counts" -v h="$nh" -v f="$nf" 'BEGIN { split(c, a, " "); print (h > 10 && f > 10 && a[1] >= h && a[2] >= f && a[1] + a[2] < 642) ? 1 : 0 }')"
done
grep_in "residual printed" "$T/out" "^solver residual: "
grep_in "handle solve timings printed" "$T/out" "^handle solve: factor"

# a global rigid map moves the rebuilt surface rigidly, with every deform factor
R="0.8660254037844387,-0.5,0,0.3,0.5,0.8660254037844387,0,-1.2,0,0,1,2.5"
for f in area none linear; do
  check "rigid affine ($f)" 0 "$LAMINA" deform "$T/s.h5" --affine "$R" --deform-factor $f -o "$T/r.off" $D
  e=$(off_maxdiff "$T/r.off" "$T/all.off" $(echo "$R" | tr , ' '))
  ok_if "rigid affine ($f) moves the result rigidly: $e" "$(lt "$e" 1e-9)"
done
# uniform scale with area / linear scales the result; the handle path with the
# handle = everything and a rigid rotation gives the same
for f in area linear; do
  check "scale ($f)" 0 "$LAMINA" deform "$T/s.h5" --affine 2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1 --deform-factor $f -o "$T/sc.off" $D
  e=$(off_maxdiff "$T/sc.off" "$T/all.off" 2 0 0 0 0 2 0 0 0 0 2 0)
  ok_if "uniform scale ($f) scales the result: $e" "$(lt "$e" 1e-9)"
done
check "handle everything, rotate" 0 "$LAMINA" deform "$T/s.h5" --handle box:-9,-9,-9,9,9,9 \
  --rotate 90,0,0,1,0,0,0 -o "$T/hr.off" $D
e=$(off_maxdiff "$T/hr.off" "$T/all.off" 0 -1 0 0 1 0 0 0 0 0 1 0)
ok_if "handle = every vertex, rotation: rigid result: $e" "$(lt "$e" 1e-9)"

# warps, level selection, VTKHDF
check "taper + twist" 0 "$LAMINA" deform "$T/s.h5" --taper 0.5,1.5 --twist 0,90,z -o "$T/tt.ply" $D
grep_in "taper axis printed" "$T/out" "^taper axis: z"
check "bend" 0 "$LAMINA" deform "$T/s.h5" --bend 60 --axis x --levels 0 -o "$T/bend.hdf" $D
grep_in "bend axis printed" "$T/out" "^bend axis: x"
[ -s "$T/bend.hdf" ] && pass=$((pass+1)) || { fail=$((fail+1)); echo "FAIL bend.hdf not written"; }
printf '0 1 2 3 4 5\n' >"$T/fids.txt"
check "handle from a face list" 0 "$LAMINA" deform "$T/s.h5" --handle faces:"$T/fids.txt" \
  --scale 1.2 -o "$T/vl.off" $D

# bad options: exit 1 (usage) or 2 (input), a message naming it, nothing written
bad() { # name exit pattern args...
  local name=$1 want=$2 pat=$3; shift 3
  check "$name" "$want" "$LAMINA" deform "$@" $D
  grep_in "$name: message" "$T/err" "$pat"
}
S="$T/s.h5"; Q="$T/q.off"
bad "translate without handle" 1 "give --handle" "$S" --translate 0,0,1 -o "$Q"
bad "handle without transform" 1 "needs a transform" "$S" --handle sphere:0,0,1,0.4 -o "$Q"
bad "fixed without handle" 1 "\-\-fixed needs a --handle" "$S" --fixed sphere:0,0,1,0.4 --bend 10 -o "$Q"
bad "nothing to do" 1 "nothing to deform" "$S" -o "$Q"
bad "short translate" 1 "\-\-translate needs x,y,z" "$S" --handle sphere:0,0,1,0.4 --translate 1,2 -o "$Q"
bad "translate out of range" 1 "beyond the coordinates lamina computes in" "$S" --handle sphere:0,0,1,0.4 --translate 1e308,0,0 -o "$Q"
bad "zero rotation axis" 1 "\-\-rotate: the axis" "$S" --handle sphere:0,0,1,0.4 --rotate 10,0,0,0 -o "$Q"
bad "negative scale" 1 "\-\-scale: S" "$S" --handle sphere:0,0,1,0.4 --scale -1 -o "$Q"
bad "reflection matrix" 1 "\-\-matrix: the linear part has determinant" "$S" --handle sphere:0,0,1,0.4 \
  --matrix -1,0,0,0,0,1,0,0,0,0,1,0 -o "$Q"
bad "bad 4x4 last row" 1 "\-\-affine: the last row" "$S" --affine 1,0,0,0,0,1,0,0,0,0,1,0,0,0,1,1 -o "$Q"
bad "matrix with translate" 1 "\-\-matrix cannot be combined" "$S" --handle sphere:0,0,1,0.4 \
  --matrix $I --translate 1,0,0 -o "$Q"
bad "bad method" 1 "\-\-method needs" "$S" --handle sphere:0,0,1,0.4 --translate 0,0,1 --method cubic -o "$Q"
bad "method without handle" 1 "\-\-method applies" "$S" --bend 10 --method harmonic -o "$Q"
bad "taper scale 0" 1 "\-\-taper: scales" "$S" --taper 0,1 -o "$Q"
bad "bend not a number" 1 "\-\-bend needs" "$S" --bend x -o "$Q"
bad "bad axis" 1 "\-\-axis needs" "$S" --bend 10 --axis w -o "$Q"
bad "axis without warp" 1 "\-\-axis sets" "$S" --affine $I --axis x -o "$Q"
bad "twist twice" 1 "\-\-twist given twice" "$S" --twist 0,10 --twist 0,20 -o "$Q"
bad "bad region" 1 "\-\-handle: bad region" "$S" --handle cube:1 --translate 0,0,1 -o "$Q"
bad "unknown option" 1 "unknown option '--frob'" "$S" --frob 1 -o "$Q"
check "missing value" 1 "$LAMINA" deform "$S" -o "$Q" --bend
grep_in "missing value: message" "$T/err" "\-\-bend needs a value"
bad "missing -o" 1 "missing -o" "$S" --bend 10
bad "bad deform factor" 1 "\-\-deform-factor" "$S" --bend 10 --deform-factor big -o "$Q"
bad "level out of range" 1 "level 9 out of range" "$S" --bend 10 --levels 9 -o "$Q"
bad "empty handle" 1 "selects no triangle" "$S" --handle sphere:9,9,9,0.1 --translate 0,0,1 -o "$Q"
printf '0 1\n' >"$T/two.txt"
bad "vertex list with no whole triangle" 1 "no triangle has all three corners among the 2 listed" "$S" --handle vertices:"$T/two.txt" --translate 0,0,1 -o "$Q"
bad "missing vertex list" 2 "nope.txt" "$S" --handle vertices:"$T/nope.txt" --translate 0,0,1 -o "$Q"
bad "missing stack" 2 "nope.h5" "$T/nope.h5" --bend 10 -o "$Q"
bad "unknown output format" 1 "q.xyz" "$S" --bend 10 -o "$T/q.xyz"
bad "unknown base-out format" 1 "b.xyz" "$S" --bend 10 -o "$Q" --base-out "$T/b.xyz"
absent "nothing written (off)" "$Q"
absent "nothing written (xyz)" "$T/q.xyz"
absent "nothing written (base xyz)" "$T/b.xyz"
ok_if "no temp files left" "$([ "$(ls "$T" | grep -c '\.tmp')" = 0 ] && echo 1)"

finish
