#!/usr/bin/env bash
# CI's hardening stage: the whole test suite under AddressSanitizer and
# UndefinedBehaviorSanitizer (build-asan, cmake/sanitizers.cmake), then every libFuzzer target for a
# bounded time (scripts/fuzz.sh, build-fuzz). Needs no network: the compilers and libraries come from
# scripts/install-deps.sh. Exit status: non-zero on any failing test, sanitizer report or fuzz finding.
#
#   scripts/ci-hardening.sh [fuzz seconds per target, default $BOUNCE_FUZZ_SECONDS or 60]
set -euo pipefail
cd "$(dirname "$0")/.."
fuzz_seconds="${1:-${BOUNCE_FUZZ_SECONDS:-60}}"
start=$SECONDS

echo "ci-hardening: sanitizer build (build-asan)"
cmake -S . -B build-asan -DBOUNCE_SANITIZE=ON >/dev/null
cmake --build build-asan -j"$(nproc)"
echo "ci-hardening: ctest under ASan + UBSan"
# Both stages run whatever the first gives, so that one CI run reports every finding.
failed=()
ctest --test-dir build-asan --output-on-failure || failed+=("ctest under the sanitizers")
echo "ci-hardening: sanitizer stage took $((SECONDS - start)) s"

fuzz_start=$SECONDS
bash scripts/fuzz.sh "$fuzz_seconds" || failed+=("fuzzing")
echo "ci-hardening: fuzz stage took $((SECONDS - fuzz_start)) s; all done in $((SECONDS - start)) s"
if ((${#failed[@]})); then
  echo "ci-hardening: FAILED: ${failed[*]}" >&2
  exit 1
fi
