#!/usr/bin/env bash
# test_slurm.sh LAMINA — a job run as a Slurm array on a real single-node
# cluster started here (tests/slurm/cluster.sh): submit through
# jobs/slurm/submit.sh --wait, then check the merged report covers every task
# exactly once, all ok, and that resubmitting one array index processes exactly
# that block again (recomputing only what is missing). LAMINA_SKIP_SLURM=1 skips (exit 77); a cluster that does not
# start fails the test with the daemons' logs.
set -euo pipefail
LAMINA=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
if [ "${LAMINA_SKIP_SLURM:-}" = 1 ]; then
  echo "test_slurm: skipped (LAMINA_SKIP_SLURM=1)"
  exit 77
fi

work=$(mktemp -d "${TMPDIR:-/tmp}/lamina-slurm.XXXXXX")
chmod 755 "$work"
cleanup() {
  "$here/cluster.sh" stop "$work/cluster" || true
  [ "${KEEP:-}" = 1 ] || rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "test_slurm: FAIL: $*" >&2
  for f in "$work"/out/slurm/*.out "$work"/rq/out/slurm/*.out "$work"/cx/out/slurm/*.out; do [ -f "$f" ] && { echo "---- $f" >&2; tail -n 20 "$f" >&2; }; done
  "$here/cluster.sh" logs "$work/cluster"
  exit 1
}
wait_lines() { # REPORT N: until the report holds N task lines (2 min at most)
  for _ in $(seq 600); do
    [ -f "$1" ] && [ "$(grep -c '"task": *[0-9]' "$1")" -ge "$2" ] && return 0
    sleep 0.2
  done
  return 1
}
wait_idle() { # until the queue is empty (5 min at most)
  for _ in $(seq 300); do
    [ -z "$(squeue -h -o %i 2>/dev/null)" ] && return 0
    sleep 1
  done
}

eval "$("$here/cluster.sh" start "$work/cluster")" || fail "the cluster did not start"
echo "test_slurm: cluster up ($SLURM_CONF)"

# 7 compatible targets in blocks of 2 => array indices 0-3 (the last block short).
cat >"$work/job.json" <<JOB
{
  "description": "Slurm integration test: re-target a decomposed bumpy sphere onto 7 targets",
  "source": {"mesh": "builtin:bumpy_sphere:3", "decompose": ["implicit:t=1", "implicit:t=4"]},
  "inputs": ["builtin:sphere:3@twist=10", "builtin:sphere:3@twist=20", "builtin:sphere:3@twist=30",
             "builtin:sphere:3@taper=0.8", "builtin:sphere:3@taper=1.2", "builtin:sphere:3@bend=40",
             "builtin:sphere:3@scale=2"],
  "steps": [{"kind": "retarget", "variants": [{"name": "full"}, {"name": "coarse", "levels": [0]}]}],
  "output": {"dir": "out", "pattern": "{stem}.{variant}.ply"},
  "block_size": 2
}
JOB
export LAMINA
"$LAMINA" validate "$work/job.json" | grep -q -- '--array=0-3' || fail "validate does not plan 4 blocks"

# An array past MaxArraySize (1001 here) is refused before anything is
# queued, with the block size that fits; so is an --array index past it.
mkdir -p "$work/big"
ins=$(for k in $(seq 1 1002); do printf '"builtin:sphere:1@twist=%d",' "$k"; done)
printf '{"inputs": [%s], "steps": [{"kind": "rebuild"}], "output": {"dir": "out"}}\n' "${ins%,}" >"$work/big/job.json"
for a in ":1001" "--array 5,993-1001:4:1001"; do
  top=${a##*:} a=${a%:*}
  rc=0
  # shellcheck disable=SC2086
  msg=$("$root/jobs/slurm/submit.sh" "$work/big/job.json" $a 2>&1) || rc=$?
  [ "$rc" = 1 ] || fail "an array past MaxArraySize ($a) gave exit $rc: $msg"
  grep -q "array index $top is past this cluster.s MaxArraySize (1001" <<<"$msg" || fail "MaxArraySize message ($a): $msg"
  grep -q '"block_size": 2 or more' <<<"$msg" || fail "no block size advice ($a): $msg"
done
[ ! -e "$work/big/out" ] && [ -z "$(squeue -h -o %i)" ] || fail "a refused array left a folder or a job"

rc=0
"$root/jobs/slurm/submit.sh" "$work/job.json" --wait -- --cpus-per-task=1 --mem-per-cpu=1G || rc=$?
[ "$rc" = 0 ] || fail "the reduce job exited with $rc"

rep="$work/out/report.jsonl"
[ -f "$rep" ] || fail "no merged report"
# one line per task (plus the once-per-run "prepare" line of the source)
n=$(grep -c '"task": *[0-9]' "$rep" || true)
[ "$n" = 7 ] || fail "merged report has $n task lines, want 7"
tasks=$(sed -n 's/.*"task": *\([0-9][0-9]*\).*/\1/p' "$rep" | sort -n | tr '\n' ' ')
[ "$tasks" = "0 1 2 3 4 5 6 " ] || fail "tasks in the merged report: $tasks"
bad=$(grep -v '"status": *"ok"' "$rep" || true)
[ -z "$bad" ] || fail "failed tasks: $bad"
for a in 0 1 2 3; do
  [ -f "$work/out/report.array-$a.jsonl" ] || fail "no report of array index $a"
done
for f in "$work"/out/sphere_3_*.full.ply "$work"/out/sphere_3_*.coarse.ply; do [ -s "$f" ] || fail "missing output $f"; done
[ "$(ls "$work"/out/sphere_3_*.ply | wc -l)" = 14 ] || fail "want 14 outputs"

# Resubmit only index 2 after removing one of its outputs: block 2 = tasks 4, 5.
rm "$work/out/sphere_3_taper_1.2.full.ply"
"$root/jobs/slurm/submit.sh" "$work/job.json" --array 2 --wait -- --cpus-per-task=1 || fail "resubmission failed"
again=$(cat "$work/out/report.array-2.jsonl")
grep -q '"task": *4' <<<"$again" || fail "index 2 did not process task 4 again"
grep -q '"task": *5' <<<"$again" || fail "index 2 did not report task 5"
[ "$(grep -c '"task": *[0-9]' <<<"$again")" = 2 ] || fail "index 2 processed other tasks: $again"
[ -s "$work/out/sphere_3_taper_1.2.full.ply" ] || fail "the removed output was not rebuilt"
# task 4 lost an output: recomputed; task 5's outputs verify: skipped
grep '"task": *4' <<<"$again" | grep -q '"skipped": *false' || fail "task 4 was not recomputed"
grep '"task": *5' <<<"$again" | grep -q '"skipped": *true' || fail "task 5 was recomputed"

# The time-limit warning: --signal=B:USR1 reaches array.sbatch, which forwards
# it; lamina finishes the task in flight and exits 75; the script requeues its
# array element, which resumes (skipping the finished tasks) when it runs again.
mkdir -p "$work/rq"
# one block of 7 tasks large enough (82k triangles, own factorization each)
# that the signal comes while tasks remain
sed -e 's/sphere:3/sphere:6/g' -e 's/"block_size": 2/"block_size": 7/' \
  -e 's/"steps": .*$/"steps": [{"kind": "retarget", "domain": "target"}],/' \
  -e 's/{variant}/{step}/' "$work/job.json" >"$work/rq/job.json"
# --wait returns after the last merge, also when the reduce job resubmits
# itself behind the requeued element
"$root/jobs/slurm/submit.sh" "$work/rq/job.json" --wait -- --cpus-per-task=1 >"$work/rq/submit.out" 2>&1 &
sub=$!
for _ in $(seq 300); do grep -q '^array ' "$work/rq/submit.out" 2>/dev/null && break; sleep 0.2; done
arr=$(sed -n 's/^array //p' "$work/rq/submit.out")
[ -n "$arr" ] || fail "submitting the requeue job: $(cat "$work/rq/submit.out")"
rep0="$work/rq/out/report.array-0.jsonl"
wait_lines "$rep0" 2 || fail "the requeue job did not start its tasks"
scancel --signal=USR1 --batch "${arr}_0" || fail "scancel --signal=USR1"
# Requeued elements wait ~2 min before they may start again; bring that to
# 5 s (restarting at once can hit the old run's revoked credential).
for _ in $(seq 100); do
  squeue -h -j "$arr" -o '%T' 2>/dev/null | grep -q PENDING && break
  sleep 0.2
done
scontrol update JobId="${arr}_0" StartTime=now+5 2>/dev/null || true
# `afterany` may fire when the element is requeued: the reduce job then finds
# it queued again and resubmits itself behind it (reduce.sbatch); either way
# the last merge must see every task.
rc=0
wait "$sub" || rc=$?
[ "$rc" = 0 ] || fail "submit.sh --wait of the requeue job exited $rc: $(cat "$work/rq/submit.out")"
[ "$(grep -c '"status": *"ok"' "$work/rq/out/report.jsonl" 2>/dev/null)" = 7 ] ||
  fail "submit.sh --wait returned before the last merge: $(cat "$work/rq/submit.out")"
echo "test_slurm: requeue job: $(tr '\n' ' ' <"$work/rq/submit.out")"
wait_idle
grep -q 'no new tasks' "$work/rq/out/slurm/${arr}_0.out" || fail "lamina did not see the forwarded signal"
scontrol show job "${arr}_0" 2>/dev/null | grep -q 'Restarts=[1-9]' || fail "the array element was not requeued"
[ "$(grep -c '"status": *"ok"' "$work/rq/out/report.jsonl")" = 7 ] || fail "requeued run: not 7 ok tasks"
grep -q '"skipped": *true' "$rep0" || fail "the requeued element recomputed every task"

# scancel sends SIGTERM to every process of the element: lamina stops, and
# the element stays cancelled (array.sbatch requeues only after a warning).
mkdir -p "$work/cx"
cp "$work/rq/job.json" "$work/cx/job.json"
ids=$("$root/jobs/slurm/submit.sh" "$work/cx/job.json" -- --cpus-per-task=1) || fail "submitting the cancel job"
arr=$(sed -n 's/^array //p' <<<"$ids")
rep0="$work/cx/out/report.array-0.jsonl"
wait_lines "$rep0" 1 || fail "the cancel job did not start its tasks"
scancel "${arr}_0" || fail "scancel"
wait_idle
info=$(scontrol show job "${arr}_0" 2>/dev/null)
grep -q 'JobState=CANCELLED' <<<"$info" || fail "the cancelled element is not CANCELLED: $(grep -o 'JobState=[A-Z_]*' <<<"$info")"
grep -q 'Restarts=0' <<<"$info" || fail "the cancelled element was requeued"
echo "test_slurm: ok (7 tasks in 4 array tasks, merged; index 2 resubmitted; USR1 -> exit 75 -> requeue -> resume; scancel stays cancelled)"
