#!/usr/bin/python3
"""Interleaved A/B of two granflow builds on the peer benchmark's channel.

Times bench_peer_state of build A and of build B from the same prepared
state (bench/peer/run.py's states: the paper's channel at depth B after
settling and --flow time units of flow), alternating A, B, A, B, ... so that
a change in the machine's load falls on both, and prints per variant and
thread count the particle-steps per second of each (median, min, max), the
ratio B / A of the medians and the spread. For a change that must not cost
speed (issue 21's redesign): A the commit before, B the change.

  /usr/bin/python3 bench/peer/ab.py A_EXE B_EXE [--state DIR] [--variants no-insert,two-inserts-L15]
      [--threads 1,2] [--steps 2000] [--repeats 5]

A_EXE, B_EXE: the bench_peer_state binaries (e.g. build-old/bench/bench_peer_state).
The states come from run.py (run it once with --codes granflow); --state
defaults to run.py's out/peer/B5.
"""
import argparse
import os
import re
import statistics
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(exe, data, steps, threads):
    out = subprocess.run([exe, "run", "--data", data, "--steps", str(steps), "--threads", str(threads),
                          "--skin", "0.1"], capture_output=True, text=True,
                         env=dict(os.environ, OMP_NUM_THREADS=str(threads)), check=True).stdout
    m = re.search(r"RESULT grains=(\d+) fixed=(\d+) steps=(\d+) seconds=([\d.eE+-]+) discharged=(-?\d+)", out)
    if not m:
        sys.exit(f"ab.py: no RESULT line from {exe}")
    return int(m.group(1)) * int(m.group(3)) / float(m.group(4)), int(m.group(5))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--state", default=os.path.join(REPO, "out", "peer", "B5"))
    ap.add_argument("--variants", default="no-insert,two-inserts-L15")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"A: {args.a}\nB: {args.b}\nload average before: {os.getloadavg()[0]:.2f}")
    print(f"{'variant':<18} {'thr':>3} {'A median':>10} {'B median':>10} {'B/A':>6}  "
          f"{'A min-max':>19} {'B min-max':>19}  discharged A/B")
    for v in args.variants.split(","):
        data = os.path.join(args.state, v + ".data")
        if not os.path.exists(data):
            sys.exit(f"ab.py: no state {data}: /usr/bin/python3 bench/peer/run.py --codes granflow first")
        for t in (int(x) for x in args.threads.split(",")):
            rates = {"a": [], "b": []}
            passes = {}
            for _ in range(args.repeats):
                for side in ("a", "b"):
                    rate, discharged = run(getattr(args, side), data, args.steps, t)
                    rates[side].append(rate)
                    passes[side] = discharged
            ma, mb = statistics.median(rates["a"]), statistics.median(rates["b"])
            print(f"{v:<18} {t:>3} {ma:>10.4g} {mb:>10.4g} {mb / ma:>6.3f}  "
                  f"{min(rates['a']):>9.4g}-{max(rates['a']):<9.4g} {min(rates['b']):>9.4g}-{max(rates['b']):<9.4g}"
                  f"  {passes['a']}/{passes['b']}", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
