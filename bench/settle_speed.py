#!/usr/bin/python3
"""The settling's speed on both cores: the first STEPS steps of a channel preset's settling
in one process on 1 and 2 threads and on 2 MPI ranks of 1 thread, interleaved.

  /usr/bin/python3 bench/settle_speed.py [--depth 5] [--steps 100000] [--repeats 1]
                                         [--build build]

Each run is granflow-engine (or granflow-engine-mpi under mpiexec) on the preset `no-insert`
at that depth, stopped at step STEPS (--debug-stop-at-step: the engine raises SIGSTOP there
and is killed). The time is from the log's "settling: slot closed" line (the fill built) to
its stop line. Prints each run, then the median per layout and the ratios to one thread.
Run it on an idle machine (pause any study server).
"""
import argparse
import datetime
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import ranks  # bench/ranks.py, beside this one

ENV = dict(ranks.MPI_ENV, OMPI_MCA_mpi_yield_when_idle="1")  # bench/ranks.py's
STAMP = re.compile(r"^\[(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d+)\]")


def stamp(log, pattern):
    for line in log.splitlines():
        if pattern in line:
            m = STAMP.match(line)
            if m:
                return datetime.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S.%f")
    return None


def timed(cmd, env, steps, work):
    log_path = os.path.join(work, "log")
    stop = f"--debug-stop-at-step {steps}: stopping"
    with open(log_path, "w") as out:
        p = subprocess.Popen(cmd + ["--debug-stop-at-step", str(steps)], cwd=work, stdout=out,
                             stderr=subprocess.STDOUT, env=dict(os.environ, **env),
                             start_new_session=True)
    try:
        while p.poll() is None:
            with open(log_path) as f:
                if stop in f.read():
                    break
            time.sleep(0.2)
    finally:
        ranks.end_session(p)
    with open(log_path) as f:
        log = f.read()
    a, b = stamp(log, "settling: slot closed"), stamp(log, stop)
    if a is None or b is None:
        sys.exit(f"settle_speed.py: {' '.join(cmd)} did not reach step {steps}:\n{log[-3000:]}")
    return (b - a).total_seconds()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depth", default="5")
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--build", default="build")
    args = ap.parse_args()
    engine = os.path.join(args.build, "engine", "granflow-engine")
    engine_mpi = os.path.join(args.build, "engine", "granflow-engine-mpi")
    for exe in (engine, engine_mpi):
        if not os.access(exe, os.X_OK):
            sys.exit(f"settle_speed.py: no {exe} (granflow-engine-mpi needs -DGRANFLOW_MPI=ON)")
    engine, engine_mpi = os.path.abspath(engine), os.path.abspath(engine_mpi)
    work = tempfile.mkdtemp(prefix="settle-speed-")
    scene_path, scene = ranks.write_preset(engine, "no-insert", args.depth, work)
    run = ["run", scene_path, "-o", "out.h5"]
    layouts = {
        "1 process x 1 thread": ([engine, *run, "--threads", "1"], {"OMP_NUM_THREADS": "1"}),
        "1 process x 2 threads": ([engine, *run, "--threads", "2"], {"OMP_NUM_THREADS": "2"}),
        "2 ranks x 1 thread": (["mpiexec", "-n", "2", "--bind-to", "none", engine_mpi, *run,
                                "--threads", "1"], ENV),
    }
    seconds = {k: [] for k in layouts}
    for r in range(args.repeats):
        names = list(layouts) if r % 2 == 0 else list(layouts)[::-1]
        for name in names:
            cmd, env = layouts[name]
            s = timed(cmd, env, args.steps, work)
            seconds[name].append(s)
            print(f"  repeat {r + 1}, {name}: {s:.2f} s", flush=True)
    one = statistics.median(seconds["1 process x 1 thread"])
    print(f"\nB = {args.depth}, the settling's first {args.steps} steps, "
          f"{args.repeats} repeats, median [min, max]:")
    for name, v in seconds.items():
        m = statistics.median(v)
        print(f"  {name}: {m:.2f} s [{min(v):.2f}, {max(v):.2f}], {one / m:.2f}x one thread")


if __name__ == "__main__":
    main()
