#!/usr/bin/env bash
# submit.sh — submit a lamina job to Slurm as an array job (one array index
# per block of the job's manifest) plus a reduce job that merges the reports.
#
#   jobs/slurm/submit.sh JOB.json [--array LIST] [--wait] [-- SBATCH_OPTIONS...]
#
#   --array LIST   only these array indices (e.g. 3,7-9: resubmit failed
#                  blocks; an index always means the same block of tasks)
#   --wait         wait for the merge; exit with the reduce job's exit code
#                  (when array elements get requeued, the reduce job
#                  resubmits itself behind them: that one is waited for)
#   SBATCH_OPTIONS go to the array job (e.g. --cpus-per-task=4 --time=4:00:00
#                  --partition=big); they override array.sbatch's defaults
#
# Environment: LAMINA = the lamina binary (default: `lamina` on PATH);
# LAMINA_SUBMIT_POLL_S = seconds between --wait's polls of a resubmitted
# reduce job (default 5).
# Prints the two job ids ("array JOBID", "reduce JOBID").
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
LAMINA=${LAMINA:-lamina}
export LAMINA

job="" array="" wait=0
while [ $# -gt 0 ]; do
  case "$1" in
    --array) array=${2:?--array needs a list}; shift 2 ;;
    --wait) wait=1; shift ;;
    --) shift; break ;;
    -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    -*) echo "submit.sh: unknown option '$1'" >&2; exit 1 ;;
    *) [ -z "$job" ] || { echo "submit.sh: one job file only" >&2; exit 1; }; job=$1; shift ;;
  esac
done
[ -n "$job" ] || { echo "usage: submit.sh JOB.json [--array LIST] [--wait] [-- SBATCH_OPTIONS...]" >&2; exit 1; }

# Validate first (nothing is submitted for a bad job); `lamina validate`
# prints the block count as "(Slurm: --array=0-N)" and the output folder.
plan=$("$LAMINA" validate "$job") || exit $?
full=$(sed -n 's/.*(Slurm: --array=\([0-9-]*\)).*/\1/p' <<<"$plan")
outdir=$(sed -n 's/.*; outputs under \(.*\)$/\1/p' <<<"$plan")
if [ -z "$full" ] || [ -z "$outdir" ]; then
  echo "submit.sh: cannot read the block count from: $plan" >&2
  exit 3
fi

# The last array index asked for: of "3,7-9", "0-99:2", "0-15%4" (9 digits
# at most: more is past any cluster's limit)
last_index() {
  local top=-1 p s a b t parts
  IFS=, read -ra parts <<<"${1%%\%*}"
  for p in ${parts[@]+"${parts[@]}"}; do  # (an empty array is "unbound" before bash 4.4)
    s=1
    [[ $p == *:* ]] && s=${p##*:}
    p=${p%%:*}; a=${p%%-*}; b=${p##*-}
    [[ $a =~ ^[0-9]{1,9}$ && $b =~ ^[0-9]{1,9}$ && $s =~ ^[0-9]{1,9}$ ]] || continue
    [ $((10#$s)) -gt 0 ] || continue
    t=$((10#$a + (10#$b - 10#$a) / 10#$s * 10#$s))  # the range's last index
    [ "$t" -gt "$top" ] && top=$t
  done
  echo "$top"
}
top=$(last_index "${array:-$full}")
blocks=$(($(last_index "$full") + 1))
if [ "$top" -ge "$blocks" ]; then
  echo "submit.sh: $job: array index $top names no block: the job has $blocks (indices 0-$((blocks - 1)))." >&2
  exit 1
fi
# Slurm refuses array indices from MaxArraySize up (default 1001) only when
# sbatch runs, as an "Invalid job array specification": say what to change.
maxarr=$(scontrol show config 2>/dev/null | sed -n 's/^MaxArraySize *= *\([0-9][0-9]*\).*/\1/p' || true)
if [ -n "$maxarr" ] && [ "$top" -ge "$maxarr" ]; then
  ntasks=$(sed -n 's/.*valid: \([0-9][0-9]*\) tasks.*/\1/p' <<<"$plan")
  if [ "$maxarr" -le 0 ]; then
    echo "submit.sh: $job: this cluster runs no job arrays (MaxArraySize $maxarr); run the job with \`lamina run\` (--shard I/N) instead." >&2
  else
    echo "submit.sh: $job: array index $top is past this cluster's MaxArraySize ($maxarr: indices 0-$((maxarr - 1)))." >&2
    [ -n "$ntasks" ] && echo "  Set \"block_size\": $(((ntasks + maxarr - 1) / maxarr)) or more at the top level of the job ($ntasks tasks)." >&2
  fi
  exit 1
fi
mkdir -p "$outdir/slurm"
# made before the array: a merged report newer than it is this run's (both
# times from the file system's clock)
marker=$(mktemp "$outdir/slurm/.submitted.XXXXXX")
trap 'rm -f "$marker"' EXIT
job_abs=$(cd "$(dirname "$job")" && pwd)/$(basename "$job")

arr=$(sbatch --parsable --array="${array:-$full}" \
        --output="$outdir/slurm/%A_%a.out" "$@" "$here/array.sbatch" "$job_abs")
arr=${arr%%;*}
echo "array $arr"
red_opts=(--parsable --dependency="afterany:$arr" --output="$outdir/slurm/reduce-%j.out")
# Where the cluster says a job may run applies to the reduce job too, and to
# the reduce job it may submit again: that one gets them from the SBATCH_*
# input variables, which the first one's environment carries.
red_env=()
prev=""
for o in "$@"; do
  v="" n=""
  case "$prev" in -p|--partition) n=PARTITION v=$o ;; -A|--account) n=ACCOUNT v=$o ;;
                  -q|--qos) n=QOS v=$o ;; --reservation) n=RESERVATION v=$o ;; esac
  case "$o" in --partition=*) n=PARTITION v=${o#*=} ;; --account=*) n=ACCOUNT v=${o#*=} ;;
               --qos=*) n=QOS v=${o#*=} ;; --reservation=*) n=RESERVATION v=${o#*=} ;;
               -p?*) n=PARTITION v=${o#-p} ;; -A?*) n=ACCOUNT v=${o#-A} ;; -q?*) n=QOS v=${o#-q} ;; esac
  [ -n "$n" ] && red_env+=("SBATCH_$n=$v")
  prev=$o
done
[ "$wait" = 1 ] && red_opts+=(--wait)
set +e
export LAMINA_REDUCE_SCRIPT="$here/reduce.sbatch"  # for its own resubmission
red=$(env ${red_env[@]+"${red_env[@]}"} sbatch "${red_opts[@]}" "$here/reduce.sbatch" "$outdir" "$arr" "$job_abs")
rc=$?
set -e
if [ -z "$red" ]; then
  echo "submit.sh: the reduce job was not submitted (rc $rc); after the array, merge with:" >&2
  echo "  $LAMINA report merge $outdir/report.jsonl $outdir/report.array-*.jsonl" >&2
  exit $rc
fi
red=${red%%;*}
echo "reduce $red"
# --wait: a reduce job that found elements queued again resubmitted itself
# (reduce.sbatch says so in its output) and ended; follow it to the merge.
poll=${LAMINA_SUBMIT_POLL_S:-5}
while [ "$wait" = 1 ]; do
  next=$(sed -n 's/.*merging later, in job \([0-9][0-9]*\).*/\1/p' \
           "$outdir/slurm/reduce-$red.out" 2>/dev/null | tail -n 1 || true)
  [ -n "$next" ] || break
  red=$next
  echo "reduce $red (resubmitted behind requeued elements; waiting)"
  fails=0
  while :; do
    info=$(scontrol show job -o "$red" 2>&1) || info="error: $info"
    state=$(sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' <<<"$info")
    case "$state" in
      PENDING|RUNNING|CONFIGURING|COMPLETING|REQUEUED|REQUEUE_HOLD|REQUEUE_FED|RESIZING|SUSPENDED|STOPPED|RESV_DEL_HOLD|STAGE_OUT|SIGNALING)
        fails=0; sleep "$poll" ;;
      "") # gone (purged after MinJobAge), or the controller not answering
        if grep -qi 'invalid job id' <<<"$info"; then
          echo "submit.sh: reduce job $red is no longer known to Slurm; see $outdir/slurm/reduce-$red.out" >&2
          exit 3
        fi
        fails=$((fails + 1))
        if [ "$fails" -ge 60 ]; then
          echo "submit.sh: cannot ask Slurm about reduce job $red: $info" >&2
          exit 3
        fi
        sleep "$poll" ;;
      *) break ;;
    esac
  done
  code=$(sed -n 's/.* ExitCode=\([0-9]*\):\([0-9]*\).*/\1 \2/p' <<<" $info")
  read -r ec sig <<<"${code:-3 0}"
  rc=$ec
  [ "$sig" != 0 ] && rc=$((sig <= 64 ? 128 + sig : 3))
  [ "$state" = COMPLETED ] || [ "$rc" != 0 ] || rc=3  # cancelled, timed out, ...
done
# a merge that says it succeeded wrote the report (its output may have been
# lost, hiding a resubmission); a shared file system may show it late
if [ "$wait" = 1 ] && [ "$rc" = 0 ]; then
  for try in 1 2 3 4 5 6; do
    [ "$outdir/report.jsonl" -nt "$marker" ] && break
    if [ "$try" = 6 ]; then
      echo "submit.sh: the reduce job $red ended without writing $outdir/report.jsonl; see $outdir/slurm/reduce-$red.out" >&2
      rc=3
    else
      sleep "$poll"
    fi
  done
fi
exit $rc
