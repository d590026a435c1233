#!/usr/bin/env bash
# The fuzz test of the request resolution (tests/fuzz/fuzz_resolve.cpp): builds
# it with clang, libFuzzer, AddressSanitizer and UBSan into ${FUZZ_BUILD_DIR:-build-fuzz},
# runs every regression input of tests/fuzz/corpus once, then fuzzes for
# ${1:-${FUZZ_SECONDS:-60}} seconds from that corpus and the engine's scene files.
# Fails (exit non-zero) on a crash, a hang (10 s for one input), a sanitizer
# report or an accepted request that breaks a limit; the input that did it is
# kept in ${FUZZ_BUILD_DIR}/fuzz-artifacts/.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-${FUZZ_SECONDS:-60}}"
build="${FUZZ_BUILD_DIR:-build-fuzz}"
# Warnings are GCC's to police (the main build); this build is for the sanitizers.
# -O1 with line tables: sanitizer reports with file:line, a quicker build than -O2 -g.
CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Fuzz \
  -DCMAKE_C_FLAGS_FUZZ="-O1 -gline-tables-only" -DCMAKE_CXX_FLAGS_FUZZ="-O1 -gline-tables-only" \
  -DGRANFLOW_FUZZ=ON -DGRANFLOW_NATIVE=OFF -DGRANFLOW_WERROR=OFF >/dev/null
cmake --build "$build" --target fuzz_resolve -j "$(nproc)"
fuzzer="$build/tests/fuzz/fuzz_resolve"
artifacts="$build/fuzz-artifacts"
mkdir -p "$artifacts"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp tests/fuzz/corpus/* "$work/"
for f in engine/scenes/*.json; do
  { printf 'J{"scene": '; cat "$f"; printf '}'; } > "$work/scene-$(basename "$f")"
done
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1" UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
# The dictionary puts the doubles' edges (the largest finite, subnormals, the
# values that overflowed the guard) into the mutations.
common=(-timeout=10 -rss_limit_mb=4096 -max_len=262144 -artifact_prefix="$artifacts/"
        -dict=tests/fuzz/edges.dict)
# libFuzzer's running commentary goes to a log; on a failure its end is shown.
log="$build/fuzz.log"
run() {
  if ! "$fuzzer" "${common[@]}" "$@" > "$log" 2>&1; then
    tail -n 60 "$log" >&2
    echo "fuzz: FAILED (the input is in $artifacts/, the whole log in $log)" >&2
    exit 1
  fi
}
echo "fuzz: the regression inputs and seeds ($(ls "$work" | wc -l)), once each"
run -runs=0 "$work"
echo "fuzz: $seconds s of fuzzing"
run -max_total_time="$seconds" -print_final_stats=1 "$work"
grep -E '^stat::(number_of_executed_units|new_units_added|peak_rss_mb)' "$log" | sed 's/^/fuzz: /'
echo "fuzz: no crash, hang, sanitizer report or broken limit in $seconds s"
