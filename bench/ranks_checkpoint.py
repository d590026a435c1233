#!/usr/bin/python3
"""What a checkpoint costs a run over MPI ranks: a channel preset's settling on N ranks,
checkpointed every few steps, each checkpoint's seconds as the engine logs them, for one or
more builds interleaved over the repeats.

  /usr/bin/python3 bench/ranks_checkpoint.py [--depth 20] [--ranks 2] [--every 200]
      [--steps 800] [--repeats 2] [--build build] [--build OTHER ...]

Each run is granflow-engine-mpi under mpiexec (oversubscribed, one thread per rank) on the
preset `no-insert` at that depth, checkpointed every EVERY steps and stopped at step STEPS
(--debug-stop-at-step). A checkpoint over ranks gathers the split run onto rank 0, which
writes it, and splits again; the engine logs each one's seconds ("checkpoint at step ...
in S s"). Prints, per build, every checkpoint's seconds, their median, min and max, and
whether every build wrote the same last checkpoint, byte for byte. A figure of seconds:
run it on an otherwise idle machine, or compare builds only within one run.
"""
import argparse
import filecmp
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import ranks  # bench/ranks.py, beside this one


def checkpoint_seconds(build, scene_path, args, work):
    """One run of `build`: the seconds of each checkpoint it logged, and its last checkpoint."""
    engine_mpi = os.path.abspath(os.path.join(build, "engine", "granflow-engine-mpi"))
    os.makedirs(work)
    every = args.every * args.dt
    cmd = ["mpiexec", "-n", str(args.ranks), "--oversubscribe", "--bind-to", "none", engine_mpi,
           "run", scene_path, "-o", "out.h5", "--threads", "1", "--checkpoint", "ck",
           "--checkpoint-interval", repr(every), "--debug-stop-at-step", str(args.steps)]
    log = os.path.join(work, "log")
    with open(log, "w") as out:
        p = subprocess.Popen(cmd, cwd=work, stdout=out, stderr=subprocess.STDOUT,
                             env=dict(os.environ, **ranks.MPI_ENV), start_new_session=True)
    began = time.time()
    try:
        while True:
            with open(log) as f:
                text = f.read()
            if "--debug-stop-at-step" in text:
                break
            if p.poll() is not None:
                sys.exit(f"ranks_checkpoint.py: {' '.join(cmd)} ended (rc {p.returncode}) "
                         f"before its stop:\n{text[-3000:]}")
            if time.time() - began > 3600:
                sys.exit(f"ranks_checkpoint.py: {' '.join(cmd)} did not stop within an hour")
            time.sleep(0.5)
    finally:
        ranks.end_session(p)
    found = re.findall(r"checkpoint at step \d+ .*? bytes in ([\d.]+) s", text)
    seconds = [float(s) for s in found]
    if not seconds:
        sys.exit(f"ranks_checkpoint.py: no checkpoint logged by {' '.join(cmd)}")
    return seconds, os.path.join(work, "ck")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depth", default="20")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--every", type=int, default=200, help="steps between checkpoints")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--build", action="append", help="a build folder (repeat to compare)")
    args = ap.parse_args()
    builds = args.build or ["build"]
    for b in builds:
        if not os.access(os.path.join(b, "engine", "granflow-engine-mpi"), os.X_OK):
            sys.exit(f"ranks_checkpoint.py: no granflow-engine-mpi in {b} (-DGRANFLOW_MPI=ON)")
    work = tempfile.mkdtemp(prefix="ranks-checkpoint-")
    engine = os.path.abspath(os.path.join(builds[0], "engine", "granflow-engine"))
    scene_path, scene = ranks.write_preset(engine, "no-insert", args.depth, work)
    args.dt = scene["run"]["time_step"]
    grains = sum(int(c["count"]) for c in scene["channel"]["counts"])
    print(f"B = {args.depth} no-insert, {grains} grains, {args.ranks} ranks, a checkpoint "
          f"every {args.every} steps of the settling to step {args.steps}, {args.repeats} "
          f"repeats interleaved")
    seconds = {b: [] for b in builds}
    last = {}
    for rep in range(args.repeats):
        for k, b in enumerate(builds):
            s, ck = checkpoint_seconds(b, scene_path, args, os.path.join(work, f"{k}-{rep}"))
            seconds[b] += s
            last.setdefault(b, ck)
    for b in builds:
        s = seconds[b]
        print(f"{b}: median {statistics.median(s):.3f} s, min {min(s):.3f}, max {max(s):.3f} "
              f"over {len(s)} checkpoints: {' '.join(f'{v:.3f}' for v in s)}")
    if len(builds) > 1:
        same = all(filecmp.cmp(last[builds[0]], last[b], shallow=False) for b in builds[1:])
        print("the last checkpoints: " + ("the same bytes" if same else "they differ"))


if __name__ == "__main__":
    main()
