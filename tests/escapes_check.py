#!/usr/bin/python3
"""Checks the free-surface observables and the /escapes group of a channel run
of granflow-engine against their definitions (docs/measurements.md), and that
scripts/figures.py reads the escapes as they are.

  escapes_check.py FIGURES.py RUN.h5 [--min-escapes N] [--finite-theta F]

- theta_{left,right}_deg, theta_{left,right}_se_deg, surface_{left,right} of
  every frame equal the free surface recomputed here, independently, from that
  frame's /fields/solids_fraction (and each window's from its mean solids
  fraction), with the options stored in the attributes; with inserts in the
  scene, their room counted as bed at twice the threshold (the part of each
  bin they cover by the midpoint rule here, so to 1e-6 rather than 1e-9), and
  the attribute `obstacles` their number;
- /escapes: 1-D columns of one length; edge 0 left of the left edge, 1 right of
  the right edge; y above the surface each row was compared with, and that
  surface is the previous frame's fitted line at the edge (the plate where it
  was NaN); ids and species agree with /particles/all; times are tracker calls
  (multiples of sample_interval) after t = 0 and within the run;
- escapes_{left,right} of each frame count the rows up to it;
- figures.escape_cdfs gives per species the outward velocities and the
  fraction beyond sqrt(g d / 2) computed here from the rows.
--min-escapes N: at least N rows. --finite-theta F: theta finite on both sides
in at least the fraction F of the frames.
--mutants DIR: then checks that the check rejects copies of RUN.h5 (in DIR)
with one thing wrong each: theta of the previous frame, escapes compared with
the current frame's surface, a count off by one, a right escape labelled left.
Exit status 0 when all hold, 1 naming the first that does not.
"""
import argparse
import importlib.util
import json
import math
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np

SIDES = ("left", "right")


def fail(message):
    print(f"escapes_check: {message}", file=sys.stderr)
    sys.exit(1)


def expect(condition, message):
    if not condition:
        fail(message)


def text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def same(a, b, tol=1e-9):
    return np.allclose(a, b, rtol=tol, atol=tol, equal_nan=True)


def covered(xe, ye, disks, n=20000):
    """Per bin (ny x nx), the fraction of its area the disks (x, y, r) cover:
    the chord clipped to the bin's rows, by the midpoint rule on n points
    across each bin column."""
    c = np.zeros((len(ye) - 1, len(xe) - 1))
    for i in range(len(xe) - 1):
        u = xe[i] + (np.arange(n) + 0.5) * (xe[i + 1] - xe[i]) / n
        for x, y, r in disks:
            half = np.sqrt(np.clip(r * r - (u - x) ** 2, 0.0, None))
            for j in range(len(ye) - 1):
                inside = np.clip(np.minimum(ye[j + 1], y + half) - np.maximum(ye[j], y - half), 0, None)
                c[j, i] += inside.mean() / (ye[j + 1] - ye[j])
    return np.minimum(c, 1.0)


def fit_line(x, y, x_ref):
    """slope, intercept at x_ref, standard error of the slope (NaN as fit_line)."""
    nan = math.nan
    n = len(x)
    if n < 2:
        return nan, nan, nan
    x, y = np.asarray(x), np.asarray(y)
    xbar, ybar = x.mean(), y.mean()
    sxx = np.sum((x - xbar) ** 2)
    if not sxx > 0:
        return nan, nan, nan
    slope = np.sum((x - xbar) * (y - ybar)) / sxx
    rss = np.sum((y - (ybar + slope * (x - xbar))) ** 2)
    se = math.sqrt(rss / (n - 2) / sxx) if n >= 3 else nan
    return slope, ybar + slope * (x_ref - xbar), se


def free_surface(phi, xe, ye, o, cover=None):
    """The quantities the CLI records, from one ny x nx solids fraction (and
    the inserts' cover of each bin, counted as bed at twice the threshold)."""
    if cover is not None:
        phi = phi + cover * 2.0 * o["threshold"]
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    j0 = int(np.searchsorted(yc, o["y_min"], side="left"))  # first centre >= y_min
    c, half, margin, thr = o["stream_centre"], o["stream_half_width"], o["wall_margin"], \
        o["threshold"]
    points = {"left": ([], []), "right": ([], [])}
    for i, x in enumerate(xc):
        if abs(x - c) < half:
            continue  # the stream
        side = "left" if x < c else "right"
        if (side == "left" and x < o["wall_left"] + margin) or \
                (side == "right" and x > o["wall_right"] - margin):
            continue  # a wall
        if j0 >= len(yc) or not np.isfinite(phi[j0, i]) or phi[j0, i] < thr:
            continue
        # The surface lies above the highest bin an insert covers part of that
        # reads at or above the threshold (a cavity under it is not the surface).
        solid = [] if cover is None else np.nonzero((cover[:, i] > 0) & (phi[:, i] >= thr))[0]
        top_covered = int(solid[-1]) if len(solid) else -1
        below = phi[j0, i]
        for j in range(j0 + 1, len(yc)):
            here = phi[j, i]
            if not np.isfinite(here):
                break
            if here < thr <= below and j > top_covered:
                f = (below - thr) / (below - here)
                points[side][0].append(x)
                points[side][1].append(yc[j - 1] + f * (yc[j] - yc[j - 1]))
                break
            below = here
    out = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        slope, intercept, se = fit_line(*points[side], c)
        out[f"theta_{side}_deg"] = math.degrees(math.atan(sign * slope))
        out[f"theta_{side}_se_deg"] = math.degrees(se / (1 + slope * slope))
        out[f"surface_{side}"] = intercept + slope * (o[f"{side}_edge"] - c)
    return out


def options(group):
    keys = ("threshold", "y_min", "wall_left", "wall_right", "wall_margin", "stream_centre",
            "stream_half_width", "left_edge", "right_edge")
    for k in keys:
        expect(k in group.attrs, f"{group.name}: attribute {k} missing")
    return {k: float(group.attrs[k]) for k in keys}


def check_surface(f, args):
    frames = f["particles/all/position/time"].shape[0]
    obs = f["observables"]
    names = [f"theta_{s}_deg" for s in SIDES] + [f"theta_{s}_se_deg" for s in SIDES] + \
        [f"surface_{s}" for s in SIDES]
    for name in names + ["escapes_left", "escapes_right"]:
        expect(name in obs, f"/observables/{name} missing")
        expect(obs[name]["value"].shape == (frames,),
               f"/observables/{name}/value: shape {obs[name]['value'].shape}, {frames} frames")
        unit = "deg" if name.endswith("_deg") else "d_p" if name.startswith("surface") else "1"
        expect(text(obs[name]["value"].attrs["unit"]) == unit, f"/observables/{name}: unit")
    o = options(obs["theta_left_deg"])
    inserts = json.loads(text(f["parameters/scene"][()])).get("channel", {}).get("inserts", [])
    disks = [(float(i.get("x", 25)), float(i.get("height", 15)), 0.5 * float(i.get("diameter", 15)))
             for i in inserts]
    expect(obs["theta_left_deg"].attrs.get("obstacles", -1) == len(disks),
           f"theta_left_deg: attribute obstacles {obs['theta_left_deg'].attrs.get('obstacles')}, "
           f"the scene has {len(disks)} inserts")
    xe, ye = f["fields"].attrs["x_edges"], f["fields"].attrs["y_edges"]
    cover = covered(xe, ye, disks) if disks else None
    tol = 1e-6 if disks else 1e-9
    fields = f["fields/solids_fraction"]
    expect(np.array_equal(fields["time"][()], obs["theta_left_deg/time"][()]),
           "field frames and observables at different times")
    value = fields["value"]
    finite = 0
    for k in range(frames):
        want = free_surface(value[k], xe, ye, o, cover)
        for name in names:
            got = obs[name]["value"][k]
            expect(same(got, want[name], tol), f"frame {k}: {name} = {got}, the solids fraction's "
                   f"free surface gives {want[name]}")
        finite += math.isfinite(want["theta_left_deg"]) and math.isfinite(want["theta_right_deg"])
    expect(finite >= args.finite_theta * frames,
           f"theta finite on both sides in {finite} of {frames} frames")

    average = f["fields_average/solids_fraction"]
    windows = average["t_first"].shape[0]
    beside = average["free_surface"]
    ow = options(beside)
    for name in names:
        expect(beside[name].shape == (windows,), f"{beside.name}/{name}: shape")
    for w in range(windows):
        want = free_surface(average["mean"][w], xe, ye, ow, cover)
        for name in names:
            expect(same(beside[name][w], want[name], tol),
                   f"window {w}: {name} = {beside[name][w]}, the mean's gives {want[name]}")
    return frames, finite, windows


def check_escapes(f, args):
    g = f["escapes"]
    cols = {"time": np.float64, "id": np.int64, "species": np.int32, "edge": np.int8,
            "x": np.float64, "y": np.float64, "vx": np.float64, "surface": np.float64}
    n = g["vx"].shape[0]
    for name, dtype in cols.items():
        expect(name in g and g[name].ndim == 1 and g[name].shape == (n,),
               f"/escapes/{name}: not 1-D of {n} rows")
        expect(g[name].dtype == dtype, f"/escapes/{name}: {g[name].dtype}, not {dtype}")
        expect(g[name].maxshape == (None,), f"/escapes/{name}: not extendible")
    expect(n >= args.min_escapes, f"{n} escapes, fewer than {args.min_escapes}")
    c = {name: g[name][()] for name in cols}
    a = g.attrs
    names = [text(s) for s in a["species_names"]]
    diameters = a["species_diameters"]
    expect(len(names) == len(diameters) == len(a["critical_speeds"]), "species table lengths")
    expect(np.allclose(a["critical_speeds"], np.sqrt(diameters / 2)),
           "critical_speeds are not sqrt(g d / 2) with g = 1")
    expect([text(e) for e in a["edge_names"]] == ["left", "right"], "edge_names")
    species_of = f["particles/all/species"][()]
    diameter_of = f["particles/all/diameter"][()]
    for k, d in enumerate(diameters):
        expect(np.all(diameter_of[species_of == k] == d), f"species {k}: diameter {d}")
    expect(np.all((c["id"] >= 0) & (c["id"] < len(species_of))), "ids out of range")
    expect(np.array_equal(species_of[c["id"]], c["species"]), "species disagree with the ids'")
    expect(np.all((c["edge"] == 0) | (c["edge"] == 1)), "edge not 0 or 1")
    left = c["edge"] == 0
    expect(np.all(c["x"][left] < a["left_edge"]), "a left escape right of the left edge")
    expect(np.all(c["x"][~left] > a["right_edge"]), "a right escape left of the right edge")
    expect(np.all(c["y"] > c["surface"]), "an escape at or below its surface")

    obs = f["observables"]
    t_frames = obs["escapes_left/time"][()]
    expect(np.all(np.diff(c["time"]) >= 0), "escape times decrease")
    expect(n == 0 or (c["time"][0] > 0 and c["time"][-1] <= t_frames[-1]),
           "escape times outside (0, end of run]")
    calls = c["time"] / a["sample_interval"]
    expect(np.allclose(calls, np.round(calls), atol=1e-6), "escape times are not tracker calls")
    # Rows at t in (T[k-1], T[k]] were written with frame k and compared with
    # the surface of frame k - 1.
    k = np.searchsorted(t_frames, c["time"], side="left")
    expect(np.all(k >= 1), "an escape at the first frame, when the tracker only primes")
    for side, rows in (("left", left), ("right", ~left)):
        line = obs[f"surface_{side}/value"][()][k[rows] - 1]
        want = np.where(np.isfinite(line), line, a["plate"])
        expect(np.array_equal(c["surface"][rows], want),
               f"{side} escapes not compared with the previous frame's surface")
        counts = obs[f"escapes_{side}/value"][()]
        upto = np.array([np.sum(c["time"][rows] <= t) for t in t_frames])
        expect(np.array_equal(counts, upto), f"escapes_{side} does not count the rows up to "
               f"each frame: {counts} vs {upto}")
    return c, names, diameters


def check_figures(script, path, c, names, diameters):
    spec = importlib.util.spec_from_file_location("figures", script)
    figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures)
    run = figures.Run(path)
    groups = figures.escape_groups(run)
    expect([name for name, _ in groups] == ["escapes"], f"figures finds {groups}")
    cdfs, edges = figures.escape_cdfs(run, groups[0][1])
    expect(edges == "both edges", f"figures pools {edges}")
    outward = np.where(c["edge"] == 0, -c["vx"], c["vx"])
    expected = [(names[k], d) for k, d in enumerate(diameters) if np.any(c["species"] == k)]
    expect([(s, d) for s, d, _, _, _ in cdfs] == expected, "figures' species differ")
    for (species, d, u, v, faster), k in zip(cdfs, range(len(cdfs))):
        mine = np.sort(outward[c["species"] == names.index(species)])
        expect(np.array_equal(v, mine), f"{species}: figures' outward velocities differ")
        expect(math.isclose(u, math.sqrt(d / 2)), f"{species}: critical speed {u}")
        expect(math.isclose(faster, np.mean(mine > u)), f"{species}: fraction faster {faster}")
    return cdfs


def lag(values):
    """values of the previous frame (the first kept)."""
    return np.concatenate([values[:1], values[:-1]])


# name: (mutation of the open copy, what the rejection must name)
MUTANTS = {
    "theta_of_previous_frame": (
        lambda f: f["observables/theta_left_deg/value"].write_direct(
            lag(f["observables/theta_left_deg/value"][()])), "theta_left_deg"),
    "surface_of_current_frame": (
        lambda f: f["escapes/surface"].write_direct(np.where(
            f["escapes/edge"][()] == 0,
            f["observables/surface_left/value"][()][np.searchsorted(
                f["observables/surface_left/time"][()], f["escapes/time"][()])],
            f["observables/surface_right/value"][()][np.searchsorted(
                f["observables/surface_right/time"][()], f["escapes/time"][()])])),
        "escape"),
    "count_off_by_one": (
        lambda f: f["observables/escapes_left/value"].write_direct(
            f["observables/escapes_left/value"][()] + (np.arange(
                f["observables/escapes_left/value"].shape[0]) == 0)), "escapes_left"),
    "right_escape_labelled_left": (
        lambda f: f["escapes/edge"].write_direct(np.zeros_like(f["escapes/edge"][()])), "left"),
}


def check_mutants(args):
    os.makedirs(args.mutants, exist_ok=True)
    for name, (mutate, expected) in MUTANTS.items():
        copy = os.path.join(args.mutants, f"{name}.h5")
        shutil.copy(args.file, copy)
        with h5py.File(copy, "a") as f:
            mutate(f)
        result = subprocess.run([sys.executable, __file__, args.figures, copy], text=True,
                                capture_output=True)
        expect(result.returncode == 1 and expected in result.stderr,
               f"mutant {name} not rejected as expected (exit {result.returncode}, "
               f"{result.stderr.strip()!r})")
        print(f"escapes_check: mutant {name} rejected: {result.stderr.strip()}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("figures")
    parser.add_argument("file")
    parser.add_argument("--min-escapes", type=int, default=0)
    parser.add_argument("--finite-theta", type=float, default=0.0)
    parser.add_argument("--mutants")
    args = parser.parse_args()
    with h5py.File(args.file, "r") as f:
        frames, finite, windows = check_surface(f, args)
        c, names, diameters = check_escapes(f, args)
    cdfs = check_figures(args.figures, args.file, c, names, diameters)
    summary = ", ".join(f"{s} {v.size} ({faster:.0%} > {u:.2f})" for s, _, u, v, faster in cdfs)
    print(f"escapes_check: {args.file}: free surface of {frames} frames ({finite} with theta on "
          f"both sides) and {windows} windows as recomputed; {len(c['vx'])} escapes "
          f"consistent: {summary or 'none'}")
    if args.mutants:
        check_mutants(args)


if __name__ == "__main__":
    main()
