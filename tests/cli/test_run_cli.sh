#!/usr/bin/env bash
# `lamina run / validate / report merge` end to end on a real job: a source
# stack re-targeted onto compatible targets, with a corrupt input and an
# incompatible one among them. Checks the exit codes, the report lines, that
# a failing task leaves the others' outputs, that a run killed with SIGKILL
# resumes to outputs identical to an uninterrupted run, shards + merge, and
# a Slurm array index.
. "$(dirname "$0")/lib.sh"
LAMINA=$1
unset SLURM_ARRAY_TASK_ID SLURM_ARRAY_TASK_MIN SLURM_ARRAY_TASK_COUNT
lines() { grep -c . "$1" 2>/dev/null || echo 0; }
count() { grep -c -- "$2" "$1" 2>/dev/null || echo 0; } # file pattern

cd "$T" || exit 1
check "run --help" 0 "$LAMINA" run --help
grep_in "help documents the requeue code" "$T/out" "75 interrupted"
check "run without JOB" 1 "$LAMINA" run
check "run bad --shard" 1 "$LAMINA" run job.json --shard 2/2
check "run --shard with a sign" 1 "$LAMINA" run job.json --shard +1/2
check "report without merge" 1 "$LAMINA" report
printf '{"inputs": ["a.off"],\n "steps": [}\n' >bad.json
check "validate bad syntax" 2 "$LAMINA" validate bad.json
grep_in "syntax error has line:column" "$T/err" "bad.json:2:"
check "run bad job" 2 "$LAMINA" run bad.json

# The source: a rebuilt bumpy sphere decomposed into two levels.
cat >mk.json <<'EOF'
{"inputs": ["builtin:bumpy_sphere:3"], "steps": [{"kind": "rebuild"}],
 "output": {"dir": "src", "pattern": "src.off"}}
EOF
check "make the source mesh" 0 "$LAMINA" run mk.json --quiet
check "decompose the source" 0 "$LAMINA" decompose src/src.off -o src.h5 --passes 2
printf 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n' >corrupt.off
cat >job.json <<'EOF'
{"inputs": ["builtin:sphere:3@twist=10", "builtin:sphere:3@twist=20", "corrupt.off",
            "builtin:sphere:3@taper=0.8", "builtin:sphere:2", "builtin:sphere:3@bend=30",
            "builtin:sphere:3@scale=2", "builtin:sphere:3"],
 "source": {"stack": "src.h5"},
 "steps": [{"kind": "retarget", "variants": [{"name": "full"}, {"name": "coarse", "levels": [0]}]}],
 "output": {"dir": "res", "pattern": "{stem}.{variant}.ply"}, "block_size": 2}
EOF
check "validate" 0 "$LAMINA" validate job.json
{ printf '\357\273\277'; cat job.json; } >bom.json
check "job with a UTF-8 byte-order mark" 0 "$LAMINA" validate bom.json
grep_in "validate counts blocks" "$T/out" "8 tasks, 4 blocks of 2"
check "dry run" 0 "$LAMINA" run job.json --dry-run --threads 2
grep_in "dry run shows the pool" "$T/out" "2 workers x 1 threads"
ok "dry run wrote nothing" test ! -e res
check "dry run, more threads than CPUs" 0 "$LAMINA" run job.json --dry-run --threads 4096
grep_in "more threads than CPUs are named" "$T/err" "more than the"
check "OMP_NUM_THREADS as a list" 0 env OMP_NUM_THREADS=1,2 "$LAMINA" run job.json --dry-run
grep_in "a list counts by its first entry" "$T/out" "(of 1; 1 CPUs granted)"
if grep -q "not a positive count" "$T/err"; then ko_ "OMP_NUM_THREADS=1,2 got a note"; else ok_; fi
check "dry run of an empty shard" 0 "$LAMINA" run job.json --dry-run --shard 0/8
grep_in "empty shard said" "$T/out" "shard 0/8: no tasks: the job has 4 blocks"

# A full run: 2 failures, 6 ok; the failures don't stop the others.
check "run: some tasks fail" 4 "$LAMINA" run job.json --workers 2 --threads 2
R=res/report.jsonl
ok "one report line per task" [ "$(lines $R)" = 8 ]
ok "6 ok lines" [ "$(count $R '"status":"ok"')" = 6 ]
grep_in "corrupt input's error" "$R" 'corrupt.off:6: face 0 uses vertex 7'
grep_in "incompatible target's error" "$R" 'not compatible with the source stack'
grep_in "error on stderr" "$T/err" 'task 4: builtin:sphere:2'
grep_in "summary" "$T/out" "6 ok, 2 failed"
ok "the ok tasks' outputs exist" [ "$(ls res/*.ply | wc -l)" = 12 ]
ok "no output of a failed task" test ! -e res/corrupt.full.ply
mkdir ref && cp res/*.ply ref/

# Rerun: finished tasks are skipped, only the failed ones run again.
check "rerun" 4 "$LAMINA" run job.json --workers 2
ok "rerun skips the 6 finished" [ "$(count $R '"skipped":true')" = 6 ]
grep_in "rerun summary" "$T/out" "0 ok, 2 failed, 6 skipped"

# SIGKILL mid-run, then resume: outputs identical to an uninterrupted run
# (120 small targets on one worker, so the run is still going when killed).
targets=$(for k in $(seq 1 120); do printf '"builtin:sphere:3@twist=%d", ' "$k"; done)
cat >kill.json <<EOF
{"inputs": [${targets%, }], "source": {"stack": "src.h5"}, "steps": [{"kind": "retarget"}],
 "output": {"dir": "kout", "pattern": "{stem}.ply"}}
EOF
check "uninterrupted run" 0 "$LAMINA" run kill.json --workers 1 --threads 1 --quiet
mkdir kref && cp kout/*.ply kref/ && rm -rf kout
"$LAMINA" run kill.json --workers 1 --threads 1 --quiet >/dev/null 2>&1 &
pid=$!
shopt -s nullglob
for _ in $(seq 1 3000); do
  recs=(kout/.lamina/tasks/*.json)
  [ ${#recs[@]} -ge 3 ] && break
  sleep 0.01
done
# meanwhile: lamina runs itself again with a short OpenMP spin (jobs/main.c),
# under its own name, keeping a user's setting
spin=${GOMP_SPINCOUNT-3000}  # the user's, even empty
[ -z "${GOMP_SPINCOUNT+x}" ] && [ -n "${OMP_WAIT_POLICY+x}" ] && spin=""
envof() { tr '\0' '\n' <"/proc/$pid/environ" | sed -n 's/^GOMP_SPINCOUNT=//p'; }
ok "the run has GOMP_SPINCOUNT='$spin'" [ "$(envof)" = "$spin" ]
ok "the run keeps its name" [ "$(cat /proc/$pid/comm)" = lamina ]
kill -KILL $pid; wait $pid 2>/dev/null
# its worker dies with it (PR_SET_PDEATHSIG) but may finish a system call
# first: count the records once no process of that run is left
for _ in $(seq 1 500); do pgrep -f "run kill.json --workers 1" >/dev/null || break; sleep 0.01; done
done_before=$(ls kout/.lamina/tasks/*.json 2>/dev/null | wc -l)
ok "killed before the end ($done_before of 120 done)" [ "$done_before" -ge 3 -a "$done_before" -lt 120 ]
check "resume after SIGKILL" 0 "$LAMINA" run kill.json --workers 2 --threads 2
ok "resume skipped what was done" [ "$(count kout/report.jsonl '"skipped":true')" = "$done_before" ]
ok "resume computed the rest" [ "$(count kout/report.jsonl '"skipped":false')" = $((120 - done_before)) ]
same=1
for f in kref/*.ply; do cmp -s "$f" "kout/$(basename "$f")" || { same=0; echo "  differs: $f"; }; done
ok "resumed outputs identical to the uninterrupted run" [ $same = 1 ]
ok "the killed run's temporary files are gone" [ "$(ls -A kout | grep -c '\.tmp-')" = 0 ]

# Under nohup (SIGHUP ignored), a hangup leaves the run going: it finishes
# every task (a SIGHUP stops a run cleanly otherwise, exit 75)
targets=$(for k in $(seq 1 30); do printf '"builtin:sphere:3@twist=%d", ' "$k"; done)
cat >hup.json <<EOF
{"inputs": [${targets%, }], "source": {"stack": "src.h5"}, "steps": [{"kind": "retarget"}],
 "output": {"dir": "hout", "pattern": "{stem}.ply"}}
EOF
(trap '' HUP; exec "$LAMINA" run hup.json --workers 1 --threads 1 --quiet) >/dev/null 2>&1 &
pid=$!
for _ in $(seq 1 3000); do
  recs=(hout/.lamina/tasks/*.json)
  [ ${#recs[@]} -ge 2 ] && break
  sleep 0.01
done
kill -HUP $pid; rc=0; wait $pid || rc=$?
ok "a run under nohup outlives a hangup (exit $rc)" [ "$rc" = 0 ]
ok "  and finishes every task" [ "$(count hout/report.jsonl '"status":"ok"')" = 30 ]

# Shards and merge.
check "shard 0/2" 4 "$LAMINA" run job.json --shard 0/2 --quiet  # tasks 0-3: 2 fails again
check "shard 1/2" 4 "$LAMINA" run job.json --shard 1/2 --quiet --force
ok "shard reports are named" test -e res/report.shard-0-of-2.jsonl -a -e res/report.shard-1-of-2.jsonl
ok "shard 0 has tasks 0-3" [ "$(lines res/report.shard-0-of-2.jsonl)" = 4 ]
check "merge" 4 "$LAMINA" report merge merged.jsonl res/report.shard-0-of-2.jsonl res/report.shard-1-of-2.jsonl res/report.jsonl
ok "merged: one line per task" [ "$(lines merged.jsonl)" = 8 ]
grep_in "merged summary" "$T/out" "of 8"
# Lines of another job are refused.
sed 's/"job":"[0-9a-f]*"/"job":"00"/' res/report.shard-0-of-2.jsonl >other.jsonl
check "merge refuses another job's lines" 2 "$LAMINA" report merge m2.jsonl res/report.jsonl other.jsonl
grep_in "merge names the file and line" "$T/err" "other.jsonl:1: comes from another job"
ok "refused merge wrote nothing" test ! -e m2.jsonl
check "merge of nothing" 2 "$LAMINA" report merge m2.jsonl /dev/null
check "merge of a folder" 2 "$LAMINA" report merge m2.jsonl res
sed 's/"ntasks":8/"ntasks":9/' res/report.shard-1-of-2.jsonl >mixed.jsonl
check "merge refuses mixed task counts" 2 "$LAMINA" report merge m2.jsonl res/report.shard-0-of-2.jsonl mixed.jsonl
grep_in "mixed counts named" "$T/err" "mixed.jsonl:1: \"ntasks\" differs"
ok "refused merges wrote nothing" test ! -e m2.jsonl
# numbers a merge sums, and task ids, must be what a run writes
sed '1s/"triangles":[0-9]*/"triangles":9000000000000000000/' res/report.shard-1-of-2.jsonl >big.jsonl
check "merge refuses a huge triangle count" 2 "$LAMINA" report merge m2.jsonl big.jsonl
grep_in "huge count named" "$T/err" "big.jsonl:1: \"triangles\" is not a count"
sed '1s/"task":[0-9]*/"task":"whatever"/' res/report.shard-1-of-2.jsonl >tname.jsonl
check "merge refuses a task that is no index" 2 "$LAMINA" report merge m2.jsonl tname.jsonl
sed '1s/"total":[0-9.e+-]*/"total":-5/' res/report.shard-1-of-2.jsonl >neg.jsonl
check "merge refuses a negative time" 2 "$LAMINA" report merge m2.jsonl neg.jsonl
{ head -n 1 res/report.shard-1-of-2.jsonl | tr -d '\n'; printf '\0junk\n'; } >nul.jsonl
check "merge refuses a NUL byte" 2 "$LAMINA" report merge m2.jsonl nul.jsonl
grep_in "NUL named" "$T/err" "nul.jsonl:1: holds a NUL byte"
ok "refused merges wrote nothing" test ! -e m2.jsonl
head -c -20 res/report.shard-1-of-2.jsonl >cut.jsonl  # a last line cut by a kill
check "merge ignores a cut last line" 4 "$LAMINA" report merge m3.jsonl res/report.shard-0-of-2.jsonl cut.jsonl
# one run at a time per report: a second run of the same shard is refused
flock res/report.jsonl sleep 4 & lk=$!
sleep 0.5
check "a second run of the same shard" 2 "$LAMINA" run job.json --quiet
grep_in "second run named" "$T/err" "another lamina run writes this report"
wait $lk
# --report never overwrites the job, an input or an output
jb=$(cksum <job.json)
check "report over the job file" 1 "$LAMINA" run job.json --report job.json --quiet
ok "job file kept" [ "$(cksum <job.json)" = "$jb" ]

# A task's warning (a degenerate triangle dropped) reaches its report line.
printf 'OFF\n5 2 0\n0 0 0\n1 0 0\n0 1 0\n2 0 0\n3 0 0\n3 0 1 2\n3 1 3 4\n' >part.off
cat >warn.json <<'EOF'
{"inputs": ["part.off"], "steps": [{"kind": "rebuild"}], "output": {"dir": "warn", "pattern": "{stem}.ply"}}
EOF
check "run with a warning" 0 "$LAMINA" run warn.json --quiet
grep_in "warning in the report" warn/report.jsonl '"warning":"[^"]*part.off: 1 of 2 triangles dropped'

# Files a run reads are never written over: through a symbolic link to the
# input's folder, an encode base, the source mesh.
mkdir -p lk && cp src/src.off lk/m.off && ln -sfn lk lklink
cat >lk.json <<'EOF'
{"inputs": ["lk/m.off"], "steps": [{"kind": "rebuild"}], "output": {"dir": "lklink", "pattern": "{stem}.off"}}
EOF
check "output over an input through a link" 2 "$LAMINA" validate lk.json
grep_in "link overwrite named" "$T/err" "would overwrite the input"
cat >lkb.json <<'EOF'
{"inputs": ["lk/m.off"], "steps": [{"kind": "encode", "base": "src/src.off"}, {"kind": "compose"}],
 "output": {"dir": "src", "pattern": "src.off"}}
EOF
check "output over an encode base" 2 "$LAMINA" validate lkb.json
grep_in "base overwrite named" "$T/err" "a file a task reads '.*src/src.off' would be overwritten"
# Resume notices an edited input and a lost prepare output.
cat >rs.json <<'EOF'
{"source": {"mesh": "src/src.off", "decompose": ["implicit:t=1"]},
 "inputs": ["builtin:sphere:3@taper=0.6", "lk/m.off"], "steps": [{"kind": "retarget"}],
 "output": {"dir": "rs"}}
EOF
check "resume: first run" 0 "$LAMINA" run rs.json --quiet
sum1=$(md5sum rs/source.h5)
check "resume: nothing to do" 0 "$LAMINA" run rs.json --json
grep_in "resume skips both" "$T/out" '"skipped":2'
awk 'NR > 2 && NF == 3 {$1 *= 2} 1' lk/m.off >lk/m2 && mv lk/m2 lk/m.off
check "resume: edited input" 0 "$LAMINA" run rs.json --json
grep_in "the edited input's task runs again" "$T/out" '"ok":1,"failed":0,"skipped":1'
rm rs/source.h5
check "resume: lost prepare output" 0 "$LAMINA" run rs.json --json
grep_in "every task runs again" "$T/out" '"ok":2,"failed":0,"skipped":0'
ok "the prepare output is back, the same bytes" [ "$(md5sum rs/source.h5)" = "$sum1" ]

# Editing what changes no result (description, limits) or adding an input
# recomputes only the new task; the report stays one job's.
sed 's/"block_size": 2/"block_size": 2, "description": "edited", "limits": {"threads": 1}/' job.json >job2.json
check "validate the edited job" 0 "$LAMINA" validate job2.json
mv job2.json job.json
check "rerun after an inert edit" 4 "$LAMINA" run job.json --json --workers 1
grep_in "inert edit skips the finished" "$T/out" '"skipped":6'

# A file name that is not UTF-8: reported (escaped) and resumed like others.
mkdir -p latin && cp src/src.off "latin/caf$(printf '\351').off"
cat >latin.json <<'EOF'
{"inputs": {"glob": "latin/*.off"}, "steps": [{"kind": "rebuild"}], "output": {"dir": "latin_out", "pattern": "{stem}.ply"}}
EOF
check "run on a non-UTF-8 name" 0 "$LAMINA" run latin.json --quiet
grep_in "escaped name in the report" latin_out/report.jsonl 'caf\\\\xE9.off'
check "resume a non-UTF-8 name" 0 "$LAMINA" run latin.json --json
grep_in "non-UTF-8 task skipped" "$T/out" '"skipped":1'

# A task recomputed on resume gets its first run's bytes: the threads per
# worker follow the shard's task count, not the tasks left (a solve's sums
# depend on its threads; 40 962 vertices is past the parallel solve's size).
cat >thr.json <<'EOF'
{"inputs": ["builtin:sphere:6@twist=10", "builtin:sphere:6@twist=20"], "steps": [{"kind": "rebuild"}],
 "output": {"dir": "thr", "pattern": "{stem}.ply"}}
EOF
check "run on 2 x 1 threads" 0 "$LAMINA" run thr.json --threads 2 --quiet
cp thr/sphere_6_twist_20.ply thr_first.ply && rm thr/sphere_6_twist_20.ply
check "resume the one task left" 0 "$LAMINA" run thr.json --threads 2 --json
grep_in "one task recomputed" "$T/out" '"skipped":1'
ok "recomputed to the same bytes" cmp -s thr_first.ply thr/sphere_6_twist_20.ply

# Started with the standard streams closed: the report and the signal pipe
# must not take their numbers (progress lines became "signals", exit 75).
"$LAMINA" run latin.json --force --progress-seconds 0.01 <&- >&- 2>&-
ok "closed standard streams: exit 0" [ $? = 0 ]
ok "closed standard streams: a clean report" [ "$(grep -vc '^{' latin_out/report.jsonl)" = 0 ]

# A Slurm array index runs its block (block_size 2: index 3 = tasks 6, 7).
SLURM_ARRAY_TASK_ID=3 SLURM_ARRAY_TASK_MIN=3 check "slurm array index" 0 "$LAMINA" run job.json --force --quiet
ok "array report has its block" [ "$(lines res/report.array-3.jsonl)" = 2 ]
grep_in "array block tasks" res/report.array-3.jsonl '"task":7'

finish
