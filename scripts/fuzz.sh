#!/usr/bin/env bash
# Builds the libFuzzer programs (tests/fuzz/) in build-fuzz with clang++-14 and runs each for a
# bounded time: scripts/fuzz.sh [seconds per target, default 45] [target ...]
#
# Each program starts from its seeds (tests/fuzz/corpus/<target>), the kept findings
# (tests/fuzz/regressions/<target>) and, for the OpenEXR readers, ../shared/exr-corpus when it is
# there. A crash, a leak, a timeout (-timeout=10 s for one input), running out of memory
# (-rss_limit_mb=2048) or a breach of the readers' error contract fails the run (exit 1); the input
# that did it is written to build-fuzz/fuzz-out/crashes/<target>/ and named in the summary. New
# corpus entries go to build-fuzz/fuzz-out/corpus/<target>/, never into the source tree.
#
# Environment: BOUNCE_FUZZ_BUILD (the build directory), BOUNCE_FUZZ_JOBS (targets run at once,
# default: the number of cores), BOUNCE_FUZZ_ARGS (extra libFuzzer flags).
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
seconds="${1:-45}"
shift || true
all_targets=(scene obj exr_vectors exr_envmap npy)
targets=("$@")
((${#targets[@]})) || targets=("${all_targets[@]}")
build="${BOUNCE_FUZZ_BUILD:-$root/build-fuzz}"
out="$build/fuzz-out"
jobs="${BOUNCE_FUZZ_JOBS:-$(nproc)}"
shared="$root/../shared/exr-corpus"

command -v clang++-14 >/dev/null || {
  echo "fuzz: clang++-14 not found (bash scripts/install-deps.sh installs it)" >&2
  exit 2
}

echo "fuzz: building in $build"
mkdir -p "$build"
cmake -S "$root" -B "$build" -DCMAKE_CXX_COMPILER=clang++-14 -DBOUNCE_FUZZ=ON \
  -DBOUNCE_BUILD_TESTS=OFF -DCMAKE_BUILD_TYPE=Release >"$build/fuzz-configure.log" 2>&1 ||
  { cat "$build/fuzz-configure.log"; exit 2; }
cmake --build "$build" --target bounce_fuzzers -j"$(nproc)"

# -max_len per target: a little above the largest seed, so that mutations stay where the parser
# does its work (headers, keys, lines) instead of in bulk data.
max_len() {
  case "$1" in
    scene) echo 16384 ;;
    obj) echo 8192 ;;
    npy) echo 4096 ;;
    exr_vectors | exr_envmap) echo 65536 ;;
  esac
}
dict() {
  case "$1" in
    exr_vectors | exr_envmap) echo "$root/tests/fuzz/exr.dict" ;;
    *) echo "$root/tests/fuzz/$1.dict" ;;
  esac
}

run_target() {
  local t="$1" log="$out/$1.log"
  mkdir -p "$out/corpus/$t" "$out/crashes/$t"
  local dirs=("$out/corpus/$t" "$root/tests/fuzz/corpus/$t")
  [ -d "$root/tests/fuzz/regressions/$t" ] && dirs+=("$root/tests/fuzz/regressions/$t")
  if [[ "$t" == exr_* ]]; then
    if [ -d "$shared" ]; then
      dirs+=("$shared/valid" "$shared/damaged")
    else
      echo "fuzz: $t: $shared is absent, so only the shipped seeds are used" >&2
    fi
  fi
  # shellcheck disable=SC2086  # BOUNCE_FUZZ_ARGS is a list of flags
  "$build/tests/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
    -max_len="$(max_len "$t")" -dict="$(dict "$t")" -print_final_stats=1 \
    -artifact_prefix="$out/crashes/$t/" ${BOUNCE_FUZZ_ARGS:-} "${dirs[@]}" >"$log" 2>&1 &&
    echo 0 >"$out/$t.rc" || echo $? >"$out/$t.rc"
}

rm -rf "$out/crashes"
mkdir -p "$out"
echo "fuzz: ${targets[*]}: ${seconds} s each, $jobs at a time; logs in $out"
for t in "${targets[@]}"; do
  rm -f "$out/$t.rc"
  while (($(jobs -rp | wc -l) >= jobs)); do wait -n || true; done
  run_target "$t" &
done
wait

failed=0
for t in "${targets[@]}"; do
  rc=$(cat "$out/$t.rc" 2>/dev/null || echo "no exit status")
  log="$out/$t.log"
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -oE '(INITED|DONE|pulse|NEW|REDUCE) +cov: [0-9]+' "$log" | tail -1 | grep -oE '[0-9]+$' || echo "?")
  if [ "$rc" = 0 ]; then
    echo "fuzz: $t: ok, $execs inputs, $rate/s, coverage $cov"
  else
    failed=1
    echo "fuzz: $t: FAILED (exit $rc) after $execs inputs; the end of $log:"
    grep -E 'ERROR|SUMMARY|bounce fuzz|Test unit written|==[0-9]+==' "$log" | head -20 | sed 's/^/  /'
    for f in "$out/crashes/$t"/*; do
      [ -e "$f" ] && echo "  input: $f"
    done
  fi
done
((failed == 0)) || {
  echo "fuzz: failures; replay one with $build/tests/fuzz/fuzz_<target> <input>, and keep it under tests/fuzz/regressions/<target>/ once fixed" >&2
  exit 1
}
