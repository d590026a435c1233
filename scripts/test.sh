#!/usr/bin/env bash
# The whole test suite: set up, build with warnings as errors, run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
# The deploy group too: the image and manifest tests (tests/CMakeLists.txt,
# deploy_*) run podman, buildah, kubectl and node.
bash scripts/setup.sh deploy
# MPI asked for, so that a machine without it fails the build instead of
# leaving out the MPI tests (tests/CMakeLists.txt, mpi_*).
BUILD_DIR="${BUILD_DIR:-build}" bash scripts/build.sh -DGRANFLOW_WERROR=ON -DGRANFLOW_MPI=ON
# Tests run two at a time on one thread each (the thread test sets its own
# count); passive waiting keeps idle OpenMP threads off the other test's core.
export OMP_NUM_THREADS=1 OMP_WAIT_POLICY=passive
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j "$(nproc)" --timeout 900
# The request resolution fuzzed for a minute (clang, ASan, UBSan, libFuzzer):
# a crash, a hang, a sanitizer report or an accepted request over a limit fails.
bash scripts/fuzz.sh "${FUZZ_SECONDS:-60}"
