#!/usr/bin/python3
"""Peer benchmark: granflow against LAMMPS and LIGGGHTS on the paper's channel.

One invocation prepares (or reuses) the channel's state with granflow, runs
each code from that same state for --steps steps with 1 and with 2 workers
(granflow: OpenMP threads; LAMMPS and LIGGGHTS: MPI ranks), --repeats times
each, and prints for each code and variant the particle-steps per second
(median, min, max), the peak memory (max resident set, summed over MPI
ranks), the ratios granflow / peer, and the grains discharged through the slot
during the timed steps, side by side. See bench/peer/README.md.

  /usr/bin/python3 bench/peer/run.py [--depth 5] [--steps 5000] [--repeats 3]
      [--variants no-insert,two-inserts-L15] [--workers 1,2]
      [--codes granflow,lammps,liggghts] [--skin-granflow 0.1]
      [--skin-lammps 0.1] [--skin-liggghts 0.1] [--scan-skins 0.1,0.2,0.3]
      [--state DIR] [--build build-pr] [--settle-ke 1e-2] [--flow 10]

The scene (Debnath, sec. 2, at depth B): walls at x = 0 and x = 2W = 50,
periodic y (H = 60) and z (B), gravity -y (g = 1), a bottom plate at y = 0
with a slot of width 10 centred at x = 25; species d = 1 and 0.5, density 1;
linear spring-dashpot k_n = 2e5, k_t = 2/7 k_n, gamma_n = 50 (on m_eff),
gamma_t = 0, mu = 0.5, dt = 1e-4; the variant two-inserts-L15 adds two
cylinders D = 15 at (12.5, 15) and (37.5, 15) coated with fixed spheres d = 1.

How each code models it:
  granflow  the preset itself: plane walls, the slotted plate (faces and rim
            edges of a zero-thickness sheet; with y periodic it is also the
            roof of the channel below), the coating as fixed spheres.
  LAMMPS    pair gran/hooke/history; fix wall/gran hooke/history xplane for
            the walls; the plate as two fix wall/gran/region on zero-thickness
            block regions (side out) - the closest point of a block of zero
            height is the closest point of the rectangle, face or rim edge,
            exactly granflow's plate (a union region in one fix gave NaN in
            this LAMMPS version, so two fixes); the coating as atoms of type 3
            in fix freeze (pair gran then takes m_eff = m_grain, a body of
            infinite mass, as granflow does) and outside nve/sphere.
  LIGGGHTS  pair gran model hooke/stiffness tangential history (see below);
            fix wall/gran primitive xplane for the walls; the plate as an STL
            mesh of two rectangles (triangles of side 1: LIGGGHTS 3.8's mesh
            topology check asserts on triangles larger than the box's bins)
            with fix mesh/surface + fix wall/gran mesh; the coating as frozen
            atoms as in LAMMPS (LIGGGHTS's pair gran reads fix freeze the same
            way).
Both peers see the state shifted by H/2 in y (displace_atoms), so that the
plate lies in the middle of their box rather than on its periodic face; the
periodic y makes the shift a change of origin only. Slot passages are counted
as the drop of sum floor((y_unwrapped - y_plate) / H) over the grains, the
number of downward crossings of the plate's plane (through the slot: the
plate is closed elsewhere), which is granflow's wrap counter.

Damping conventions. granflow and LAMMPS gran/hooke/history both use
f_n = k_n delta - m_eff gamma_n v_n (gamma_n in 1/time, times m_eff).
LIGGGHTS hooke/stiffness takes k_n, k_t ("kn", "kt") in force/distance and,
without absolute_damping, gamma_n = m_eff * gamman (normal_model_hooke_stiffness.h:
gamman = meff * gamma_n[itype][jtype]; Fn_damping = -gamman * vn): the same
convention, so the same numbers (gamman = 50, gammat = 0). With
absolute_damping on, gamman_abs would be m_eff * 50 and could not be one number
per type pair for the bidisperse pairs: left off. All three cap the tangential
force at mu |f_n| with f_n including the damping, let f_n go tensile at the
end of a contact (LIGGGHTS limitForce off, its default), project the stored
tangential displacement into the contact plane each step (granflow rotates it,
keeping its length: a difference of second order in the rotation per step),
and, on a wall, use m_eff = m_grain. The torque arm is r_i in granflow and
LAMMPS and the contact radius (r_i - delta/2) in LIGGGHTS: a relative
difference of delta/d ~ 1e-3.
"""
import argparse
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# The paper's parameters (preset_scene in engine/scenefile; Silbert et al. 2001).
K_N = 2e5
K_T = 2.0 / 7.0 * K_N
GAMMA_N = 50.0
GAMMA_T = 0.0
MU = 0.5
DT = 1e-4
WIDTH = 50.0    # 2W
HEIGHT = 60.0   # H
SLOT = 10.0     # d_E, centred at x = W
NTYPES = 3      # 1 large, 2 small, 3 coating (frozen)
Y_SHIFT = HEIGHT / 2  # the peers' plate lies at y = H/2


def sh(cmd, cwd=None, log=None, env=None):
    """Runs cmd (a list); returns its stdout, raising with the tail on failure."""
    p = subprocess.run(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if log:
        with open(log, "w") as f:
            f.write(p.stdout)
    if p.returncode != 0:
        tail = "\n".join(p.stdout.splitlines()[-25:])
        raise RuntimeError(f"{' '.join(cmd)} failed ({p.returncode}) in {cwd}:\n{tail}")
    return p.stdout


def read_meta(path):
    meta = {}
    with open(path) as f:
        for line in f:
            if "=" in line:
                k, v = line.split("=", 1)
                meta[k.strip()] = v.strip()
    return meta


def count_types(data_path):
    """The data file's atoms by type: {"1": large, "2": small, "3": coating}."""
    counts = {}
    with open(data_path) as f:
        section = None
        for line in f:
            s = line.split()
            if line.startswith("Atoms"):
                section = "atoms"
            elif line.startswith("Velocities"):
                break
            elif section == "atoms" and len(s) >= 7:
                counts[s[1]] = counts.get(s[1], 0) + 1
    return counts


def count_fixed(data_path):
    return count_types(data_path).get("3", 0)


def state_meta(state, variant):
    """The state's .meta (bench_peer_state prepare); for a state without one
    (bench/sizes.py writes none), the counts from its data file and no
    discharge statistics."""
    path = os.path.join(state, variant + ".meta")
    if os.path.exists(path):
        return read_meta(path)
    c = count_types(os.path.join(state, variant + ".data"))
    large, small, fixed = c.get("1", 0), c.get("2", 0), c.get("3", 0)
    return {"grains": str(large + small), "large": str(large), "small": str(small),
            "fixed": str(fixed), "window": "-", "window_counts": "not known (no .meta)"}


# ---------------------------------------------------------------- inputs

def state_block(data, skin):
    """Both peers' input: the state from the data file, moved so that the plate
    lies at y = H/2 instead of the periodic face y = 0 (a change of origin),
    the groups, and the neighbour list (no coating-coating pairs)."""
    return f"""read_data {data}
# The plate at y = H/2 instead of the periodic face y = 0 (a change of origin).
displace_atoms all move 0 {Y_SHIFT:.17g} 0 units box
group coat type 3
group mobile type 1 2
neighbor {skin:g} bin
neigh_modify delay 0 every 1 check yes exclude group coat coat
"""


def passes_block(steps):
    """Both peers' input: slot passages (downward crossings of the plate's
    plane, from the unwrapped y) reported after the run of `steps`."""
    return f"""compute yu mobile property/atom yu
variable passes atom floor((c_yu-{Y_SHIFT:.17g})/{HEIGHT:.17g})
compute passes mobile reduce sum v_passes
thermo_style custom step atoms c_passes
thermo_modify norm no
thermo {steps}
run {steps}
"""

def input_head(code, depth):
    """The lines both inputs begin with: granular spheres in reduced units,
    walls in x, periodic in y and z."""
    return f"""# {code} side of bench/peer/run.py (generated): the channel at depth {depth:g}.
units lj
atom_style sphere
atom_modify map array
boundary f p p
"""


def lammps_input(data, depth, steps, skin, fixed):
    yp = Y_SHIFT
    law = f"{K_N:.17g} {K_T:.17g} {GAMMA_N:.17g} {GAMMA_T:.17g} {MU:.17g} 1"
    lo, hi = WIDTH / 2 - SLOT / 2, WIDTH / 2 + SLOT / 2
    frozen = "fix freeze coat freeze\n" if fixed else ""
    return f"""{input_head("LAMMPS", depth)}comm_modify vel yes
# Split along x (the scene is symmetric about x = W): ranks get equal work.
processors * 1 1
{state_block(data, skin)}# f_n = k_n delta - m_eff gamma_n v_n, as granflow; dampflag 1 (gamma_t = 0 anyway).
pair_style gran/hooke/history {law}
pair_coeff * *
fix walls mobile wall/gran hooke/history {law} xplane 0 {WIDTH:.17g}
# The plate: two zero-thickness blocks beside the slot, met from outside.
region plate_l block INF {lo:.17g} {yp:.17g} {yp:.17g} INF INF side out units box
region plate_r block {hi:.17g} INF {yp:.17g} {yp:.17g} INF INF side out units box
fix plate_l mobile wall/gran/region hooke/history {law} region plate_l
fix plate_r mobile wall/gran/region hooke/history {law} region plate_r
fix gravity mobile gravity 1.0 vector 0 -1 0
fix integrate mobile nve/sphere
{frozen}timestep {DT:g}
# Slot passages: downward crossings of the plate's plane.
{passes_block(steps)}"""


def liggghts_input(data, depth, steps, skin, fixed, stl):
    def per_pair(v):
        return " ".join([f"{v:.17g}"] * (NTYPES * NTYPES))

    model = "model hooke/stiffness tangential history"
    frozen = "fix freeze coat freeze\n" if fixed else ""
    return f"""{input_head("LIGGGHTS", depth)}newton off
communicate single vel yes
processors * 1 1
{state_block(data, skin)}# hooke/stiffness without absolute_damping: F_n = kn delta - m_eff gamman v_n,
# LAMMPS's and granflow's convention, so the same numbers.
fix m1 all property/global kn peratomtypepair {NTYPES} {per_pair(K_N)}
fix m2 all property/global kt peratomtypepair {NTYPES} {per_pair(K_T)}
fix m3 all property/global gamman peratomtypepair {NTYPES} {per_pair(GAMMA_N)}
fix m4 all property/global gammat peratomtypepair {NTYPES} {per_pair(GAMMA_T)}
fix m5 all property/global coefficientFriction peratomtypepair {NTYPES} {per_pair(MU)}
pair_style gran {model}
pair_coeff * *
timestep {DT:g}
fix wall_lo mobile wall/gran {model} primitive type 1 xplane 0.0
fix wall_hi mobile wall/gran {model} primitive type 1 xplane {WIDTH:.17g}
fix plate all mesh/surface file {stl} type 1
fix plate_wall mobile wall/gran {model} mesh n_meshes 1 meshes plate
fix gravity mobile gravity 1.0 vector 0.0 -1.0 0.0
fix integrate mobile nve/sphere
{frozen}{passes_block(steps)}"""


def write_plate_stl(path, depth, size=5):
    """The plate beside the slot at y = H/2, in triangles of side ~size."""
    y = Y_SHIFT
    with open(path, "w") as f:
        f.write("solid plate\n")
        for x0, x1 in ((0.0, WIDTH / 2 - SLOT / 2), (WIDTH / 2 + SLOT / 2, WIDTH)):
            nx = max(1, round((x1 - x0) / size))
            nz = max(1, round(depth / size))
            for i in range(nx):
                a, b = x0 + (x1 - x0) * i / nx, x0 + (x1 - x0) * (i + 1) / nx
                for k in range(nz):
                    c, d = depth * k / nz, depth * (k + 1) / nz
                    for tri in (((a, y, c), (b, y, d), (b, y, c)), ((a, y, c), (a, y, d), (b, y, d))):
                        f.write(" facet normal 0 1 0\n  outer loop\n")
                        for p in tri:
                            f.write("   vertex %.17g %.17g %.17g\n" % p)
                        f.write("  endloop\n endfacet\n")
        f.write("endsolid plate\n")


# ---------------------------------------------------------------- runs

def rss_total_kib(prefix):
    """Sum of the max RSS of each rank (GNU time %M, KiB) written to prefix.*."""
    total, n = 0, 0
    d, base = os.path.split(prefix)
    for name in os.listdir(d):
        if name.startswith(base + "."):
            with open(os.path.join(d, name)) as f:
                lines = [l for l in f.read().split() if l.strip().isdigit()]
                if lines:
                    total += int(lines[-1])
                    n += 1
    return total, n


def pinned(cpu):
    """The command prefix that runs a process (and its children) on one CPU."""
    return [] if cpu is None else ["taskset", "-c", str(cpu)]


def run_granflow(args, data, workdir, workers, skin, steps, cpu=None):
    exe = os.path.join(REPO, args.build, "bench", "bench_peer_state")
    rss = os.path.join(workdir, "rss")
    out = sh(pinned(cpu) + ["/usr/bin/time", "-f", "%M", "-o", rss + ".0", exe, "run", "--data", data, "--steps", str(steps),
              "--threads", str(workers), "--skin", str(skin)], cwd=workdir, log=os.path.join(workdir, "log"),
             env=dict(os.environ, OMP_NUM_THREADS=str(workers)))
    m = re.search(r"RESULT grains=(\d+) fixed=(\d+) steps=(\d+) seconds=([\d.eE+-]+) discharged=(-?\d+)", out)
    if not m:
        raise RuntimeError("granflow: no RESULT line in " + workdir)
    kib, ranks = rss_total_kib(rss)
    return {"grains": int(m.group(1)), "seconds": float(m.group(4)), "discharged": int(m.group(5)),
            "rss_kib": kib, "ranks": ranks}


def run_peer(args, code, data, workdir, workers, skin, steps, depth, cpu=None):
    fixed = count_fixed(data)
    if code == "lammps":
        text = lammps_input(data, depth, steps, skin, fixed)
        exe = "/usr/bin/lmp"
    else:
        stl = os.path.join(workdir, "plate.stl")
        write_plate_stl(stl, depth)
        text = liggghts_input(data, depth, steps, skin, fixed, stl)
        exe = "/usr/bin/liggghts"
    inp = os.path.join(workdir, "in." + code)
    with open(inp, "w") as f:
        f.write(text)
    rss = os.path.join(workdir, "rss")
    # Each rank runs under GNU time, which writes that rank's max RSS: summed
    # over the ranks below (mpirun's own memory is not counted).
    wrap = 'exec /usr/bin/time -f %M -o "$0.${OMPI_COMM_WORLD_RANK:-0}" "$@"'
    cmd = pinned(cpu) + ["mpirun", "--allow-run-as-root", "--oversubscribe", "--bind-to", "none", "-np", str(workers),
           "sh", "-c", wrap, rss, exe, "-in", inp, "-log", os.path.join(workdir, "log." + code), "-nocite"]
    out = sh(cmd, cwd=workdir, log=os.path.join(workdir, "screen"))
    m = re.search(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", out)
    if not m:
        raise RuntimeError(f"{code}: no loop time in {workdir}")
    # The thermo table: "Step Atoms c_passes" at step 0 and at the last step.
    rows = re.findall(r"^\s*(\d+)\s+(\d+)\s+(-?[\d.eE+-]+)\s*$", out, re.M)
    if len(rows) < 2 or int(rows[-1][0]) != steps:
        raise RuntimeError(f"{code}: thermo rows missing in {workdir}")
    start, end = float(rows[0][2]), float(rows[-1][2])
    if int(rows[-1][1]) != int(rows[0][1]):
        raise RuntimeError(f"{code}: atoms lost in {workdir}")
    kib, ranks = rss_total_kib(rss)
    return {"grains": int(m.group(4)) - fixed, "seconds": float(m.group(1)), "discharged": int(round(start - end)),
            "rss_kib": kib, "ranks": ranks}


def one_run(args, code, data, workdir, workers, skin, steps, depth, cpu=None):
    os.makedirs(workdir, exist_ok=True)
    if code == "granflow":
        r = run_granflow(args, data, workdir, workers, skin, steps, cpu)
    else:
        r = run_peer(args, code, data, workdir, workers, skin, steps, depth, cpu)
    r["pss"] = r["grains"] * steps / r["seconds"]
    r["cpu"] = cpu
    return r


# ---------------------------------------------------------------- main

def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--depth", type=float, default=5.0)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", default="no-insert,two-inserts-L15")
    ap.add_argument("--workers", default="1,2", help="threads (granflow) / MPI ranks (peers)")
    ap.add_argument("--codes", default="granflow,lammps,liggghts")
    ap.add_argument("--skin-granflow", type=float, default=0.1, help="absolute (d_large = 1)")
    ap.add_argument("--skin-lammps", type=float, default=0.1)
    ap.add_argument("--skin-liggghts", type=float, default=0.1)
    ap.add_argument("--scan-skins", default="", help="e.g. 0.1,0.2,0.3: time each code once per skin "
                    "(1 worker, first variant) and use each code's fastest")
    ap.add_argument("--state", default="", help="where the states live (default out/peer/B<depth>)")
    ap.add_argument("--build", default="build-pr", help="build folder holding bench/bench_peer_state")
    ap.add_argument("--settle-ke", default="1e-2")
    ap.add_argument("--flow", default="10", help="time units of flow before the state is taken")
    ap.add_argument("--prepare-threads", default="2")
    ap.add_argument("--no-pin", action="store_true",
                    help="leave one-worker runs where the scheduler puts them (default: repeat r on CPU r mod ncpu)")
    args = ap.parse_args()

    depth = args.depth
    state = args.state or os.path.join(REPO, "out", "peer", f"B{depth:g}")
    os.makedirs(state, exist_ok=True)
    variants = args.variants.split(",")
    codes = args.codes.split(",")
    workers = [int(w) for w in args.workers.split(",")]
    for exe in ("/usr/bin/time", "/usr/bin/lmp", "/usr/bin/liggghts", "/usr/bin/mpirun"):
        if not os.path.exists(exe):
            sys.exit(f"run.py: {exe} missing: bash scripts/setup.sh peers")
    print(f"peer benchmark: depth {depth:g}, {args.steps} steps, {args.repeats} repeats, variants {variants}")
    print(f"load average before: {loadavg()} ({os.cpu_count()} cpus)")

    # 1. The states (granflow: settle, open, flow --flow time units, export).
    missing = [v for v in variants if not os.path.exists(os.path.join(state, v + ".data"))]
    if missing:
        cmd = [os.path.join(REPO, args.build, "bench", "bench_peer_state"), "prepare", "--out", state,
               "--depth", f"{depth:g}", "--variants", ",".join(missing), "--settle-ke", args.settle_ke,
               "--flow", args.flow, "--window", f"{args.steps * DT:g}", "--threads", args.prepare_threads,
               "--continue-steps", str(args.steps)]
        if os.path.exists(os.path.join(state, "bed.data")):
            cmd += ["--bed", os.path.join(state, "bed.data")]
        print("preparing:", " ".join(cmd), flush=True)
        t0 = time.time()
        out = sh(cmd, log=os.path.join(state, "prepare-" + "-".join(missing) + ".log"))
        print("\n".join(l for l in out.splitlines() if not l.startswith("  ")))
        print(f"prepared in {time.time() - t0:.0f} s", flush=True)
    metas = {v: state_meta(state, v) for v in variants}
    for v in variants:
        m = metas[v]
        print(f"state {v}: {m['grains']} grains ({m['large']} large, {m['small']} small), {m['fixed']} fixed "
              f"coating spheres; granflow's discharge per {m['window']} time units over the flow: "
              f"{m['window_counts']}")

    work = os.path.join(state, "work")
    skins = {"granflow": args.skin_granflow, "lammps": args.skin_lammps, "liggghts": args.skin_liggghts}

    # 2. Optional skin scan (one run per skin, 1 worker, the first variant).
    if args.scan_skins:
        v = variants[0]
        print(f"\nskin scan on {v}, 1 worker, {args.steps} steps (p-s/s):")
        for code in codes:
            best = None
            for s in (float(x) for x in args.scan_skins.split(",")):
                r = one_run(args, code, os.path.join(state, v + ".data"),
                            os.path.join(work, "scan", f"{code}-skin{s:g}"), 1, s, args.steps, depth)
                print(f"  {code:9s} skin {s:4g}: {r['pss']:.3g}", flush=True)
                if best is None or r["pss"] > best[1]:
                    best = (s, r["pss"])
            skins[code] = best[0]
        print("skins used:", ", ".join(f"{c} {skins[c]:g}" for c in codes))

    # 3. The timed runs; repeats interleaved so that a burst of load on the
    # shared machine spreads over the codes rather than hitting one. The
    # cores of a shared VM need not run at one speed (on these machines one of
    # two was 10-20% slower than the other, which one changing by the hour):
    # a one-worker run takes whichever it is put on, so repeat r pins it to
    # CPU r mod ncpu, every code alike, and the table below shows each core.
    # A code's runs with 1 and with 2 workers follow each other (in turn
    # 1 then 2, and 2 then 1), so that each repeat gives a speed-up measured
    # within seconds: the machine's speed drifts by up to 2x over minutes, and
    # a ratio of medians taken minutes apart carries that drift.
    cpus = sorted(os.sched_getaffinity(0))
    results = {}
    for rep in range(args.repeats):
        for v in variants:
            for code in codes:
                for w in (workers if rep % 2 == 0 else workers[::-1]):
                    d = os.path.join(work, v, f"{code}-w{w}-r{rep}")
                    cpu = None if args.no_pin or w != 1 else cpus[rep % len(cpus)]
                    r = one_run(args, code, os.path.join(state, v + ".data"), d, w, skins[code], args.steps, depth,
                                cpu)
                    r["rep"] = rep
                    results.setdefault((v, code, w), []).append(r)
                    where = "" if cpu is None else f" (cpu {cpu})"
                    print(f"  [{rep + 1}/{args.repeats}] {v:16s} {code:9s} x{w}: {r['pss']:10.4g} p-s/s "
                          f"{r['rss_kib'] / 1024:7.1f} MiB  discharged {r['discharged']}{where}", flush=True)

    # 4. The table.
    print(f"\nload average after: {loadavg()}")
    print(f"\nparticle-steps per second ({args.steps} steps, median [min, max] of {args.repeats}); peak memory: "
          "max RSS summed over ranks (MiB, median); discharged: grains through the slot during the steps "
          "(median; rate per time unit)")
    print(f"skins (absolute, d_large = 1): " + ", ".join(f"{c} {skins[c]:g}" for c in codes))
    hdr = f"{'variant':16s} {'code':9s} {'w':>2s} {'p-s/s':>10s} {'[min':>10s} {'max]':>10s} {'MiB':>8s} " \
          f"{'disch.':>7s} {'rate':>7s}"
    print(hdr)
    med = {}
    for v in variants:
        for w in workers:
            for code in codes:
                rs = results[(v, code, w)]
                p = [r["pss"] for r in rs]
                mem = statistics.median(r["rss_kib"] for r in rs) / 1024
                dis = statistics.median(r["discharged"] for r in rs)
                med[(v, code, w)] = (statistics.median(p), mem, dis)
                print(f"{v:16s} {code:9s} {w:2d} {statistics.median(p):10.4g} {min(p):10.4g} {max(p):10.4g} "
                      f"{mem:8.1f} {dis:7g} {dis / (args.steps * DT):7.1f}")
    if "granflow" in codes:
        print("\nratios granflow / peer (p-s/s: > 1 granflow faster; memory: < 1 granflow smaller)")
        for v in variants:
            for w in workers:
                g = med[(v, "granflow", w)]
                for code in codes:
                    if code == "granflow":
                        continue
                    p = med[(v, code, w)]
                    same_core = ""
                    if w == 1:  # pinned: each code on each core, against its peer on the same core
                        for c in sorted({r["cpu"] for r in results[(v, code, w)] if r["cpu"] is not None}):
                            rate = {k: statistics.median(r["pss"] for r in results[(v, k, w)] if r["cpu"] == c)
                                    for k in ("granflow", code)}
                            same_core += f"  cpu {c} {rate['granflow'] / rate[code]:5.2f}"
                    print(f"{v:16s} vs {code:9s} x{w}: speed {g[0] / p[0]:5.2f}  memory {g[1] / p[1]:5.2f}"
                          + same_core)
    if 1 in workers and 2 in workers:
        print("\nspeed-up from 1 to 2 workers: 'paired', the median [min, max] over the repeats of each repeat's "
              "2-worker rate over its 1-worker rate (the two runs one after the other); then the 2-worker median "
              "over the 1-worker median, over all one-worker runs, and against each core's one-worker runs alone; "
              "'mean core' is over the mean of the cores' rates (what two cores of those speeds could do together)")
        for v in variants:
            for code in codes:
                ones = results[(v, code, 1)]
                two = med[(v, code, 2)][0]
                one_of = {r["rep"]: r["pss"] for r in ones}
                pairs = [r["pss"] / one_of[r["rep"]] for r in results[(v, code, 2)] if r["rep"] in one_of]
                line = f"{v:16s} {code:9s}: paired {statistics.median(pairs):5.2f} [{min(pairs):4.2f}, {max(pairs):4.2f}]"
                by_cpu = {}
                for r in ones:
                    if r["cpu"] is not None:
                        by_cpu.setdefault(r["cpu"], []).append(r["pss"])
                line += f"  all {two / med[(v, code, 1)][0]:5.2f}"
                if len(by_cpu) > 1:
                    rates = {c: statistics.median(p) for c, p in sorted(by_cpu.items())}
                    line += "".join(f"  cpu {c} {two / rate:5.2f} (x1 {rate:.4g})" for c, rate in rates.items())
                    line += f"  mean core {two / statistics.mean(rates.values()):5.2f}"
                print(line)
    if "granflow" in codes:
        print("\ndischarge check (grains through the slot in the timed steps; band: granflow's own spread, "
              "2 sqrt(2) sd of its window counts over the second half of the flow)")
        for v in variants:
            m = metas[v]
            if "second_half_sd" not in m:
                for w in workers:
                    row = [f"{c} {med[(v, c, w)][2]:g}" for c in codes]
                    print(f"{v:16s} x{w}: " + ", ".join(row) + "; no .meta: granflow's spread not known, "
                          "not judged")
                continue
            sd = float(m["second_half_sd"])
            band = 2 * math.sqrt(2) * sd
            cont = m.get("continued_discharged", "-")
            for w in workers:
                g = med[(v, "granflow", w)][2]
                row = [f"granflow {g:g}"] + [f"{c} {med[(v, c, w)][2]:g}" for c in codes if c != "granflow"]
                worst = max(abs(med[(v, c, w)][2] - g) for c in codes)
                verdict = "agree" if worst <= band else "DIFFER"
                print(f"{v:16s} x{w}: " + ", ".join(row) + f"; granflow's steady mean {float(m['second_half_mean']):.1f}"
                      f" (sd {sd:.1f}), continued in memory {cont}; band +-{band:.1f}: {verdict}")


if __name__ == "__main__":
    main()
