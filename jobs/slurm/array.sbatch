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
# the node-local scratch for those caches, rather than a shared TMPDIR
export POCL_CACHE_DIR=${POCL_CACHE_DIR:-${SLURM_TMPDIR:-${TMPDIR:-/tmp}}/lamina-pocl-$(id -u)}
# sbatch exports the login shell's environment: an OMP_NUM_THREADS set there
# would cap the threads below the CPUs granted
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-2}

# --signal=B:USR1 warns this shell, not lamina: forward it. lamina then
# finishes the task in flight, writes its report and exits with 75 ("requeue
# me"). At scancel or at a time limit with no warning first, Slurm sends
# SIGTERM to every process of the job, lamina included; the shell only keeps
# waiting, and does not requeue (a cancelled element must stay cancelled).
warned=0 pid=
trap 'warned=1; [ -n "$pid" ] && kill -USR1 "$pid" 2>/dev/null' USR1
trap ':' TERM
"$LAMINA" run "$JOB" "$@" &
pid=$!
rc=0
wait "$pid" || rc=$?
while kill -0 "$pid" 2>/dev/null; do # wait was interrupted by a trap
  rc=0
  wait "$pid" || rc=$?
done
if [ "$rc" -gt 128 ]; then # interrupted as lamina ended: bash kept its status
  wait "$pid"
  r=$?
  [ "$r" = 127 ] || rc=$r
fi
if [ "$warned" = 1 ] && { [ "$rc" = 75 ] || [ "$rc" -gt 128 ]; } &&
   [ -n "${SLURM_ARRAY_JOB_ID:-}" ]; then
  # Requeue this array element; on restart, finished tasks are skipped.
  scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}" && exit 0
  echo "array.sbatch: scontrol requeue failed: resubmit index $SLURM_ARRAY_TASK_ID" >&2
fi
exit "$rc"
