#!/usr/bin/env bash
# Decomposition recipes from the command line: `decompose --help` lists the
# smoothers, --step specs and --recipe files decompose with an exact round
# trip (the paper's Dragon recipe on CGAL's ChineseDragon-10kv), region
# levels get per-triangle weights, and every class of recipe error gives its
# message and exit code with nothing written.
# usage: test_recipe_cli.sh LAMINA CGAL_MESH_DIR RECIPE_DIR
. "$(dirname "$0")/lib.sh"
LAMINA=$1 CGAL=$2 EX=$3
roundtrip_ok() { # name
  local err; err=$(sed -n 's/^round trip max error \/ bbox diagonal: //p' "$T/out")
  if awk -v e="$err" 'BEGIN{exit !(e != "" && e < 1e-8)}'; then pass=$((pass+1)); else
    fail=$((fail+1)); echo "FAIL $1 round trip: '$err'"; fi
}
D="--device c"

check "help" 0 "$LAMINA" decompose --help
for k in implicit poisson taubin bilateral membrane thinplate base geodesic sigma=1.0 \
         "mu=-0.51" "bdy=0|1" "falloff"; do
  grep_in "help lists $k" "$T/out" "$k"
done

check "demo mesh" 0 "$LAMINA" rebuild --demo-level 3 $D -o "$T/x.off"

# --step specs: smooth, membrane in a sphere, smooth with bdy
check "steps" 0 "$LAMINA" decompose "$T/x.off" -o "$T/s.h5" $D --step poisson:sigma=1.0 \
  --step "membrane:region=sphere:0,0,1,0.5,falloff=0.1" --step poisson:sigma=3.0,bdy=1 \
  --step taubin:iterations=5 --step "thinplate:region=geodesic:0,0.6" --step bilateral
grep_in "steps printed" "$T/out" "^steps: 6"
grep_in "six levels" "$T/out" "^levels: 6"
grep_in "membrane level named" "$T/out" "membrane 2 .*per-tri"
grep_in "thinplate level named" "$T/out" "thinplate 5 .*per-tri"
roundtrip_ok "steps"

# the Dragon recipe of the paper's Table 1 on a real mesh
if [ -r "$CGAL/ChineseDragon-10kv.off" ]; then
  check "dragon recipe" 0 "$LAMINA" decompose "$CGAL/ChineseDragon-10kv.off" -o "$T/d.h5" \
    --recipe "$EX/dragon.recipe.json"
  grep_in "dragon six levels" "$T/out" "^levels: 6"
  grep_in "dragon membrane" "$T/out" "membrane crest .*per-tri .*sparse"
  grep_in "dragon smooth 6 bdy" "$T/out" "smooth 6.0 bdy"
  roundtrip_ok "dragon"
else
  echo "skipping the dragon recipe: $CGAL/ChineseDragon-10kv.off missing"
fi

# recipe paths are relative to the recipe's folder; a base step and a spec
# string inside a recipe file
mkdir -p "$T/sub"; cp "$T/x.off" "$T/sub/b.off"
printf '{"steps": ["implicit:t=2", {"smoother": "base", "file": "b.off", "name": "given base"}]}\n' >"$T/sub/r.json"
check "relative base file" 0 "$LAMINA" decompose "$T/x.off" -o "$T/r.h5" $D --recipe "$T/sub/r.json"
grep_in "base level named" "$T/out" "given base"
roundtrip_ok "base step"

# errors: usage (1) with the message naming the step, nothing written
check "unknown smoother" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step smoth:sigma=1
grep_in "unknown smoother named" "$T/err" "step 1 'smoth:sigma=1': unknown smoother 'smoth'"
check "unknown key" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step poisson --step taubin:sigma=2
grep_in "unknown key named" "$T/err" "step 2 'taubin:sigma=2': unknown key 'sigma' for taubin"
check "bad number" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step poisson:sigma=abc
grep_in "bad number named" "$T/err" "sigma=abc is not a finite number"
check "bad range" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step poisson:sigma=-1
grep_in "bad range named" "$T/err" "sigma -1 must be in"
check "bad bdy" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step implicit:bdy=2
grep_in "bad bdy named" "$T/err" "bdy must be 0 or 1"
check "bad region" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step membrane:region=cone:1
grep_in "bad region named" "$T/err" "bad region 'cone:1'"
check "missing id list" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step membrane:region=faces:$T/none.txt
grep_in "missing id list named" "$T/err" "cannot read id list .*none.txt"
check "base without file" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step base
grep_in "base without file named" "$T/err" "a base step needs file=MESH"
check "taubin lambda mu" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step taubin:mu=-0.2
grep_in "taubin message" "$T/err" "taubin needs 0 < lambda < 1"
check "steps and passes" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --step poisson --passes 2
grep_in "exclusive message" "$T/err" "exclude each other"
printf '{"steps": [\n  {"smoother": "poisson", "sigma": 1.0,}\n]}\n' >"$T/syn.json"
check "json syntax" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --recipe "$T/syn.json"
grep_in "json line and column" "$T/err" "syn.json:2:"
printf '{"steps": [{"smoother": "poisson", "sigmaa": 1.0}]}\n' >"$T/key.json"
check "json unknown key" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --recipe "$T/key.json"
grep_in "json key path" "$T/err" "key.json: steps\[0\]: unknown key 'sigmaa' for poisson"
printf '{"steps": [{"smoother": "poisson", "sigma": "big"}]}\n' >"$T/type.json"
check "json wrong type" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --recipe "$T/type.json"
grep_in "json type message" "$T/err" "steps\[0\].sigma: must be a number"
printf '{"stepz": []}\n' >"$T/top.json"
check "json top key" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --recipe "$T/top.json"
grep_in "json top message" "$T/err" "unknown top-level key 'stepz'"
check "json missing file" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" --recipe "$T/nope.json"
grep_in "json missing message" "$T/err" "nope.json"
# run-time refusals: membrane on a closed mesh without region (exit 1), a
# base of another connectivity (exit 2)
check "closed membrane" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step membrane
grep_in "closed membrane message" "$T/err" "no fixed vertex (a closed surface and no region)"
check "membrane region covering all" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step "membrane:region=sphere:0,0,0,100"
grep_in "covering region message" "$T/err" "a closed surface the region covers whole"
printf '0 1\n2 99999999\n' >"$T/far.txt"
check "region id out of range" 2 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step "implicit:region=faces:$T/far.txt"
grep_in "id list named" "$T/err" "far.txt: region id 99999999 (id number 4)"
printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n' >"$T/tri.off"
check "base mismatch" 2 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step poisson --step "base:file=$T/tri.off"
grep_in "base mismatch message" "$T/err" "step 2: base has 3 vertices"
awk 'NR == 2 { nv = $1 } NR > 2 && NR <= 2 + nv { print 0, 0, 0; next } { print }' "$T/x.off" >"$T/zero.off"
check "given base of no area" 2 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step poisson --step "base:file=$T/zero.off"
grep_in "given base blamed" "$T/err" "the given base has no area"
check "empty region" 1 "$LAMINA" decompose "$T/x.off" -o "$T/e.h5" $D --step "membrane:region=sphere:9,9,9,0.1"
grep_in "empty region message" "$T/err" "step 1 (membrane): its region holds 0 of"
absent "nothing written on errors" "$T/e.h5"

finish
