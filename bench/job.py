#!/usr/bin/python3
"""The whole job against the kernel: particle-steps per second of a real job's
flow phase, run through granflow-server and the granflow client (the default
measurement set, frames every 5 time units, checkpoints every 10), beside the
kernel figure of bench/peer (bench_peer_state run: the engine's fused
Simulation::advance alone) for the same scene on the same machine.

    /usr/bin/python3 bench/job.py [--depth 5] [--flow 30] [--threads 1,2] [--repeats 3]
                                  [--build build] [--steps 3000]

The job's figure is its engine's own over the flow phase (the rate the engine
reports in its last progress: grains x flow steps / wall seconds since the
slot opened), so the settling, which both leave out, does not count; the
jobs share one settled-bed cache, so only the first settles its bed (results
are bit for bit those of a job that settles its own). Each
repeat runs the kernel and the job one after the other, per thread count;
the figures are medians over the repeats, with their spread (min-max), and
the ratio job / kernel. Run it on an otherwise idle machine.
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def kernel(args, state, threads):
    """bench_peer_state run: particle-steps per second of `steps` fused steps."""
    exe = os.path.join(REPO, args.build, "bench", "bench_peer_state")
    out = subprocess.run([exe, "run", "--data", os.path.join(state, "no-insert.data"), "--steps",
                          str(args.steps), "--threads", str(threads)],
                         capture_output=True, text=True, check=True).stdout
    line = next(x for x in out.splitlines() if x.startswith("RESULT "))
    f = dict(kv.split("=", 1) for kv in line.split()[1:])
    return float(f["grains"]) * float(f["steps"]) / float(f["seconds"])


def job(args, work, threads, repeat):
    """A job through the server and the client; its flow phase's rate."""
    server = os.path.join(REPO, args.build, "server", "granflow-server")
    client = os.path.join(REPO, args.build, "client", "granflow")
    data = os.path.join(work, f"server-{threads}-{repeat}")
    port_file = data + ".port"
    proc = subprocess.Popen([server, "--listen", "127.0.0.1:0", "--data-dir", data, "--port-file", port_file,
                             "--threads-per-job", str(threads), "--checkpoint-interval", "10",
                             "--bed-cache", os.path.join(work, "beds")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 30
        while not os.path.exists(port_file):
            if time.time() > deadline:
                raise SystemExit("job.py: the server did not start")
            time.sleep(0.05)
        address = "127.0.0.1:" + open(port_file).read().strip()
        run = lambda *a: subprocess.run([client, "--server", address, *a], capture_output=True,
                                        text=True, check=True).stdout
        job_id = run("submit", "--preset", "no-insert", "--depth", str(args.depth), "--duration",
                     str(args.flow), "--output-interval", "5").strip()
        subprocess.run([client, "--server", address, "watch", job_id], capture_output=True, check=True)
        j = json.loads(run("get", job_id, "--json"))
        if j.get("state") != "SUCCEEDED":
            raise SystemExit(f"job.py: the job ended {j.get('state')}: {j.get('error')}")
        rate = float(j["progress"]["particle_steps_per_second"])
    finally:
        proc.terminate()
        proc.wait()
    return rate


def spread(values):
    return f"{statistics.median(values):.3e} ({min(values):.3e} - {max(values):.3e})"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--depth", type=float, default=5.0)
    ap.add_argument("--flow", type=float, default=30.0, help="the job's flow time")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=3000, help="the kernel's timed steps")
    ap.add_argument("--build", default="build")
    ap.add_argument("--state", default=None, help="bench/peer's state (default out/peer/B<depth>)")
    args = ap.parse_args()
    state = args.state or os.path.join(REPO, "out", "peer", f"B{args.depth:g}")
    if not os.path.exists(os.path.join(state, "no-insert.data")):
        exe = os.path.join(REPO, args.build, "bench", "bench_peer_state")
        print(f"job.py: preparing bench/peer's state in {state}", flush=True)
        subprocess.run([exe, "prepare", "--out", state, "--depth", str(args.depth), "--variants", "no-insert"],
                       check=True, stdout=subprocess.DEVNULL)
    threads = [int(x) for x in args.threads.split(",")]
    work = tempfile.mkdtemp(prefix="granflow-job-bench.")
    kernels = {t: [] for t in threads}
    jobs = {t: [] for t in threads}
    try:
        for r in range(args.repeats):
            for t in (threads if r % 2 == 0 else list(reversed(threads))):
                kernels[t].append(kernel(args, state, t))
                jobs[t].append(job(args, work, t, r))
                print(f"repeat {r + 1}, {t} thread(s): kernel {kernels[t][-1]:.3e}, job {jobs[t][-1]:.3e} "
                      "particle-steps/s", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"\nB = {args.depth:g} no-insert ({args.repeats} repeats; medians, min - max):")
    print(f"{'threads':>8} {'kernel (bench/peer)':>34} {'job (server + client)':>34} {'job / kernel':>13}")
    for t in threads:
        ratio = statistics.median(j / k for j, k in zip(jobs[t], kernels[t]))
        print(f"{t:>8} {spread(kernels[t]):>34} {spread(jobs[t]):>34} {ratio:>13.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
