#!/bin/bash
# reduce.sbatch OUTDIR [ARRAY_JOB_ID [JOB]] — after every array task of a lamina job
# has ended (submit with --dependency=afterany:ARRAY_JOB_ID, as submit.sh
# does), merge the per-task reports into OUTDIR/report.jsonl and print the
# summary table. A requeued array element (time limit: lamina exited 75)
# satisfies `afterany` when it is requeued, not when it finally ends; so when
# elements of ARRAY_JOB_ID are still queued, this job submits itself again
# behind them and exits. With JOB, reports of an earlier version of the job
# (another job hash: an edited job file, another block_size) are skipped.
# Exit code: 0 when every task of the job succeeded, 4 when some failed,
# 2 when a report is missing or belongs to another job.
#SBATCH --job-name=lamina-reduce
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=1G
#SBATCH --time=00:30:00
set -u
OUTDIR=${1:?usage: sbatch reduce.sbatch OUTDIR [ARRAY_JOB_ID [JOB]]}
ARRAY=${2:-}
JOB=${3:-}
LAMINA=${LAMINA:-lamina}
# still pending or running (not COMPLETING: those have ended for afterany)
if [ -n "$ARRAY" ] &&
   [ -n "$(squeue -h -j "$ARRAY" -t PD,CF,R,S,RQ,RH,SE -o %i 2>/dev/null)" ]; then
  next=$(sbatch --parsable --dependency="afterany:$ARRAY" --output="$OUTDIR/slurm/reduce-%j.out" \
           --job-name="${SLURM_JOB_NAME:-lamina-reduce}" \
           "${LAMINA_REDUCE_SCRIPT:-$0}" "$OUTDIR" "$ARRAY" ${JOB:+"$JOB"}) || exit 3
  echo "reduce: elements of $ARRAY are queued again (requeued); merging later, in job ${next%%;*}"
  exit 0
fi
shopt -s nullglob
reports=()
hash=
if [ -n "$JOB" ]; then
  hash=$("$LAMINA" run "$JOB" --dry-run --shard 0/1 2>/dev/null | head -1 |
         sed -n 's/.*(hash \([0-9a-f]*\)).*/\1/p')
fi
for f in "$OUTDIR"/report.array-*.jsonl; do
  if [ -n "$hash" ] && [ -s "$f" ] && ! grep -q "\"job\":\"$hash\"" "$f"; then
    echo "reduce: $f is from another version of the job (hash): skipped" >&2
  else
    reports+=("$f")
  fi
done
if [ ${#reports[@]} -eq 0 ]; then
  echo "reduce: no report.array-*.jsonl under $OUTDIR (did the array tasks start?)" >&2
  exit 2
fi
exec "$LAMINA" report merge "$OUTDIR/report.jsonl" "${reports[@]}"
