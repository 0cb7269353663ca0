#!/bin/sh
# make_variants.sh BUILD_DIR — the inputs of retarget_dataset.json: CGAL's
# elephant decomposed into a stack (variants/elephant.h5) and eight compatible
# targets, its base twisted and bent by `lamina deform --base-out`.
set -eu
build=${1:?usage: make_variants.sh BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
lamina="$build/jobs/lamina"
mesh="$build/cgal-data/data/meshes/elephant.off"
out="$here/variants"
mkdir -p "$out"
"$lamina" decompose "$mesh" -o "$out/elephant.h5" --passes 2 >/dev/null
k=0
for warp in "--twist 0,20" "--twist 0,45" "--twist 0,90" "--bend 30" "--bend 60" \
            "--taper 1,0.7" "--taper 1,1.4" "--twist 0,45 --bend 30"; do
  # shellcheck disable=SC2086
  "$lamina" deform "$out/elephant.h5" $warp -o "$out/tmp.ply" --base-out "$out/elephant_$k.off" >/dev/null
  k=$((k + 1))
done
rm -f "$out/tmp.ply"
echo "wrote $out/elephant.h5 and $k targets"
