#!/usr/bin/env bash
# test_submit.sh LAMINA — jobs/slurm/submit.sh against stand-ins for sbatch
# and scontrol (no cluster): the checks of the array's indices against the
# job's blocks and the cluster's MaxArraySize, the placement options handed
# to the reduce job, and --wait following a reduce job that resubmitted
# itself behind requeued elements to the merge, with the exit code of the
# last one. The real cluster's runs are in test_slurm.sh.
set -euo pipefail
LAMINA=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/lamina-submit.XXXXXX")
trap 'rm -rf "$work"' EXIT
npass=0 nfail=0
ok() { local what=$1; shift; if "$@"; then npass=$((npass + 1)); else nfail=$((nfail + 1)); echo "FAIL $what"; fi; }

# sbatch: the array job is 100, the reduce job 101. With --wait the reduce
# "ran": it merged (FAKE_RESUBMIT=0) or wrote what reduce.sbatch writes when
# it submits itself again, as 102. Each call's environment goes to a log.
mkdir "$work/bin"
cat >"$work/bin/sbatch" <<'SH'
#!/usr/bin/env bash
out= wait=0
for a in "$@"; do
  case "$a" in --output=*) out=${a#--output=} ;; --wait) wait=1 ;; esac
done
env | grep '^SBATCH_' | sort | tr '\n' ' ' >>"$FAKE_ENVLOG"; echo >>"$FAKE_ENVLOG"
if [[ $out == *reduce-* ]]; then
  if [ "$wait" = 1 ]; then
    if [ "${FAKE_RESUBMIT:-1}" = 1 ]; then
      echo "reduce: elements of 100 are queued again (requeued); merging later, in job 102" >"${out//%j/101}"
    else
      : >"${out%/slurm/*}/report.jsonl"
    fi
  fi
  echo 101
else
  echo 100
fi
SH
# scontrol: MaxArraySize FAKE_MAX (8); job 102 answers the polls in turn
# from FAKE_SEQ (the last answer repeats): STATE/EXITCODE, "gone" or "timeout"
cat >"$work/bin/scontrol" <<'SH'
#!/usr/bin/env bash
if [ "$1 $2" = "show config" ]; then echo "MaxArraySize            = ${FAKE_MAX:-8}"; exit 0; fi
[ "$*" = "show job -o 102" ] || exit 1
n=$(cat "$FAKE_POLLS" 2>/dev/null || echo 0); echo $((n + 1)) >"$FAKE_POLLS"
IFS=, read -ra seq <<<"$FAKE_SEQ"
a=${seq[$((n < ${#seq[@]} ? n : ${#seq[@]} - 1))]}
case "$a" in
  gone) echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1 ;;
  timeout) echo "slurm_load_jobs error: Socket timed out on send/recv operation" >&2; exit 1 ;;
esac
[ "${a%%/*}" = COMPLETED ] && : >"$FAKE_REPORT"
echo "JobId=102 JobName=lamina-reduce JobState=${a%%/*} Reason=None DerivedExitCode=9:0 ExitCode=${a#*/}"
SH
chmod +x "$work/bin/sbatch" "$work/bin/scontrol"
export PATH="$work/bin:$PATH" LAMINA FAKE_POLLS="$work/polls" FAKE_ENVLOG="$work/env.log"
export FAKE_REPORT="$work/out/report.jsonl" LAMINA_SUBMIT_POLL_S=0.05

job() { # FILE N: a job of N tasks
  local ins
  ins=$(for k in $(seq 1 "$2"); do printf '"builtin:sphere:1@twist=%d",' "$k"; done)
  printf '{"inputs": [%s], "steps": [{"kind": "rebuild"}], "output": {"dir": "out"}}\n' "${ins%,}" >"$1"
}
job "$work/small.json" 8
job "$work/big.json" 9
submit() { # expected-rc args...: runs submit.sh, output in $out
  local want=$1 rc=0; shift
  rm -rf "$FAKE_POLLS" "$FAKE_ENVLOG" "$work/out"
  out=$("$root/jobs/slurm/submit.sh" "$@" 2>&1) || rc=$?
  [ "$rc" = "$want" ] || { echo "  submit.sh $* gave $rc, want $want: $out"; return 1; }
}
has() { grep -q -- "$1" <<<"$out" || { echo "  no '$1' in: $out"; return 1; }; }
export FAKE_RESUBMIT=0

# indices: the job's blocks, then MaxArraySize 8 (indices 0-7)
ok "9 blocks are refused" submit 1 "$work/big.json"
ok "  naming index 8 and the limit" has "array index 8 is past this cluster's MaxArraySize (8: indices 0-7)"
ok "  with the block size that fits" has '"block_size": 2 or more'
ok "  before anything is queued" [ ! -e "$work/out" ]
ok "8 blocks fit" submit 0 "$work/small.json"
ok "  and are queued" has "array 100"
ok "--array 9 names no block of 8" submit 1 "$work/small.json" --array 9
ok "  and says so" has "array index 9 names no block: the job has 8 (indices 0-7)"
ok "--array 2-9:3 ends at 8: refused" submit 1 "$work/big.json" --array 0,2-9:3
ok "--array 2-9:4 ends at 6: queued" submit 0 "$work/big.json" --array 0,2-9:4
ok "a 30-digit index is left to sbatch (no overflow)" submit 0 "$work/small.json" --array 0-999999999999999999999999999999,3
FAKE_MAX=0 ok "MaxArraySize 0: no arrays here" submit 1 "$work/small.json"
ok "  and says what to run instead" has "runs no job arrays"
FAKE_MAX=1 ok "MaxArraySize 1: index 0 only" submit 1 "$work/small.json"
ok "  so one block of 8" has '"block_size": 8 or more'
FAKE_MAX=1 ok "  which --array 0 is" submit 0 "$work/small.json" --array 0

# the array's placement goes to the reduce job, and to the one it submits
ok "placement options" submit 0 "$work/small.json" -- -p big --account=lab -qlow --reservation r1 --mem=1G
ok "  reach the reduce job's environment" \
  [ "$(sed -n 2p "$FAKE_ENVLOG")" = "SBATCH_ACCOUNT=lab SBATCH_PARTITION=big SBATCH_QOS=low SBATCH_RESERVATION=r1 " ]
ok "  and not the array's" [ "$(sed -n 1p "$FAKE_ENVLOG")" = "" ]

# --wait follows the resubmitted reduce job to its end, with its code
export FAKE_RESUBMIT=1
FAKE_SEQ=RUNNING,RUNNING,COMPLETED/4:0 ok "--wait: the last reduce's exit code (4)" submit 4 "$work/small.json" --wait
ok "  names the resubmitted job" has "reduce 102 (resubmitted behind requeued elements; waiting)"
ok "  polled it until it ended" [ "$(cat "$FAKE_POLLS")" = 3 ]
FAKE_SEQ=PENDING,COMPLETED/0:0 ok "--wait: 0 when the last merge succeeded" submit 0 "$work/small.json" --wait
FAKE_SEQ=timeout,timeout,RUNNING,COMPLETED/0:0 ok "--wait: a controller that does not answer is asked again" \
  submit 0 "$work/small.json" --wait
FAKE_SEQ=CANCELLED/0:15 ok "--wait: a cancelled reduce is 128+15" submit 143 "$work/small.json" --wait
FAKE_SEQ=TIMEOUT/0:0 ok "--wait: a timed-out reduce is 3" submit 3 "$work/small.json" --wait
FAKE_SEQ=RUNNING,gone ok "--wait: a reduce Slurm forgot is 3" submit 3 "$work/small.json" --wait
ok "  and says where its output is" has "reduce job 102 is no longer known to Slurm"
FAKE_RESUBMIT=0 ok "--wait without a resubmission returns at once" submit 0 "$work/small.json" --wait
ok "  without polling" [ ! -e "$FAKE_POLLS" ]
# a reduce that exits 0 without a merged report (its output lost, say)
FAKE_SEQ=COMPLETED/0:0 FAKE_REPORT=/dev/null ok "--wait: no merged report is 3" submit 3 "$work/small.json" --wait
ok "  and says so" has "ended without writing"

echo "test_submit: $npass passed, $nfail failed"
[ "$nfail" = 0 ]
