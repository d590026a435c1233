#!/usr/bin/env bash
# The main job: set up, build, start granflow-server on loopback, submit the
# default scene with the client, watch it run, fetch the result and draw the
# figures. Output goes to ${OUT_DIR:-out}/: result.h5 with its ParaView
# sidecars result.xdmf and result.average.xdmf, figures/, and server/ (the
# server's journal, job directories and log).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
out="${OUT_DIR:-out}"
mkdir -p "$out"
data="$out/server"
mkdir -p "$data"
rm -f "$data/port"
# OpenMP's wait is the server's to set: it gives its engines a bounded spin
# (GOMP_SPINCOUNT=1000, server/local_executor.hpp) unless this environment
# sets OMP_WAIT_POLICY or GOMP_SPINCOUNT. Idle, passive waiting made two
# engine threads 8% slower; beside another session's busy job, libgomp's
# default 3 ms spin made them 22x slower (docs/engine.md, "What the parts cost").
./build/server/granflow-server --listen 127.0.0.1:0 --data-dir "$data" --port-file "$data/port" \
  --threads-per-job "$(nproc)" >>"$data/server.log" 2>&1 &
server_pid=$!
trap 'kill -TERM $server_pid 2>/dev/null; wait $server_pid 2>/dev/null || true' EXIT
for _ in $(seq 300); do
  [ -s "$data/port" ] && break
  kill -0 $server_pid 2>/dev/null || { cat "$data/server.log" >&2; exit 1; }
  sleep 0.1
done
[ -s "$data/port" ] || { echo "main: the server did not start" >&2; exit 1; }
export GRANFLOW_SERVER="127.0.0.1:$(cat "$data/port")"
echo "server: $GRANFLOW_SERVER (log: $(realpath "$data/server.log"))"
client=./build/client/granflow
job=$($client submit engine/scenes/channel-reduced.json --label main-job \
  --snapshot-fields fraction_large,solids_fraction)
echo "job: $job"
$client watch "$job"
# The sidecars name the HDF5 file result.h5: keep the three side by side.
$client fetch "$job" -o "$out/result.h5"
$client fetch "$job" --file xdmf -o "$out/result.xdmf"
$client fetch "$job" --file average.xdmf -o "$out/result.average.xdmf"
echo "results: $(realpath "$out/result.h5") (ParaView: $(realpath "$out/result.xdmf"))"
/usr/bin/python3 scripts/figures.py -o "$out/figures" --stair build/engine/granflow-stair \
  "$out/result.h5"
echo "figures: $(realpath "$out/figures")"
