#!/usr/bin/python3
"""Does watching a job cost the job anything? Wall time of the same run
unwatched and with N concurrent watchers, and the server's thread count.

    bench/watchers.py --server BIN --client BIN --watch-swarm BIN [--pairs 3]
                      [--watchers 1000] [--duration 300] [--workdir DIR]

One server (--max-concurrent 1, one thread per job) runs the same scene
2 x PAIRS times, alternating unwatched and watched by N streams from
watch_swarm (gRPC's callback client: one process, few threads), so slow drift
of the machine falls on both sides alike. A run's wall time is its job's
finished - started. Prints every run, then the medians, their ratio and the
server's threads idle and at most while N streams were open. Run it on an
otherwise idle machine: the ratio is the figure, not the seconds.
"""
import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "server"))
import server_test as st  # noqa: E402  (the server tests' Server and client helpers)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--server", required=True)
    p.add_argument("--client", required=True)
    p.add_argument("--watch-swarm", required=True)
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--watchers", type=int, default=1000)
    p.add_argument("--duration", type=float, default=300.0, help="time units per run (about 30 s each on one core)")
    p.add_argument("--workdir", default=None)
    a = p.parse_args()
    workdir = a.workdir or tempfile.mkdtemp(prefix="bench-watchers-")
    args = argparse.Namespace(server=a.server, client=a.client, workdir=workdir, scenario="bench",
                              fault_inject=None, hostile_client=None, watch_swarm=a.watch_swarm)
    t = st.Test(args)
    s = st.Server(t, os.path.join(t.dir, "data"), "--max-concurrent", "1")
    scene = t.scene_file("long.json", st.long_scene(a.duration))
    times = {"unwatched": [], "watched": []}
    idle = st.server_threads(s)
    peak = idle
    try:
        for i in range(2 * a.pairs):
            kind = "watched" if i % 2 else "unwatched"
            job = t.submit(s, scene, "--label", f"bench {kind} {i // 2}")
            swarm = None
            if kind == "watched":
                swarm = subprocess.Popen([a.watch_swarm, s.address, job, str(a.watchers)],
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                while swarm.poll() is None:
                    peak = max(peak, st.server_threads(s))
                    time.sleep(0.1)
                out, err = swarm.communicate()
                if swarm.returncode != 0:
                    sys.exit(f"watch_swarm failed: {out}{err}")
            j = t.wait_state(s, job, {"SUCCEEDED", "FAILED", "CANCELLED"}, timeout=3600)
            if j["state"] != "SUCCEEDED":
                sys.exit(f"job {job} ended {j['state']}: {j.get('error')}")
            wall = j["finished"] - j["started"]
            times[kind].append(wall)
            print(f"run {i + 1}: {kind:9s} {wall:7.2f} s" + (f"   ({out.strip()})" if swarm else ""),
                  flush=True)
    finally:
        s.stop()
    mu, mw = statistics.median(times["unwatched"]), statistics.median(times["watched"])
    spread = max(times["unwatched"]) / min(times["unwatched"]) - 1
    print(f"median wall time: unwatched {mu:.2f} s, with {a.watchers} watchers {mw:.2f} s; "
          f"ratio {mw / mu:.3f} (unwatched runs spread {100 * spread:.1f}%)")
    print(f"server threads: {idle} idle, {peak} at most with {a.watchers} streams open")


if __name__ == "__main__":
    main()
