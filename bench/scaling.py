#!/usr/bin/python3
"""A model of a run over MPI ranks, from what the split costs and what this machine measures.

The split's costs are counted, not modelled: bench_decomposition cuts the settled channel
(bench/peer's state) over R ranks by the engine's own bisection. For each R it gives the
most grains a rank steps (its own and its ghosts: work_max), the most ghosts one receives
(ghosts_max), and the most ranks one receives them from (neighbours_max). For weak
scaling it cuts the bed K times along its periodic depth (a channel K times deeper).

Per step, the slowest rank then takes

    t(R) = work_max / rate1                        the pair loop and the integration
         + neighbours_max * latency                the ghost refresh: one message each way
         + 72 B * ghosts_max / bandwidth           ... 9 doubles a ghost
         + allreduce(R)                            the rebuild test every step

rate1 is one thread's particle-steps per second on the channel at that size (bench/sizes.py,
docs/engine.md). Latency, bandwidth and the allreduce are measured here between two ranks
(bench_pingpong, shared memory). Beyond one node they are assumed: an InfiniBand HDR network,
1.5 us a message and 12 GB/s, and an allreduce of log2(nodes) network steps. The cost of a
rebuild (migrations, the ghost plan), every ~10 to 100 steps, is left out.

    /usr/bin/python3 bench/scaling.py [--build build] [--bed out/peer/B20/no-insert.data]
        [--rate1 17.78e6] [--cores-per-node 64] [--measure]

--measure runs bench_pingpong here (2 ranks); else the figures given by the flags are used.
The check against this machine: the model's 2-rank rate beside bench/ranks.py's measured one
(--measured-2 rate, from docs/engine.md's table).
"""
import argparse
import math
import os
import re
import subprocess
import sys

MPI_ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_btl_vader_single_copy_mechanism="none")


def results(text):
    rows = []
    for line in text.splitlines():
        if line.startswith("RESULT "):
            rows.append({k: float(v) for k, v in re.findall(r"(\w+)=([-\d.e+]+)", line)})
    return rows


def decomposition(build, bed, ranks, replicate=1):
    out = subprocess.run([os.path.join(build, "bench", "bench_decomposition"), bed, "--ranks",
                          ",".join(str(r) for r in ranks), "--replicate", str(replicate)],
                         check=True, capture_output=True, text=True).stdout
    return results(out)


def pingpong(build):
    out = subprocess.run(["mpiexec", "-n", "2", "--bind-to", "none",
                          os.path.join(build, "bench", "bench_pingpong")], env=MPI_ENV,
                         check=True, capture_output=True, text=True).stdout
    rows = results(out)
    by_size = {int(r["bytes"]): r["one_way_us"] for r in rows if "bytes" in r}
    allreduce = [r["allreduce_us"] for r in rows if "allreduce_us" in r][0]
    small = by_size[8]
    # Bandwidth from the largest message, its latency taken off.
    big = max(by_size)
    bandwidth = big / ((by_size[big] - small) * 1e-6) / 1e9
    return small, bandwidth, allreduce


def step_time(row, a, ranks):
    """Seconds per step of the slowest rank, and its parts."""
    nodes = max(1, math.ceil(ranks / a.cores_per_node))
    if nodes == 1:
        latency, bandwidth = a.latency_us, a.bandwidth_gbs
        allreduce = a.allreduce_us * max(1.0, math.log2(ranks)) if ranks > 1 else 0.0
    else:
        # Beyond a node the slowest rank's neighbours are taken to be across the network.
        latency, bandwidth = a.net_latency_us, a.net_bandwidth_gbs
        allreduce = (a.allreduce_us * math.log2(min(ranks, a.cores_per_node)) +
                     a.net_latency_us * math.log2(nodes))
    compute = row["work_max"] / a.rate1
    messages = row["neighbours_max"] * latency * 1e-6
    volume = 72.0 * row["ghosts_max"] / (bandwidth * 1e9)
    sync = allreduce * 1e-6
    return compute + messages + volume + sync, compute, messages + volume, sync


def table(rows, a, grains_of, title):
    print(f"\n{title}")
    print("| ranks | nodes | grains | grains per rank | imbalance | ghosts / own (worst) | "
          "neighbours | us per step | compute | ghosts | allreduce | speed-up | efficiency |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    base = None
    out = []
    for row in rows:
        r = int(row["ranks"])
        t, compute, comm, sync = step_time(row, a, r)
        grains = grains_of(row)
        one = grains / a.rate1  # one process, one thread
        if base is None:
            base = one
        speedup = one / t
        eff = speedup / r
        own = grains / r * row["imbalance"]
        print(f"| {r} | {max(1, math.ceil(r / a.cores_per_node))} | {grains:,.0f} | {grains / r:,.0f} | "
              f"{row['imbalance']:.3f} | {row['ghosts_max'] / max(own, 1):.2f} | "
              f"{int(row['neighbours_max'])} | {t * 1e6:,.1f} | {compute * 1e6:,.1f} | "
              f"{comm * 1e6:,.1f} | {sync * 1e6:,.1f} | {speedup:,.1f} | {eff:.2f} |")
        out.append((r, t, compute, comm, sync, eff))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--build", default="build")
    p.add_argument("--bed", default="out/peer/B20/no-insert.data")
    p.add_argument("--rate1", type=float, default=17.78e6,
                   help="one thread's particle-steps/s at this size (B = 20: 17.78e6)")
    p.add_argument("--cores-per-node", type=int, default=64)
    p.add_argument("--latency-us", type=float, default=0.41, help="one message, shared memory")
    p.add_argument("--bandwidth-gbs", type=float, default=23.8, help="shared memory")
    p.add_argument("--allreduce-us", type=float, default=0.47, help="2 ranks, shared memory")
    p.add_argument("--net-latency-us", type=float, default=1.5)
    p.add_argument("--net-bandwidth-gbs", type=float, default=12.0)
    p.add_argument("--measure", action="store_true", help="run bench_pingpong here first")
    p.add_argument("--measured-2", type=float, default=32.52e6,
                   help="bench/ranks.py's 2 ranks x 1 thread particle-steps/s on this bed")
    p.add_argument("--weak-per-rank", type=int, default=32,
                   help="ranks per copy of the bed in the weak scaling")
    a = p.parse_args()
    if a.measure:
        a.latency_us, a.bandwidth_gbs, a.allreduce_us = pingpong(a.build)
    print(f"this machine, 2 ranks: one message {a.latency_us:.2f} us, {a.bandwidth_gbs:.1f} GB/s, "
          f"allreduce {a.allreduce_us:.2f} us; beyond a node (assumed): {a.net_latency_us} us, "
          f"{a.net_bandwidth_gbs} GB/s; {a.cores_per_node} cores a node; one thread "
          f"{a.rate1:.4g} particle-steps/s")

    strong = [1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096]
    rows = decomposition(a.build, a.bed, strong)
    grains = rows[0]["grains"]
    s = table(rows, a, lambda r: r["grains"], f"Strong scaling: the bed of {a.bed} ({grains:,.0f} grains)")
    two = [x for x in s if x[0] == 2][0]
    predicted = grains / two[1]
    print(f"\nCheck at 2 ranks on this machine: the model gives {predicted:.4g} particle-steps/s, "
          f"bench/ranks.py measured {a.measured_2:.4g} ({a.measured_2 / predicted:.3f} of the model)")
    half = [x for x in s if x[5] < 0.5]
    if half:
        r, t, compute, comm, sync, eff = half[0]
        worst = max((compute, "the pair loop (the ghosts' and the imbalance)"),
                    (comm, "the ghost refresh"), (sync, "the allreduce"))[1]
        print(f"Efficiency falls below 0.5 at {r} ranks: {t * 1e6:.1f} us a step, most of it "
              f"{worst}.")

    print()
    weak_rows = []
    for k in (1, 4, 16, 64, 100):
        weak_rows += decomposition(a.build, a.bed, [a.weak_per_rank * k], replicate=k)
    table(weak_rows, a, lambda r: r["grains"],
          f"Weak scaling: the bed K = 1 ... 100 times along its depth, {a.weak_per_rank} ranks a copy")
    return 0


if __name__ == "__main__":
    sys.exit(main())
