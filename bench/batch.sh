#!/usr/bin/env bash
# bench/batch.sh — batch throughput of `lamina run` on compatible re-targeting
# (issue 5): a source stack re-targeted onto N targets of its connectivity,
# with 1 and 2 workers, domains `source` (one factorization for all targets)
# and `target` (one per target, shared symbolic analysis). Prints meshes/s,
# triangles/s, the share of the tasks' time per stage (from the report), and
# the ratio of the run's worker time (wall x workers) to its factor + solve
# time (target of issue 5: <= 1.5), a worker's start-up time and the commit
# threads' sync time.
#
#   bench/batch.sh BUILD_DIR [N_TARGETS=32] [LEVEL=7]
#   env DATASETS="A B" DOMAINS="source target" select configurations
#
# Datasets: CGAL's fandisk (12 946 faces) decomposed into 2 levels, targets =
# its base deformed by N twists (`lamina deform --base-out`, PLY files); and
# builtin:bumpy_sphere:LEVEL (20*4^LEVEL faces; 7 = 327 680, 8 = 1.3 M)
# decomposed into 2 levels, targets = builtin:sphere:LEVEL twisted N ways,
# written once as PLY files (a dataset is files: generating an icosphere in
# the task cost more than reading it, ~5 ms against ~1.5 at level 7). Each
# configuration runs once after a warm-up run that fills the PoCL caches.
set -eu
B=$(cd "$1" && pwd); N=${2:-32}; L=${3:-7}
LAMINA=$B/jobs/lamina
W=$(mktemp -d); trap 'rm -rf "$W"' EXIT
cd "$W"
CGAL=$(ls -d "$B"/cgal-data/data/meshes 2>/dev/null || true)

echo "# lamina batch benchmark: $N targets per dataset, $(nproc) CPUs, $(date -u +%FT%TZ)"
# --- dataset A: fandisk + N twisted bases (files) ---
if [[ " ${DATASETS:-A B} " == *" A "* ]]; then
"$LAMINA" decompose "$CGAL/fandisk.off" -o A.h5 --passes 2 >/dev/null
mkdir -p A
for k in $(seq 1 "$N"); do
  "$LAMINA" deform A.h5 --twist "0,$((k * 3))" -o A/full.ply --base-out "A/t$k.ply" >/dev/null
done
rm -f A/full.ply
fi
# --- dataset B: builtin bumpy sphere ---
if [[ " ${DATASETS:-A B} " == *" B "* ]]; then
cat >mkB.json <<EOF
{"inputs": ["builtin:bumpy_sphere:$L"], "steps": [{"kind": "rebuild"}],
 "output": {"dir": "B", "pattern": "src.ply"}}
EOF
"$LAMINA" run mkB.json --quiet
"$LAMINA" decompose B/src.ply -o B.h5 --passes 2 >/dev/null
tB=$(for k in $(seq 1 "$N"); do printf '"builtin:sphere:%d@twist=%d",' "$L" "$((k * 3))"; done)
cat >mkT.json <<EOF
{"inputs": [${tB%,}], "steps": [{"kind": "rebuild"}],
 "output": {"dir": "BT", "pattern": "{stem}.ply"}}
EOF
"$LAMINA" run mkT.json --quiet
fi

job() { # name source inputs-json domain
  cat >"$1.json" <<EOF
{"inputs": [$3], "source": {"stack": "$2"},
 "steps": [{"kind": "retarget", "domain": "$4"}],
 "output": {"dir": "out-$1", "pattern": "{stem}.ply"}}
EOF
}
inA=$(for k in $(seq 1 "$N"); do printf '"A/t%d.ply",' "$k"; done); inA=${inA%,}
inB=$(for k in $(seq 1 "$N"); do printf '"BT/sphere_%d_twist_%d.ply",' "$L" "$((k * 3))"; done); inB=${inB%,}
for d in source target; do job "A-$d" A.h5 "$inA" $d; job "B-$d" B.h5 "$inB" $d; done

printf '%-10s %-7s %9s %3s %8s %8s %11s %6s %8s %7s %6s %6s %7s %6s %8s %s\n' dataset domain faces W \
  wall_s mesh/s tri/s io% kernels% factor% solve% other% start_s sync_s wall*W/fs "(<= 1.5)"
for ds in ${DATASETS:-A B}; do
  for d in ${DOMAINS:-source target}; do
    "$LAMINA" run "$ds-$d.json" --workers 2 --threads 2 --force --quiet  # warm-up
    for w in 1 2; do
      "$LAMINA" run "$ds-$d.json" --workers $w --threads 2 --force --json --report "r.jsonl" >ev.jsonl
      python3 - "$ds" "$d" "$w" <<'EOF'
import json, sys
ds, dom, w = sys.argv[1], sys.argv[2], int(sys.argv[3])
summ = [json.loads(l) for l in open("ev.jsonl")][-1]
lines = [json.loads(l) for l in open("r.jsonl")]
st = {k: sum(l["ms"][k] for l in lines) for k in ("io", "kernels", "factor", "solve", "other", "total")}
faces = lines[0]["triangles"]
fs = (st["factor"] + st["solve"]) * 1e-3
share = lambda k: 100.0 * st[k] / st["total"]
start = summ.get("startup_s", 0) / max(1, summ.get("workers", 1))
ratio = summ["wall_s"] * w / fs if fs > 0 else float("inf")
print("%-10s %-7s %9d %3d %8.2f %8.2f %11.4g %6.1f %8.1f %7.1f %6.1f %6.1f %7.3f %6.2f %8.2f %s" % (
    {"A": "fandisk", "B": "sphere"}[ds], dom, faces, w, summ["wall_s"], summ["meshes_per_s"],
    summ["triangles_per_s"], share("io"), share("kernels"), share("factor"), share("solve"),
    share("other"), start, summ.get("sync_s", 0), ratio, "met" if ratio <= 1.5 else "missed"))
EOF
    done
  done
done
echo "# shares are of the tasks' summed wall time (ms.total); start_s = a worker's start-up (mean);"
echo "# sync_s = the commit threads' time making outputs durable (beside the tasks, not in the shares);"
echo "# wall*W/fs = wall x workers / (factor + solve); issue 5's target: <= 1.5"
