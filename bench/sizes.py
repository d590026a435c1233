#!/usr/bin/python3
"""Speed and memory at every size: the paper's channel from B = 2.5 to B = 80.

Times granflow's kernel (bench_peer_state run, the peer benchmark's timed run,
bench/peer/README.md) on the no-insert channel at each depth B, on 1 and 2
threads, interleaved over the repeats, and prints per size the particle-steps
per second (median and range), the 2-thread speed-up (median of each repeat's
own ratio), the peak memory and the memory per grain, and each size's speed
against the median over the sizes.

  /usr/bin/python3 bench/sizes.py [--sizes 2.5,3,5,10,20,40,80] [--threads 1,2]
      [--steps 2000] [--repeats 3] [--build build] [--state-root out/peer]
      [--plot FILE.png] [--json FILE.json]

The states. B = 5 is bench/peer's state (bench_peer_state prepare --depth 5:
settled, then 10 time units of flow); a depth that is not a multiple of 5 is
prepared the same way at its own depth (out/peer/B<B>); a multiple of 5 above 5
is the B = 5 state repeated along z, the channel's periodic direction (copy k
shifted by 5 k), which is a state of the deeper channel with the same bed, the
same contacts per grain and the same discharge per unit depth, without settling
2e5 grains. Its copies start identical; the dynamics are the deeper channel's all
the same (no force sees the period), and the timing depends on the number of
grains and contacts, not on their values.

Memory: GNU time's peak RSS of the process (KiB), which includes the binary and
its libraries; "per grain" is the peak over the grains, and the marginal bytes
per grain is the slope of a least-squares line of peak RSS against grains over
the sizes (what one more grain costs).
"""
import argparse
import json
import os
import re
import statistics
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE_DEPTH = 5


def tile(src, dst, copies):
    """Writes src (a bench_peer_state data file at depth BASE_DEPTH) repeated copies times along z."""
    with open(src) as f:
        lines = f.read().split("\n")
    header = lines[0]
    m = re.search(r"depth=([\d.eE+-]+)", header)
    if not m or float(m.group(1)) != BASE_DEPTH:
        sys.exit(f"sizes.py: {src} is not a state at depth {BASE_DEPTH}")
    depth = float(m.group(1))
    atoms, velocities, section = [], [], None
    for line in lines[1:]:
        if line.startswith("Atoms"):
            section = atoms
            continue
        if line.startswith("Velocities"):
            section = velocities
            continue
        if section is not None and line.strip():
            section.append(line.split())
    n = len(atoms)
    if n == 0 or len(velocities) != n:
        sys.exit(f"sizes.py: {src}: {n} atoms and {len(velocities)} velocities")
    out = [header.replace(m.group(0), f"depth={depth * copies:.17g}"), "",
           f"{n * copies} atoms", "3 atom types", ""]
    for line in lines[1:]:
        if line.endswith("xlo xhi") or line.endswith("ylo yhi"):
            out.append(line)
    out += [f"0 {depth * copies:.17g} zlo zhi", "", "Atoms # sphere", ""]
    for k in range(copies):
        for a in atoms:
            z = float(a[6]) + k * depth
            out.append(" ".join([str(int(a[0]) + k * n)] + a[1:6] + [repr(z)] + a[7:]))
    out += ["", "Velocities", ""]
    for k in range(copies):
        for v in velocities:
            out.append(" ".join([str(int(v[0]) + k * n)] + v[1:]))
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    with open(dst + ".tmp", "w") as f:
        f.write("\n".join(out) + "\n")
    os.replace(dst + ".tmp", dst)


def state(args, exe, depth):
    """The no-insert state at this depth, made if it is missing."""
    name = f"B{depth:g}"
    path = os.path.join(args.state_root, name, "no-insert.data")
    if os.path.exists(path):
        return path
    base = os.path.join(args.state_root, f"B{BASE_DEPTH}", "no-insert.data")
    copies = depth / BASE_DEPTH
    if depth > BASE_DEPTH and copies == int(copies):
        print(f"  {name}: the B = {BASE_DEPTH} state repeated {int(copies)} times along z",
              flush=True)
        if not os.path.exists(base):
            state(args, exe, BASE_DEPTH)
        tile(base, path, int(copies))
    else:
        print(f"  {name}: bench_peer_state prepare --depth {depth:g} (settle and 10 of flow)",
              flush=True)
        subprocess.run([exe, "prepare", "--out", os.path.dirname(path), "--depth", f"{depth:g}",
                        "--variants", "no-insert", "--threads", "2"], check=True,
                       stdout=subprocess.DEVNULL)
    return path


def timed(exe, data, steps, threads, cpu):
    rss = data + f".rss.{threads}"
    cmd = ([] if cpu is None else ["taskset", "-c", str(cpu)]) + [
        "/usr/bin/time", "-f", "%M", "-o", rss, exe, "run", "--data", data, "--steps", str(steps),
        "--threads", str(threads), "--skin", "0.1"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                         env=dict(os.environ, OMP_NUM_THREADS=str(threads))).stdout
    m = re.search(r"RESULT grains=(\d+) fixed=\d+ steps=(\d+) seconds=([\d.eE+-]+)", out)
    if not m:
        sys.exit(f"sizes.py: no RESULT line from {exe} on {data}")
    with open(rss) as f:
        kib = int([w for w in f.read().split() if w.isdigit()][-1])
    os.remove(rss)
    grains = int(m.group(1))
    return grains, grains * int(m.group(2)) / float(m.group(3)), kib


def fit_line(xs, ys):
    """Least-squares slope and intercept of ys against xs."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    slope = (sum((x - mx) * (y - my) for x, y in zip(xs, ys)) /
             sum((x - mx) ** 2 for x in xs))
    return slope, my - slope * mx


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2.5,3,5,10,20,40,80",
                    help="channel depths B (above 2.2: the engine refuses a periodic depth that "
                    "lets a grain meet its own image)")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--build", default="build")
    ap.add_argument("--state-root", default=os.path.join(REPO, "out", "peer"))
    ap.add_argument("--plot", default="")
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    exe = os.path.join(args.build, "bench", "bench_peer_state")
    if not os.access(exe, os.X_OK):
        sys.exit(f"sizes.py: no {exe} (build it: ninja -C {args.build} bench_peer_state)")
    sizes = [float(s) for s in args.sizes.split(",")]
    threads = [int(t) for t in args.threads.split(",")]
    ncpu = os.cpu_count() or 1
    print("states:", flush=True)
    data = {b: state(args, exe, b) for b in sizes}

    speed = {(b, t): [] for b in sizes for t in threads}
    ratio = {b: [] for b in sizes}
    rss = {(b, t): [] for b in sizes for t in threads}
    grains = {}
    for r in range(args.repeats):
        order = threads if r % 2 == 0 else threads[::-1]
        for b in (sizes if r % 2 == 0 else sizes[::-1]):
            got = {}
            for t in order:
                n, pss, kib = timed(exe, data[b], args.steps, t, r % ncpu if t == 1 else None)
                grains[b] = n
                speed[(b, t)].append(pss)
                rss[(b, t)].append(kib)
                got[t] = pss
                print(f"  repeat {r + 1}: B {b:g}, {n} grains, {t} thread(s): {pss:.3e} "
                      f"particle-steps/s, peak {kib / 1024:.0f} MiB", flush=True)
            if 1 in got and 2 in got:
                ratio[b].append(got[2] / got[1])

    med = {k: statistics.median(v) for k, v in speed.items()}
    ref = {t: statistics.median(med[(b, t)] for b in sizes) for t in threads}
    peak = {b: max(max(rss[(b, t)]) for t in threads) for b in sizes}
    slope, icept = fit_line([grains[b] for b in sizes], [peak[b] * 1024.0 for b in sizes]) \
        if len(sizes) > 1 else (float("nan"), float("nan"))

    print(f"\nbench/sizes.py: no-insert channel, {args.steps} steps, {args.repeats} repeats, "
          f"median [min, max]; 'of median': against the median over the sizes\n")
    head = "| B | grains |"
    rule = "|---|---|"
    for t in threads:
        head += f" {t} thread{'s' if t > 1 else ''} [1e6 p-s/s] | of median |"
        rule += "---|---|"
    head += " 2 / 1 | peak RSS [MiB] | RSS per grain [B] |"
    rule += "---|---|---|"
    print(head)
    print(rule)
    rows = []
    for b in sizes:
        line = f"| {b:g} | {grains[b]} |"
        row = {"depth": b, "grains": grains[b], "peak_rss_kib": peak[b]}
        for t in threads:
            v = speed[(b, t)]
            line += (f" {med[(b, t)] / 1e6:.2f} [{min(v) / 1e6:.2f}, {max(v) / 1e6:.2f}] |"
                     f" {med[(b, t)] / ref[t]:.3f} |")
            row[f"pss_{t}"] = v
        s = statistics.median(ratio[b]) if ratio[b] else float("nan")
        row["speedup"] = ratio[b]
        line += f" {s:.2f} | {peak[b] / 1024:.0f} | {peak[b] * 1024 / grains[b]:.0f} |"
        print(line)
        rows.append(row)
    print(f"\nmarginal memory: {slope:.0f} bytes per grain (least squares of peak RSS over the "
          f"sizes; intercept {icept / 2**20:.0f} MiB)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"steps": args.steps, "repeats": args.repeats, "rows": rows,
                       "bytes_per_grain": slope, "intercept_bytes": icept}, f, indent=1)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        xs = [grains[b] for b in sizes]
        for t in threads:
            a1.errorbar(xs, [med[(b, t)] / 1e6 for b in sizes],
                        yerr=[[(med[(b, t)] - min(speed[(b, t)])) / 1e6 for b in sizes],
                              [(max(speed[(b, t)]) - med[(b, t)]) / 1e6 for b in sizes]],
                        marker="o", capsize=3, label=f"{t} thread{'s' if t > 1 else ''}")
        a1.set_xscale("log")
        a1.set_ylim(bottom=0)
        a1.set_xlabel("grains")
        a1.set_ylabel("1e6 particle-steps per second")
        a1.legend()
        a1.set_title("speed (median, range)")
        a2.plot(xs, [peak[b] * 1024 / grains[b] for b in sizes], marker="o", label="peak / grains")
        a2.axhline(slope, color="grey", ls="--", label=f"marginal {slope:.0f} B")
        a2.set_xscale("log")
        a2.set_yscale("log")
        a2.set_xlabel("grains")
        a2.set_ylabel("bytes per grain")
        a2.legend()
        a2.set_title("memory")
        for b, x in zip(sizes, xs):
            a1.annotate(f"B={b:g}", (x, med[(b, threads[0])] / 1e6), textcoords="offset points",
                        xytext=(0, -12), fontsize=7, ha="center")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print("wrote", args.plot)


if __name__ == "__main__":
    main()
