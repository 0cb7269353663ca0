#!/usr/bin/env bash
# setup.sh — one-command set-up for lamina on Debian 12.
#
#   ./setup.sh demo   install what is missing, build, run the main job
#                     (jobs/examples/main.json) on embedded generated meshes
#   ./setup.sh test   install what is missing, build twice (release with
#                     -Werror, and ASan+UBSan) and run the whole test suite
#                     in both
#   ./setup.sh build  install what is missing and build (release) only
#   ./setup.sh deps   install what is missing only
#
# Installing needs root (or sudo); when every package is present nothing is
# installed and no root is needed. Build trees: build/ and build-asan/.
set -euo pipefail
cd "$(dirname "$0")"

PACKAGES=(
  build-essential cmake pkg-config
  libsuitesparse-dev libopenblas-dev        # CHOLMOD + an optimized BLAS for it
  libhdf5-dev hdf5-tools                    # level stacks
  libcmocka-dev                             # unit tests
  ocl-icd-opencl-dev opencl-c-headers pocl-opencl-icd clinfo   # OpenCL on PoCL
  libjansson-dev                            # job files
  libeigen3-dev                             # solver comparators in bench/ only
  libcgal-demo                              # CGAL's real meshes for tests/benches
)
# The test suite also starts a real single-node Slurm (tests/slurm/).
TEST_PACKAGES=(slurm-wlm munge)

log() { printf '== %s\n' "$*" >&2; }

as_root() {
  if [ "$(id -u)" = 0 ]; then "$@"
  elif command -v sudo >/dev/null; then sudo "$@"
  else log "need root to run: $*"; exit 1
  fi
}

deps() { # extra packages...
  local missing=()
  for p in "${PACKAGES[@]}" "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    log "installing: ${missing[*]}"
    as_root env DEBIAN_FRONTEND=noninteractive apt-get update -q
    as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
  fi
  # CHOLMOD uses whatever the system BLAS alternative points to: make it
  # OpenBLAS (the reference BLAS is 2.5x slower at 600k vertices).
  local arch; arch=$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
  for lib in libblas.so.3 liblapack.so.3; do
    local alt="$lib-$arch" want="/usr/lib/$arch/openblas-pthread/$lib"
    if [ -e "$want" ] && [ "$(update-alternatives --query "$alt" 2>/dev/null | sed -n 's/^Value: //p')" != "$want" ]; then
      log "selecting OpenBLAS for $lib"
      as_root update-alternatives --set "$alt" "$want"
    fi
  done
}

JOBS=$(nproc 2>/dev/null || echo 2)

configure_build() { # dir, extra cmake args...
  local dir=$1; shift
  cmake -S . -B "$dir" -DCMAKE_BUILD_TYPE=Release "$@" >/dev/null
  cmake --build "$dir" -j"$JOBS"
}

run_tests() { # dir, extra ctest args...
  # Each test has its own PoCL cache (set in tests/CMakeLists.txt).
  local dir=$1; shift
  ctest --test-dir "$dir" -j"$JOBS" --output-on-failure --timeout 900 "$@"
}

cmd=${1:-demo}
case "$cmd" in
  deps) deps ;;
  build) deps; configure_build build -DLAM_WERROR=ON ;;
  demo)
    deps
    configure_build build
    L=./build/jobs/lamina D=build/demo
    mkdir -p "$D"
    # The main job (jobs/examples/main.json) on embedded generated meshes:
    # decompose -> edit levels -> deform the base -> rebuild with deforming
    # factors -> re-target onto compatible targets -> outputs + report.
    cp jobs/examples/main.json "$D/main.json"
    "$L" run "$D/main.json"
    log "outputs and report.jsonl in $D/out/main/ (the job: jobs/examples/main.json)"
    ;;
  test)
    if [ "${LAMINA_SKIP_SLURM:-}" = 1 ]; then deps; else deps "${TEST_PACKAGES[@]}"; fi
    log "release build (-Werror)"
    configure_build build -DLAM_WERROR=ON
    run_tests build
    log "sanitizer build (-fsanitize=address,undefined)"
    configure_build build-asan -DLAM_SANITIZE=ON -DLAM_BUILD_BENCH=OFF -DCMAKE_BUILD_TYPE=RelWithDebInfo
    ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1} \
    LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/lsan.supp:print_suppressions=0:use_tls=0} \
    UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1} \
      run_tests build-asan -LE slurm --repeat until-pass:2
    # (the Slurm test runs once, in the release build; a test that fails is
    # run once more here because LeakSanitizer's own tracer now and then
    # crashes at exit on a loaded machine: "Tracer caught signal 11")
    log "all tests passed in both builds"
    ;;
  *) echo "usage: $0 demo|test|build|deps" >&2; exit 1 ;;
esac
