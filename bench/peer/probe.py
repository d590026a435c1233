#!/usr/bin/python3
"""Few-grain probes: do the three codes of the peer benchmark see the same walls,
plate, slot and coating, with the same contact law?

Each probe is a handful of grains far from one another (except where a pair
is the point), run for --steps steps by granflow (bench_peer_state run
--dump), LAMMPS and LIGGGHTS with the inputs of bench/peer/run.py; the final
positions and velocities are compared grain by grain. The probes:

  face     a large grain dropped on the plate face with a sideways velocity
           and spin: face contact, damping, friction (sliding, then rolling)
  rim      a small grain landing on the slot's rim edge: the edge contact
  wall     a large grain thrown at the wall x = 0: wall contact with friction
  pair     a large and a small grain colliding obliquely in the air: the pair
           law with unequal masses, tangential history
  slot     a grain falling through the slot and wrapping through the
           periodic y: the discharge counter
  depth    two grains colliding across the periodic z faces
  coating  (with a two-inserts state) a grain dropped on the top of an insert:
           contact with the fixed coating spheres

  /usr/bin/python3 bench/peer/probe.py [--steps 20000] [--state out/peer/B5] [--build build-pr]

Agreement to round-off is not expected over long runs (the codes differ in
their tangential-history update and LIGGGHTS's torque arm, see run.py), but a
probe that differs by more than a small fraction of a diameter points at a
geometry or parameter that is not the same.
"""
import argparse
import importlib.util
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
spec = importlib.util.spec_from_file_location("peer_run", os.path.join(HERE, "run.py"))
peer = importlib.util.module_from_spec(spec)
spec.loader.exec_module(peer)

DEPTH = 5.0
# (probe, type, x, y, z, vx, vy, vz, wx, wy, wz); type 1 large d = 1, 2 small d = 0.5.
PROBES = [
    ("face", 1, 8.0, 1.5, 2.5, 0.8, 0.0, 0.2, 0.0, 0.0, 3.0),
    ("rim", 2, 20.1, 1.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    ("wall", 1, 1.5, 10.0, 4.0, -1.5, 0.5, 0.3, 0.0, 0.0, 0.0),
    ("pair", 1, 40.0, 40.0, 2.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
    ("pair", 2, 41.2, 40.3, 2.6, -0.5, 0.0, 0.0, 0.0, 1.0, 0.0),
    ("slot", 1, 24.0, 0.8, 2.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0),
    ("depth", 1, 45.0, 30.0, 0.6, 0.0, 0.0, -0.3, 0.0, 0.0, 0.0),
    ("depth", 2, 45.2, 30.0, 4.7, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0),
]
COATING_PROBE = ("coating", 1, 12.9, 24.5, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def coating_lines(state):
    path = os.path.join(state, "two-inserts-L15.data")
    if not os.path.exists(path):
        return []
    out, section = [], None
    with open(path) as f:
        for line in f:
            if line.startswith("Atoms"):
                section = "atoms"
            elif line.startswith("Velocities"):
                break
            elif section == "atoms":
                s = line.split()
                if len(s) >= 7 and s[1] == "3":
                    out.append(s[2:7])  # d rho x y z
    return out


def write_probe_data(path, grains, coating):
    preset = "two-inserts-L15" if coating else "no-insert"
    n = len(grains) + len(coating)
    with open(path, "w") as f:
        f.write(f"granflow peer state: preset={preset} depth={DEPTH:g} time=0\n\n{n} atoms\n3 atom types\n\n")
        f.write(f"0 {peer.WIDTH:g} xlo xhi\n0 {peer.HEIGHT:g} ylo yhi\n0 {DEPTH:g} zlo zhi\n\nAtoms # sphere\n\n")
        k = 1
        for g in grains:
            f.write(f"{k} {g[1]} {1.0 if g[1] == 1 else 0.5} 1 {g[2]!r} {g[3]!r} {g[4]!r} 0 0 0\n")
            k += 1
        for c in coating:
            f.write(f"{k} 3 {c[0]} {c[1]} {c[2]} {c[3]} {c[4]} 0 0 0\n")
            k += 1
        f.write("\nVelocities\n\n")
        k = 1
        for g in grains:
            f.write(f"{k} " + " ".join(repr(v) for v in g[5:11]) + "\n")
            k += 1
        for _ in coating:
            f.write(f"{k} 0 0 0 0 0 0\n")
            k += 1


def read_dump(path, n, shift):
    """The last frame of a LAMMPS-style custom dump (id x y z vx vy vz wx wy wz)."""
    with open(path) as f:
        lines = f.read().splitlines()
    start = max(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
    state = {}
    for l in lines[start + 1:]:
        s = l.split()
        if len(s) < 10:
            break
        v = [float(x) for x in s[1:10]]
        v[1] = (v[1] - shift) % peer.HEIGHT
        state[int(s[0])] = v
    return [state[k] for k in range(1, n + 1)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--state", default=os.path.join(peer.REPO, "out", "peer", "B5"))
    ap.add_argument("--build", default="build-pr")
    ap.add_argument("--workdir", default="")
    args = ap.parse_args()
    work = args.workdir or os.path.join(args.state, "work", "probe")
    os.makedirs(work, exist_ok=True)
    coating = coating_lines(args.state)
    grains = PROBES + ([COATING_PROBE] if coating else [])
    if not coating:
        print("(no two-inserts-L15 state in --state: the coating probe is left out)")
    data = os.path.join(work, "probe.data")
    write_probe_data(data, grains, coating)
    n = len(grains)
    finals = {}

    exe = os.path.join(peer.REPO, args.build, "bench", "bench_peer_state")
    gdump = os.path.join(work, "granflow.dump")
    out = peer.sh([exe, "run", "--data", data, "--steps", str(args.steps), "--dump", gdump], cwd=work)
    disch = {"granflow": int(re.search(r"discharged=(-?\d+)", out).group(1))}
    with open(gdump) as f:
        finals["granflow"] = [[float(x) for x in l.split()[1:10]] for l in f if l.strip()]

    dump_cmd = (f"dump probe mobile custom {args.steps} {{path}} id x y z vx vy vz omegax omegay omegaz\n"
                f"dump_modify probe sort id {{fmt}}\n")
    # Full precision (the default %g keeps 6 digits): LAMMPS's and LIGGGHTS's syntax differ.
    fmts = {"lammps": "format float %.17g", "liggghts": 'format "%d' + " %.17g" * 9 + '"'}
    for code in ("lammps", "liggghts"):
        d = os.path.join(work, code)
        os.makedirs(d, exist_ok=True)
        if code == "lammps":
            text = peer.lammps_input(data, DEPTH, args.steps, 0.1, len(coating))
        else:
            stl = os.path.join(d, "plate.stl")
            peer.write_plate_stl(stl, DEPTH)
            text = peer.liggghts_input(data, DEPTH, args.steps, 0.1, len(coating), stl)
        path = os.path.join(d, "dump.txt")
        text = text.replace("thermo_style", dump_cmd.format(path=path, fmt=fmts[code]) + "thermo_style")
        inp = os.path.join(d, "in." + code)
        with open(inp, "w") as f:
            f.write(text)
        out = peer.sh(["mpirun", "--allow-run-as-root", "-np", "1", "/usr/bin/" + ("lmp" if code == "lammps" else
                       "liggghts"), "-in", inp, "-log", os.path.join(d, "log"), "-nocite"], cwd=d,
                      log=os.path.join(d, "screen"))
        rows = re.findall(r"^\s*(\d+)\s+(\d+)\s+(-?[\d.eE+-]+)\s*$", out, re.M)
        disch[code] = int(round(float(rows[0][2]) - float(rows[-1][2])))
        finals[code] = read_dump(path, n, peer.Y_SHIFT)

    print(f"{args.steps} steps; final state against granflow's: |dx| (position, wrapped in y), |dv|, |dw|")
    print(f"{'probe':8s} {'type':>4s} {'granflow x y z':>30s}   {'code':9s} {'|dx|':>9s} {'|dv|':>9s} {'|dw|':>9s}")
    worst = 0.0
    for k, g in enumerate(grains):
        a = finals["granflow"][k]
        for code in ("lammps", "liggghts"):
            b = finals[code][k]
            dx = [a[i] - b[i] for i in range(3)]
            dx[1] -= peer.HEIGHT * round(dx[1] / peer.HEIGHT)
            dz = dx[2] - DEPTH * round(dx[2] / DEPTH)
            dx[2] = dz
            ex = sum(v * v for v in dx) ** 0.5
            ev = sum((a[i] - b[i]) ** 2 for i in range(3, 6)) ** 0.5
            ew = sum((a[i] - b[i]) ** 2 for i in range(6, 9)) ** 0.5
            worst = max(worst, ex)
            print(f"{g[0]:8s} {g[1]:4d} {a[0]:10.5f}{a[1]:10.5f}{a[2]:10.5f}   {code:9s} {ex:9.2e} {ev:9.2e} {ew:9.2e}")
    print("slot passages: " + ", ".join(f"{c} {v}" for c, v in disch.items()))
    print(f"largest position difference: {worst:.3g} d")
    return 0


if __name__ == "__main__":
    sys.exit(main())
