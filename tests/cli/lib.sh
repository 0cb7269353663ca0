# lib.sh — the harness every CLI test script sources: a scratch folder $T
# (removed on exit), pass/fail counters and the checks below; `finish` prints
# the tally and exits non-zero when a check failed.
set -u
T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
pass=0; fail=0
ok_() { pass=$((pass+1)); }
ko_() { fail=$((fail+1)); echo "FAIL $*"; }
check() { # name expected-exit cmd...   (stdout in $T/out, stderr in $T/err)
  local name=$1 want=$2; shift 2
  "$@" >"$T/out" 2>"$T/err"; local got=$?
  if [ "$got" = "$want" ]; then ok_; else
    ko_ "$name: exit $got, want $want"; sed 's/^/  | /' "$T/err" | head -8
  fi
}
grep_in() { # name file pattern
  if grep -q -- "$3" "$2"; then ok_; else
    ko_ "$1: '$3' not in $2:"; sed 's/^/  | /' "$2" | head -8; fi
}
absent() { if [ -e "$2" ]; then ko_ "$1: $2 was written"; else ok_; fi; } # name path
ok_if() { if [ "$2" = 1 ]; then ok_; else ko_ "$1"; fi; }  # name result ("1" passes)
ok() { local name=$1; shift; if "$@"; then ok_; else ko_ "$name"; fi; } # name test...
finish() {
  echo "$(basename "$0" .sh): $pass passed, $fail failed"
  [ "$fail" = 0 ]
}
