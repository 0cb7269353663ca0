#!/bin/bash
# reduce.sbatch — after every array task of a lamina job has ended (submit
# with --dependency=afterany:ARRAY_JOB_ID, as submit.sh does), merge the
# per-task reports into OUTDIR/report.jsonl and print the summary table.
# Exit code: 0 when every task of the job succeeded, 4 when some failed,
# 2 when a report is missing or belongs to another job.
#SBATCH --job-name=lamina-reduce
#SBATCH --cpus-per-task=1
#SBATCH --mem-per-cpu=1G
#SBATCH --time=00:30:00
set -u
OUTDIR=${1:?usage: sbatch reduce.sbatch OUTDIR}
LAMINA=${LAMINA:-lamina}
shopt -s nullglob
reports=("$OUTDIR"/report.array-*.jsonl)
if [ ${#reports[@]} -eq 0 ]; then
  echo "reduce: no report.array-*.jsonl under $OUTDIR (did the array tasks start?)" >&2
  exit 2
fi
exec "$LAMINA" report merge "$OUTDIR/report.jsonl" "${reports[@]}"
