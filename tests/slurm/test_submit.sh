#!/usr/bin/env bash
# test_submit.sh LAMINA — jobs/slurm/submit.sh against stand-ins for sbatch
# and scontrol (no cluster): the MaxArraySize check, and --wait following a
# reduce job that resubmitted itself behind requeued elements to the merge,
# with the exit code of the last one. The real cluster's runs are in
# test_slurm.sh.
set -euo pipefail
LAMINA=$(cd "$(dirname "$1")" && pwd)/$(basename "$1")
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d "${TMPDIR:-/tmp}/lamina-submit.XXXXXX")
trap 'rm -rf "$work"' EXIT
npass=0 nfail=0
ok() { local what=$1; shift; if "$@"; then npass=$((npass + 1)); else nfail=$((nfail + 1)); echo "FAIL $what"; fi; }

# sbatch: the array job is 100; the reduce job 101, which (with --wait) "ran"
# and wrote what reduce.sbatch writes when it resubmits itself as 102
mkdir "$work/bin"
cat >"$work/bin/sbatch" <<'SH'
#!/usr/bin/env bash
out= wait=0
for a in "$@"; do
  case "$a" in --output=*) out=${a#--output=} ;; --wait) wait=1 ;; esac
done
if [[ $out == *reduce-* ]]; then
  [ "$wait" = 1 ] && [ "${FAKE_RESUBMIT:-1}" = 1 ] &&
    echo "reduce: elements of 100 are queued again (requeued); merging later, in job 102" >"${out//%j/101}"
  echo 101
else
  echo 100
fi
SH
# scontrol: MaxArraySize 8; job 102 runs for two polls, then ends as FAKE_END says
cat >"$work/bin/scontrol" <<'SH'
#!/usr/bin/env bash
if [ "$1 $2" = "show config" ]; then echo "MaxArraySize            = 8"; exit 0; fi
[ "$*" = "show job -o 102" ] || exit 1
n=$(cat "$FAKE_POLLS" 2>/dev/null || echo 0); echo $((n + 1)) >"$FAKE_POLLS"
[ "${FAKE_END:-}" = gone ] && [ "$n" -ge 2 ] && { echo "slurm_load_jobs error: Invalid job id specified" >&2; exit 1; }
if [ "$n" -lt 2 ]; then echo "JobId=102 JobName=lamina-reduce JobState=RUNNING Reason=None ExitCode=0:0"
else echo "JobId=102 JobName=lamina-reduce JobState=${FAKE_END%%/*} Reason=None ExitCode=${FAKE_END#*/}"; fi
SH
chmod +x "$work/bin/sbatch" "$work/bin/scontrol"
export PATH="$work/bin:$PATH" LAMINA FAKE_POLLS="$work/polls"

job() { # FILE N: a job of N tasks
  local ins
  ins=$(for k in $(seq 1 "$2"); do printf '"builtin:sphere:1@twist=%d",' "$k"; done)
  printf '{"inputs": [%s], "steps": [{"kind": "rebuild"}], "output": {"dir": "out"}}\n' "${ins%,}" >"$1"
}
job "$work/small.json" 8
job "$work/big.json" 9
submit() { # expected-rc args...: runs submit.sh, output in $out
  local want=$1 rc=0; shift
  rm -rf "$FAKE_POLLS" "$work/out"
  out=$("$root/jobs/slurm/submit.sh" "$@" 2>&1) || rc=$?
  [ "$rc" = "$want" ] || { echo "  submit.sh $* gave $rc, want $want: $out"; return 1; }
}
has() { grep -q -- "$1" <<<"$out" || { echo "  no '$1' in: $out"; return 1; }; }

# MaxArraySize 8: indices 0-7
ok "9 blocks are refused" submit 1 "$work/big.json"
ok "  naming index 8 and the limit" has "array index 8 is past this cluster's MaxArraySize (8: indices 0-7)"
ok "  with the block size that fits" has '"block_size": 2 or more'
ok "  before anything is queued" [ ! -e "$work/out" ]
ok "8 blocks fit" submit 0 "$work/small.json"
ok "  and are queued" has "array 100"
ok "--array past the limit is refused" submit 1 "$work/small.json" --array 1,3-11:4
ok "  at its last index (11)" has "array index 11 is past"
ok "--array 2-9:3 ends at 8: refused" submit 1 "$work/big.json" --array 0,2-9:3
ok "--array 2-9:4 ends at 6: queued" submit 0 "$work/big.json" --array 0,2-9:4

# --wait follows the resubmitted reduce job to its end, with its code
FAKE_END=COMPLETED/4:0 ok "--wait: the last reduce's exit code (4)" submit 4 "$work/small.json" --wait
ok "  names the resubmitted job" has "reduce 102 (resubmitted behind requeued elements)"
ok "  polled it until it ended" [ "$(cat "$FAKE_POLLS")" = 3 ]
FAKE_END=COMPLETED/0:0 ok "--wait: 0 when the last merge succeeded" submit 0 "$work/small.json" --wait
FAKE_END=CANCELLED/0:15 ok "--wait: a cancelled reduce is 128+15" submit 143 "$work/small.json" --wait
FAKE_END=TIMEOUT/0:0 ok "--wait: a timed-out reduce is 3" submit 3 "$work/small.json" --wait
FAKE_END=gone ok "--wait: a reduce Slurm forgot is 3" submit 3 "$work/small.json" --wait
ok "  and says where its output is" has "reduce job 102 is no longer known to Slurm"
FAKE_RESUBMIT=0 ok "--wait without a resubmission returns at once" submit 0 "$work/small.json" --wait
ok "  without polling" [ ! -e "$FAKE_POLLS" ]

echo "test_submit: $npass passed, $nfail failed"
[ "$nfail" = 0 ]
