#!/usr/bin/python3
"""Ranks against threads on the paper's channel: one process on 1 and 2 threads
(bench_peer_state run) against 2 MPI ranks of 1 thread (bench_ranks, the same
state through DistributedRun), interleaved over the repeats.

  /usr/bin/python3 bench/ranks.py [--depths 5,20] [--steps 1000] [--repeats 3] [--build build]

The states are bench/peer's (out/peer/B<depth>/no-insert.data; bench/sizes.py
makes the deeper ones). Prints per depth the particle-steps per second of each
layout (median, min, max), 2 ranks over 2 threads, the ghosts per rank, and the
bytes a step's ghost refresh sends.
"""
import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_btl_vader_single_copy_mechanism": "none", "OMP_NUM_THREADS": "1"}


def write_preset(engine, preset, depth, work):
    """The engine's preset at that depth as work/scene.json: its path and the scene."""
    scene = json.loads(subprocess.run([engine, "preset", preset, "--depth", str(depth)],
                                      check=True, capture_output=True, text=True).stdout)
    path = os.path.join(work, "scene.json")
    with open(path, "w") as f:
        json.dump(scene, f)
    return path, scene


def end_session(p):
    """Kills what the Popen `p` started in a session of its own (mpiexec and its ranks)."""
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait()


def run(cmd, env):
    out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                         env=dict(os.environ, **env)).stdout
    m = re.search(r"RESULT .*?grains=(\d+).*?steps=(\d+) seconds=([\d.eE+-]+) discharged=(\d+)(.*)",
                  out)
    if not m:
        sys.exit(f"ranks.py: no RESULT line from {' '.join(cmd)}")
    extra = dict(kv.split("=") for kv in m.group(5).split() if "=" in kv)
    return int(m.group(1)) * int(m.group(2)) / float(m.group(3)), int(m.group(4)), extra


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depths", default="5,20")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--build", default="build")
    args = ap.parse_args()
    peer = os.path.join(args.build, "bench", "bench_peer_state")
    ranks = os.path.join(args.build, "bench", "bench_ranks")
    for exe in (peer, ranks):
        if not os.access(exe, os.X_OK):
            sys.exit(f"ranks.py: no {exe} (ninja -C {args.build} bench_peer_state bench_ranks; "
                     "bench_ranks needs -DGRANFLOW_MPI=ON)")
    layouts = {
        "1 process x 1 thread": lambda d: ([peer, "run", "--data", d, "--steps", str(args.steps),
                                            "--threads", "1"], {"OMP_NUM_THREADS": "1"}),
        "1 process x 2 threads": lambda d: ([peer, "run", "--data", d, "--steps", str(args.steps),
                                             "--threads", "2"], {"OMP_NUM_THREADS": "2"}),
        "2 ranks x 1 thread": lambda d: (["mpiexec", "-n", "2", "--bind-to", "core", ranks,
                                          "--data", d, "--steps", str(args.steps)], MPI_ENV),
    }
    for depth in args.depths.split(","):
        data = os.path.join(REPO, "out", "peer", f"B{depth}", "no-insert.data")
        if not os.path.exists(data):
            sys.exit(f"ranks.py: no {data} (bench/sizes.py --sizes {depth} makes it)")
        speed = {k: [] for k in layouts}
        info = {}
        for r in range(args.repeats):
            names = list(layouts) if r % 2 == 0 else list(layouts)[::-1]
            for name in names:
                cmd, env = layouts[name](data)
                pss, discharged, extra = run(cmd, env)
                speed[name].append(pss)
                info[name] = (discharged, extra)
                print(f"  B {depth}, repeat {r + 1}, {name}: {pss:.3e} particle-steps/s, "
                      f"discharged {discharged}", flush=True)
        print(f"\nB = {depth}, {args.steps} steps, {args.repeats} repeats, median [min, max]:")
        for name, v in speed.items():
            print(f"  {name}: {statistics.median(v) / 1e6:.2f} [{min(v) / 1e6:.2f}, "
                  f"{max(v) / 1e6:.2f}] 1e6 particle-steps/s, discharged {info[name][0]}")
        ratio = statistics.median(speed["2 ranks x 1 thread"]) / statistics.median(
            speed["1 process x 2 threads"])
        extra = info["2 ranks x 1 thread"][1]
        print(f"  2 ranks / 2 threads: {ratio:.3f}; ghosts {extra.get('ghosts')} "
              f"(most on a rank {extra.get('ghosts_max')}), imbalance {extra.get('imbalance')}, "
              f"a step's ghost refresh {int(extra.get('exchange_bytes', 0)) / 1e3:.0f} kB\n",
              flush=True)


if __name__ == "__main__":
    main()
