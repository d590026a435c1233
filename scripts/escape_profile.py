#!/usr/bin/python3
"""The outward speeds of the grains on the free surface, by distance from the feed stream.

Reads a channel run's result file (its particle frames, `/observables/surface_left` and
`theta_left_deg`, and the `/escapes` attributes) and prints, for columns one grain wide at
x = X on the left side, the share of the surface layer's outward flux carried by grains
faster than each species' critical speed sqrt(g d / 2), and the median outward speed.
The surface layer: grains from 0.5 d_p below to 3 d_p above the frame's fitted surface
line at their x, moving outward (u_x < 0). Frames from --from on, where the fit is finite.
docs/study.md's calibration status quotes it for the `silbert-mu0.3` run.

usage: escape_profile.py RESULT.h5 [--from 125] [--x 20,19,18,16,14,12,10,8,6]
"""
import argparse

import h5py
import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result")
    ap.add_argument("--from", dest="t_from", type=float, default=125.0)
    ap.add_argument("--x", default="20,19,18,16,14,12,10,8,6")
    args = ap.parse_args()
    columns = [float(v) for v in args.x.split(",")]
    with h5py.File(args.result, "r") as f:
        p = f["particles/all"]
        positions, velocities = p["position/value"], p["velocity/value"]
        frame_t = p["position/time"][:]
        species = p["species"][:]
        ob = f["observables"]
        t = ob["surface_left/time"][:]
        level, theta = ob["surface_left/value"][:], ob["theta_left_deg/value"][:]
        e = f["escapes"]
        edge = float(e.attrs["left_edge"])
        names = [n.decode() if isinstance(n, bytes) else str(n) for n in e.attrs["species_names"]]
        crit = e.attrs["critical_speeds"]
        flux = {(x0, k): [0.0, 0.0, []] for x0 in columns for k in range(len(names))}
        used = 0
        for i in range(len(t)):
            if t[i] < args.t_from or not (np.isfinite(level[i]) and np.isfinite(theta[i])):
                continue
            fi = int(np.argmin(np.abs(frame_t - t[i])))
            xyz, v = positions[fi], velocities[fi]
            x, y, vx = xyz[:, 0], xyz[:, 1], v[:, 0]
            height = y - (level[i] - np.tan(np.radians(theta[i])) * (edge - x))
            used += 1
            for x0 in columns:
                for k in range(len(names)):
                    m = (species == k) & (np.abs(x - x0) < 0.5) & (height > -0.5) & (height < 3) & (vx < 0)
                    out = -vx[m]
                    r = flux[(x0, k)]
                    r[0] += out.sum()
                    r[1] += out[out > crit[k]].sum()
                    r[2].extend(out.tolist())
    print(f"{args.result}: {used} frames from t = {args.t_from:g}; the stream's left edge x = {edge:g}")
    for x0 in columns:
        line = f"x = {x0:5.1f}"
        for k, name in enumerate(names):
            total, fast, speeds = flux[(x0, k)]
            share = fast / total if total > 0 else float("nan")
            median = float(np.median(speeds)) if speeds else float("nan")
            line += (f" | {name}: {len(speeds):5d} grain-frames, flux faster than {crit[k]:.2f}: "
                     f"{share:.3f}, median outward {median:.2f}")
        print(line)


if __name__ == "__main__":
    main()
