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
CC=clang CXX=clang++ cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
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
common=(-timeout=10 -rss_limit_mb=4096 -max_len=262144 -artifact_prefix="$artifacts/")
echo "fuzz: the regression inputs and seeds, once each"
"$fuzzer" "${common[@]}" -runs=0 "$work"
echo "fuzz: $seconds s of fuzzing"
"$fuzzer" "${common[@]}" -max_total_time="$seconds" -print_final_stats=1 "$work"
echo "fuzz: no crash, hang, sanitizer report or broken limit in $seconds s"
