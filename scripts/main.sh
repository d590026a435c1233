#!/usr/bin/env bash
# The main job: set up, build, run the default scene with the engine, and say
# where the results went. Output goes to ${OUT_DIR:-out}/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
out="${OUT_DIR:-out}"
mkdir -p "$out"
# Passive waiting: an OpenMP thread that spins while the other core is busy
# elsewhere stalls the step loop.
OMP_WAIT_POLICY=passive ./build/engine/granflow-engine run engine/scenes/channel-reduced.json \
  -o "$out/channel.h5" --threads "$(nproc)"
echo "results: $(realpath "$out/channel.h5") (ParaView: $(realpath "$out/channel.xdmf"))"
/usr/bin/python3 scripts/figures.py -o "$out/figures" --stair build/engine/granflow-stair \
  "$out/channel.h5"
echo "figures: $(realpath "$out/figures")"
