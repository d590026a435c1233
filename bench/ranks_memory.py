#!/usr/bin/python3
"""Memory per rank: a channel preset's run in one process and over 1, 2 and 3 MPI ranks,
stopped during the settling (which is split over the ranks), each process's resident and
peak memory read from /proc.

  /usr/bin/python3 bench/ranks_memory.py [--depth 20] [--steps 300] [--ranks 1,2,3]
                                         [--build build]

Each run is granflow-engine (or granflow-engine-mpi under mpiexec, oversubscribed) on the
preset `no-insert` at that depth, on one thread, stopped at step STEPS
(--debug-stop-at-step: every rank raises SIGSTOP there). Once every rank has stopped, the
script reads each one's VmRSS (resident now) and VmHWM (the peak so far: the fill, the split)
and kills the run. Memory does not depend on the cores' speed, so the machine need not be
idle.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

import ranks  # bench/ranks.py, beside this one


def status(pid):
    """VmRSS and VmHWM of `pid` in MiB, its state letter, and its rank (None outside mpiexec)."""
    fields = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            key, _, value = line.partition(":")
            fields[key] = value.split()
    rank = None
    with open(f"/proc/{pid}/environ", "rb") as f:
        for kv in f.read().split(b"\0"):
            if kv.startswith(b"OMPI_COMM_WORLD_RANK="):
                rank = int(kv.split(b"=")[1])
    return (int(fields["VmRSS"][0]) / 1024, int(fields["VmHWM"][0]) / 1024, fields["State"][0],
            rank)


def engines_of(sid, exe_names):
    """The processes of session `sid` running one of `exe_names` (mpiexec gives its ranks
    process groups of their own)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
            exe = os.path.basename(os.readlink(f"/proc/{entry}/exe"))
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[3]) == sid and exe in exe_names:
            found.append(int(entry))
    return found


def measure(cmd, env, count, work, timeout=1800):
    """Runs `cmd` until its `count` engine processes have all stopped; their memory by rank."""
    with open(os.path.join(work, "log"), "w") as out:
        p = subprocess.Popen(cmd, cwd=work, stdout=out, stderr=subprocess.STDOUT,
                             env=dict(os.environ, **env), start_new_session=True)
    names = {"granflow-engine", "granflow-engine-mpi"}
    began = time.time()
    try:
        while True:
            if p.poll() is not None:
                with open(os.path.join(work, "log")) as f:
                    sys.exit(f"ranks_memory.py: {' '.join(cmd)} ended (rc {p.returncode}) before "
                             f"its stop:\n{f.read()[-3000:]}")
            if time.time() - began > timeout:
                sys.exit(f"ranks_memory.py: {' '.join(cmd)} did not stop within {timeout} s")
            pids = engines_of(p.pid, names)
            if len(pids) == count:
                seen = [status(pid) for pid in pids]
                if all(s[2] == "T" for s in seen):
                    return sorted((s[3] or 0, s[0], s[1]) for s in seen)
            time.sleep(0.5)
    finally:
        ranks.end_session(p)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depth", default="20")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--ranks", default="1,2,3")
    ap.add_argument("--build", default="build")
    args = ap.parse_args()
    engine = os.path.abspath(os.path.join(args.build, "engine", "granflow-engine"))
    engine_mpi = os.path.abspath(os.path.join(args.build, "engine", "granflow-engine-mpi"))
    for exe in (engine, engine_mpi):
        if not os.access(exe, os.X_OK):
            sys.exit(f"ranks_memory.py: no {exe} (granflow-engine-mpi needs -DGRANFLOW_MPI=ON)")
    work = tempfile.mkdtemp(prefix="ranks-memory-")
    scene_path, scene = ranks.write_preset(engine, "no-insert", args.depth, work)
    run = ["run", scene_path, "-o", "out.h5", "--threads", "1", "--debug-stop-at-step",
           str(args.steps)]
    env = dict(ranks.MPI_ENV, OMPI_MCA_mpi_yield_when_idle="1")
    grains = sum(int(c["count"]) for c in scene["channel"]["counts"])
    print(f"B = {args.depth} no-insert, {grains} grains, stopped at settling step {args.steps}; "
          f"MiB per process, resident now (VmRSS) and peak (VmHWM)")
    print(f"{'layout':<24} {'rank':>4} {'RSS':>8} {'peak':>8}")
    rows = [("1 process", [engine, *run], {"OMP_NUM_THREADS": "1"}, 1)]
    for r in (int(v) for v in args.ranks.split(",")):
        rows.append((f"{r} rank{'s' if r > 1 else ''}",
                     ["mpiexec", "-n", str(r), "--oversubscribe", "--bind-to", "none",
                      engine_mpi, *run], env, r))
    for name, cmd, env_of, count in rows:
        for rank, rss, peak in measure(cmd, env_of, count, work):
            print(f"{name:<24} {rank:>4} {rss:>8.1f} {peak:>8.1f}", flush=True)


if __name__ == "__main__":
    main()
