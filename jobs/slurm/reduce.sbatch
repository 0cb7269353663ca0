#!/bin/bash
# reduce.sbatch OUTDIR [ARRAY_JOB_ID] — after every array task of a lamina job
# has ended (submit with --dependency=afterany:ARRAY_JOB_ID, as submit.sh
# does), merge the per-task reports into OUTDIR/report.jsonl and print the
# summary table. A requeued array element (time limit: lamina exited 75)
# satisfies `afterany` when it is requeued, not when it finally ends; so when
# elements of ARRAY_JOB_ID are still queued, this job submits itself again
# behind them and exits.
# Exit code: 0 when every task of the job succeeded, 4 when some failed,
# 2 when a report is missing or belongs to another job.
#SBATCH --job-name=lamina-reduce
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=1G
#SBATCH --time=00:30:00
set -u
OUTDIR=${1:?usage: sbatch reduce.sbatch OUTDIR [ARRAY_JOB_ID]}
ARRAY=${2:-}
LAMINA=${LAMINA:-lamina}
if [ -n "$ARRAY" ] && [ -n "$(squeue -h -j "$ARRAY" -o %i 2>/dev/null)" ]; then
  next=$(sbatch --parsable --dependency="afterany:$ARRAY" --output="$OUTDIR/slurm/reduce-%j.out" \
           "${LAMINA_REDUCE_SCRIPT:-$0}" "$OUTDIR" "$ARRAY") || exit 3
  echo "reduce: elements of $ARRAY are queued again (requeued); merging later, in job ${next%%;*}"
  exit 0
fi
shopt -s nullglob
reports=("$OUTDIR"/report.array-*.jsonl)
if [ ${#reports[@]} -eq 0 ]; then
  echo "reduce: no report.array-*.jsonl under $OUTDIR (did the array tasks start?)" >&2
  exit 2
fi
exec "$LAMINA" report merge "$OUTDIR/report.jsonl" "${reports[@]}"
