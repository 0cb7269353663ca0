#!/bin/bash
# array.sbatch — one Slurm array task of a lamina job: `lamina run` picks the
# manifest block of this array index itself (SLURM_ARRAY_TASK_ID, block_size
# of the job file) and takes its thread count from SLURM_CPUS_PER_TASK.
# Submit with jobs/slurm/submit.sh (it computes --array); see README.md here.
#
# The defaults below are for a mid-size mesh dataset; override them on the
# sbatch command line (command-line options win over #SBATCH lines).
#SBATCH --job-name=lamina
#SBATCH --cpus-per-task=2
#SBATCH --mem-per-cpu=2G
#SBATCH --time=02:00:00
#SBATCH --signal=B:USR1@120
#SBATCH --requeue
#SBATCH --open-mode=append
set -u
JOB=${1:?usage: sbatch --array=0-N array.sbatch JOB.json [lamina run options]}
shift
LAMINA=${LAMINA:-lamina}

# PoCL must not share a kernel cache between concurrent processes (NOTES.md):
# each lamina worker locks a cache folder of its own under $POCL_CACHE_DIR
# (else $TMPDIR), so array tasks on one node never share one and later tasks
# find the kernels compiled.
# Cluster file systems often refuse HDF5's file locks.
export HDF5_USE_FILE_LOCKING=${HDF5_USE_FILE_LOCKING:-FALSE}

# --signal=B: sends the warning to this shell, not to lamina: forward it.
# lamina then finishes (or abandons) the task in flight, writes its report
# and exits with 75 ("requeue me").
"$LAMINA" run "$JOB" "$@" &
pid=$!
trap 'kill -USR1 "$pid" 2>/dev/null' USR1 TERM
rc=0
wait "$pid" || rc=$?
while kill -0 "$pid" 2>/dev/null; do # wait was interrupted by the trap
  rc=0
  wait "$pid" || rc=$?
done
if [ "$rc" = 75 ] && [ -n "${SLURM_ARRAY_JOB_ID:-}" ]; then
  # Requeue this array element; on restart, finished tasks are skipped.
  scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}" && exit 0
fi
exit "$rc"
