#!/usr/bin/python3
"""The communication of a run over 2 to 8 ranks, measured, against what the
scaling model counts (bench/scaling.py takes its ghosts from bench_decomposition).

  /usr/bin/python3 bench/ranks_counts.py [--depths 5,20] [--ranks 2,3,4,6,8] [--steps 200]
                                         [--build build]

For each depth and rank count it runs bench_ranks (the channel state of bench/peer through
DistributedRun; oversubscribed on this 2-core machine, so its wall time is not a speed and
is not printed) and bench_decomposition on the same state, and prints per rank count:
  - the ghosts over the ranks and on the rank with the most, measured at the end of the
    run and counted by the model's split of the state at its start;
  - the bytes one step's ghost refresh sends, per rank (mean over the ranks), measured,
    and the model's 72 bytes a ghost (9 doubles) times its count;
  - the grains that changed rank per step per rank (the rebuilds' migrations, which the
    model leaves out), and the imbalance at the end.
"""
import argparse
import os
import re
import subprocess
import sys

import ranks  # bench/ranks.py, beside this one

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# ranks.py's, and oversubscribed: the waiting ranks yield, the threads sleep.
MPI_ENV = dict(ranks.MPI_ENV, OMPI_MCA_mpi_yield_when_idle="1", OMP_WAIT_POLICY="passive")
GHOST_BYTES = 72  # 9 doubles: position, velocity, angular velocity (Exchange::refresh_ghosts)


def fields(line):
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


def measured(build, data, ranks, steps):
    cmd = ["mpiexec", "-n", str(ranks), "--oversubscribe", "--bind-to", "none",
           os.path.join(build, "bench", "bench_ranks"), "--data", data, "--steps", str(steps)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, **MPI_ENV))
    m = re.search(r"^RESULT .*$", out.stdout, re.M)
    if out.returncode != 0 or not m:
        sys.exit(f"ranks_counts.py: {' '.join(cmd)} failed:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
    return fields(m.group(0))


def counted(build, data, ranks):
    cmd = [os.path.join(build, "bench", "bench_decomposition"), data, "--ranks",
           ",".join(str(r) for r in ranks)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    rows = [fields(line) for line in out.splitlines() if line.startswith("RESULT ")]
    return {int(r["ranks"]): r for r in rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depths", default="5,20")
    ap.add_argument("--ranks", default="2,3,4,6,8")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--build", default="build")
    args = ap.parse_args()
    for exe in ("bench_ranks", "bench_decomposition"):
        if not os.access(os.path.join(args.build, "bench", exe), os.X_OK):
            sys.exit(f"ranks_counts.py: no {args.build}/bench/{exe} (ninja -C {args.build} "
                     "bench_ranks bench_decomposition; bench_ranks needs -DGRANFLOW_MPI=ON)")
    ranks = [int(r) for r in args.ranks.split(",")]
    for depth in args.depths.split(","):
        data = os.path.join(REPO, "out", "peer", f"B{depth}", "no-insert.data")
        if not os.path.exists(data):
            sys.exit(f"ranks_counts.py: no {data} (bench/sizes.py --sizes {depth} makes it)")
        model = counted(args.build, data, ranks)
        print(f"\nB = {depth}, {args.steps} steps:\n")
        print("| ranks | ghosts, measured | ghosts, counted | most on a rank, measured | "
              "counted | refresh per rank per step, measured | counted | migrants per rank "
              "per step | imbalance |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in ranks:
            got = measured(args.build, data, r, args.steps)
            want = model[r]
            ghosts_counted = float(want["ghosts_mean"]) * r
            print(f"| {r} | {int(got['ghosts']):,} | {ghosts_counted:,.0f} | "
                  f"{int(got['ghosts_max']):,} | {int(want['ghosts_max']):,} | "
                  f"{int(got['exchange_bytes']) / r / 1e3:.1f} kB | "
                  f"{GHOST_BYTES * float(want['ghosts_mean']) / 1e3:.1f} kB | "
                  f"{int(got['migrated']) / r / args.steps:.3f} | {float(got['imbalance']):.4f} |",
                  flush=True)


if __name__ == "__main__":
    main()
