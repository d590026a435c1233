#!/usr/bin/python3
"""Redraws the paper's panels from granflow output files into PNGs.

  /usr/bin/python3 scripts/figures.py [-o OUTDIR] [--stair PATH/granflow-stair]
                                      RUN.h5 [RUN.h5 ...]

Per run (file names start with the run's file stem):
  STEM_fraction_large.png    n_l colour maps at several times (the window
                             averages fraction_large_of_counts when the file
                             has two or more windows, else instantaneous frames)
  STEM_streamlines.png       streamlines of the time-averaged flow over log10 S,
                             S = (u_x^2 + u_y^2)^(1/2) of the mean velocity
  STEM_shear_temperature.png log10 shear rate (of the mean flow), log10 T, and
                             T_y - T_x (diverging: it changes sign), time-averaged
  STEM_temperature_midplane.png   T, T_x, T_y along y at x = W
All runs together:
  uy_profiles.png            time-averaged u_y along the vertical lines x = W,
                             W/2 and W/4, one curve per run
  exit_difference.png        (n_l - n_s)(t) in the exit region: window means with
                             95% confidence error bars (Student t over the
                             frames in each averaging window), the fit
                             b (1 - e^{-a t}) stored with the file and a band
                             spanned by its 95% limits of a and b
  stair_delta_u.png          the stair model's (Delta u)^a and (Delta u)^d at
                             theta = 12 and 30 deg, from `granflow-stair --csv`
                             (only with --stair)
  escape_velocity_cdf.png    CDFs of the outward horizontal velocity (-u_x at the
                             left edge, +u_x at the right, both pooled) of grains
                             escaping the feed stream, per species, with each
                             species' critical speed (g d / 2)^(1/2) marked and
                             the fraction beyond it in the legend, when a file
                             has a group whose path contains "escape" with a 1-D
                             "vx" (and optionally "species", "edge": 0 or "left"
                             for the left edge) dataset, as /escapes of
                             granflow-engine run
  free_surface_angle.png     theta_left and theta_right (/observables/theta_*_deg,
                             +- their standard errors) against time, the window
                             averages' values
                             (/fields_average/solids_fraction/free_surface), and
                             the paper's ~12 deg

"Time-averaged" is the last averaging window of /fields_average (the steady
state of a long run). A panel whose data a file lacks is skipped with a note
on stderr, never silently. Prints the path of every PNG written.
"""
import argparse
import csv
import io
import math
import os
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "client",
                                "python"))
import granflow  # noqa: E402  (client/python: granflow.load reads the files)
import h5py  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402

try:
    from scipy.stats import t as student_t
except ImportError:  # 1.96 for every window then; said once
    student_t = None


def note(message):
    print(f"figures: note: {message}", file=sys.stderr)


class Run(granflow.Result):
    """One output file as the panels read it: granflow.load's Result with the
    run's name, its bin grid and the channel's half-width W and mid-plane."""

    def __init__(self, path, until=None):
        super().__init__(path, until)
        self.stem = os.path.splitext(os.path.basename(path))[0]
        f = self.file
        self.has_fields = "fields" in f
        self.has_average = "fields_average" in f and len(f["fields_average"]) > 0
        grid = self.averages if self.has_average else self.fields if self.has_fields else None
        if grid is not None:
            self.x_edges, self.y_edges = grid["x_edge"].values, grid["y_edge"].values
            self.xc, self.yc = grid["x"].values, grid["y"].values
        edges = f["particles/all/box/edges"][()]
        lo = f["particles/all/box"].attrs["lo"][()]
        self.half_width = 0.5 * edges[0]  # W: the channel is 2W wide
        self.x_mid = lo[0] + self.half_width

    def windows(self):
        return self.averages.sizes["window"] if self.has_average else 0

    def mean(self, name, window=-1):
        """ny x nx time average of field `name` in a window (default: the last)."""
        return self.averages[name].values[window]

    def window_span(self, window=-1):
        return self.averages["t_first"].values[window], self.averages["t_last"].values[window]

    def observable(self, name):
        """(time, value, attributes) of /observables/<name>, or None."""
        s = self.series(name)
        return None if s is None else (s.index.values, s.values, s.attrs)

    def column(self, x):
        """Index of the bin column holding x."""
        return int(np.clip(np.searchsorted(self.x_edges, x, side="right") - 1, 0,
                           len(self.xc) - 1))


def save(fig, out_dir, name, written):
    path = os.path.join(out_dir, name)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    written.append(path)


def finish_panel(fig, ax, drawn, empty, xlabel, ylabel, out_dir, name, written):
    """Labels, legend and save of a one-axes figure of several runs, or, when
    nothing was drawn, the figure dropped with the note `empty`."""
    if drawn == 0:
        plt.close(fig)
        note(empty)
        return
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=6)
    save(fig, out_dir, name, written)


def channel_axes(ax, run, title):
    ax.set_xlim(run.x_edges[0], run.x_edges[-1])
    ax.set_ylim(run.y_edges[0], run.y_edges[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x / d_p")
    ax.set_ylabel("y / d_p")
    ax.set_title(title, fontsize=9)


def fraction_maps(run, out_dir, written):
    if run.windows() >= 2:
        count = run.windows()
        picks = sorted(set(np.linspace(0, count - 1, min(4, count)).round().astype(int)))
        maps = []
        for w in picks:
            t0, t1 = run.window_span(w)
            maps.append((run.mean("fraction_large_of_counts", w), f"t in [{t0:.4g}, {t1:.4g}]"))
    elif run.has_fields:
        times = run.fields["time"].values
        picks = sorted(set(np.linspace(0, len(times) - 1, min(4, len(times))).round().astype(int)))
        value = run.fields["fraction_large"].values
        maps = [(value[k], f"t = {times[k]:.4g}") for k in picks]
    else:
        note(f"{run.path}: no /fields or /fields_average: no n_l maps")
        return
    fig, axes = plt.subplots(1, len(maps), figsize=(3.2 * len(maps), 4), squeeze=False)
    for ax, (values, title) in zip(axes[0], maps):
        mesh = ax.pcolormesh(run.x_edges, run.y_edges, values, cmap="viridis", vmin=0, vmax=1)
        channel_axes(ax, run, title)
    fig.colorbar(mesh, ax=axes[0].tolist(), label="n_l (number fraction of large grains)")
    fig.suptitle(f"{run.stem}: n_l", fontsize=10)
    save(fig, out_dir, f"{run.stem}_fraction_large.png", written)


def positive_log10(values):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(values > 0, np.log10(values), np.nan)


def streamlines(run, out_dir, written):
    if not run.has_average:
        note(f"{run.path}: no /fields_average: no streamlines")
        return
    ux, uy = run.mean("ux"), run.mean("uy")
    t0, t1 = run.window_span()
    fig, ax = plt.subplots(figsize=(4.5, 5))
    speed = np.hypot(ux, uy)
    mesh = ax.pcolormesh(run.x_edges, run.y_edges, positive_log10(speed), cmap="magma")
    fig.colorbar(mesh, ax=ax, label="log10 S")
    # Empty bins (NaN) carry no flow: streamlines stop there.
    ax.streamplot(run.xc, run.yc, np.nan_to_num(ux), np.nan_to_num(uy), color="white",
                  density=1.2, linewidth=0.7, arrowsize=0.7)
    channel_axes(ax, run, f"{run.stem}: streamlines, t in [{t0:.4g}, {t1:.4g}]")
    save(fig, out_dir, f"{run.stem}_streamlines.png", written)


def shear_temperature(run, out_dir, written):
    if not run.has_average:
        note(f"{run.path}: no /fields_average: no shear rate or temperature maps")
        return
    t0, t1 = run.window_span()
    panels = [
        (positive_log10(run.mean("shear_rate_of_mean")), "log10 shear rate", "viridis", None),
        (positive_log10(run.mean("T")), "log10 T", "inferno", None),
    ]
    diff = run.mean("Ty_minus_Tx")
    bound = np.nanmax(np.abs(diff)) if np.any(np.isfinite(diff)) else 1.0
    bound = bound if bound > 0 else 1.0
    panels.append((diff, "T_y - T_x", "RdBu_r", TwoSlopeNorm(0.0, -bound, bound)))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.8), layout="constrained")
    for ax, (values, label, cmap, norm) in zip(axes, panels):
        limits = {}
        if norm is None and np.any(np.isfinite(values)):
            # A log map: a bin or two of near-zero values (a lone slow grain)
            # would take the whole colour range; clip at the 2nd percentile.
            limits = {"vmin": np.nanpercentile(values, 2), "vmax": np.nanmax(values)}
        mesh = ax.pcolormesh(run.x_edges, run.y_edges, values, cmap=cmap, norm=norm, **limits)
        fig.colorbar(mesh, ax=ax, label=label, shrink=0.9)
        channel_axes(ax, run, label)
    fig.suptitle(f"{run.stem}: time average over t in [{t0:.4g}, {t1:.4g}]", fontsize=10)
    save(fig, out_dir, f"{run.stem}_shear_temperature.png", written)


def temperature_midplane(run, out_dir, written):
    if not run.has_average:
        note(f"{run.path}: no /fields_average: no temperature profile")
        return
    i = run.column(run.x_mid)
    fig, ax = plt.subplots(figsize=(4.5, 4))
    for name, colour in (("T", "black"), ("Tx", "red"), ("Ty", "blue")):
        ax.plot(run.yc, run.mean(name)[:, i], color=colour, marker="o", ms=3, label=name)
    ax.set_xlabel("y / d_p")
    ax.set_ylabel("granular temperature / g d_p")
    ax.set_title(f"{run.stem}: x = {run.xc[i]:.4g} (bin column at W)", fontsize=9)
    ax.legend()
    save(fig, out_dir, f"{run.stem}_temperature_midplane.png", written)


def uy_profiles(runs, out_dir, written):
    runs = [r for r in runs if r.has_average]
    if not runs:
        note("no file has /fields_average: no u_y profiles")
        return
    fractions = (1.0, 0.5, 0.25)  # x = W, W/2, W/4
    fig, axes = plt.subplots(1, len(fractions), figsize=(4 * len(fractions), 4), sharey=True)
    for ax, fraction in zip(axes, fractions):
        for run in runs:
            x = run.x_edges[0] + fraction * run.half_width
            i = run.column(x)
            ax.plot(run.yc, run.mean("uy")[:, i], marker="o", ms=3,
                    label=f"{run.stem} (x = {run.xc[i]:.4g})")
        ax.set_title(f"x = {fraction:g} W", fontsize=9)
        ax.set_xlabel("y / d_p")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("u_y / (g d_p)^(1/2)")
    fig.suptitle("time-averaged u_y along vertical lines", fontsize=10)
    save(fig, out_dir, "uy_profiles.png", written)


def window_means(run, t, y):
    """Means and 95% half-widths of y over the run's averaging windows."""
    out = []
    for t0, t1 in zip(run.averages["t_first"].values, run.averages["t_last"].values):
        inside = np.isfinite(y) & (t >= t0) & (t <= t1)
        n = int(inside.sum())
        if n == 0:
            continue
        values = y[inside]
        half = math.nan
        if n >= 2:
            q = student_t.ppf(0.975, n - 1) if student_t is not None else 1.96
            half = q * values.std(ddof=1) / math.sqrt(n)
        out.append((0.5 * (t0 + t1), values.mean(), half))
    return np.array(out).reshape(-1, 3)


def exit_difference(runs, out_dir, written):
    fig, ax = plt.subplots(figsize=(6, 4.5))
    drawn = 0
    for k, run in enumerate(runs):
        series = run.observable("exit_difference")
        if series is None:
            note(f"{run.path}: no /observables/exit_difference: left out of (n_l - n_s)(t)")
            continue
        t, y, attrs = series
        colour = f"C{k % 10}"
        ax.plot(t, y, color=colour, alpha=0.3, lw=0.8)
        if run.has_average:
            w = window_means(run, t, y)
            ax.errorbar(w[:, 0], w[:, 1], yerr=np.nan_to_num(w[:, 2]), fmt="o", color=colour,
                        capsize=3, label=f"{run.stem}: window means, 95% limits")
        else:
            note(f"{run.path}: no averaging windows: (n_l - n_s)(t) without error bars")
        drawn += 1
        if attrs.get("fit_converged", 0) != 1:
            reason = attrs.get("fit_reason", "no fit stored")
            note(f"{run.path}: no converged fit of exit_difference ({reason})")
            continue
        a, b = attrs["fit_a"], attrs["fit_b"]
        tt = np.linspace(0, t.max(), 200)
        ax.plot(tt, b * (1 - np.exp(-a * tt)), color=colour,
                label=f"{run.stem}: b (1 - e^(-a t)), a = {a:.3g} [{attrs['fit_a_lo']:.3g}, "
                      f"{attrs['fit_a_hi']:.3g}], b = {b:.3g} [{attrs['fit_b_lo']:.3g}, "
                      f"{attrs['fit_b_hi']:.3g}]")
        # The band spans the curves of the limits' corners; it means something
        # only while a's interval stays positive (a run much shorter than 1/a
        # does not resolve the time scale, and e^{-a t} of a negative a explodes).
        if attrs["fit_a_lo"] <= 0:
            note(f"{run.path}: the 95% interval of a includes 0 (the run is short beside 1/a): "
                 "fit drawn without its band")
            continue
        corners = [bb * (1 - np.exp(-aa * tt)) for aa in (attrs["fit_a_lo"], attrs["fit_a_hi"])
                   for bb in (attrs["fit_b_lo"], attrs["fit_b_hi"])]
        ax.fill_between(tt, np.min(corners, axis=0), np.max(corners, axis=0), color=colour,
                        alpha=0.15, lw=0)
    finish_panel(fig, ax, drawn, "no file has exit_difference: no (n_l - n_s)(t) plot",
                 "t / (d_p / g)^(1/2)", "n_l - n_s in the exit region", out_dir,
                 "exit_difference.png", written)


def stair_table(stair, theta):
    text = subprocess.run([stair, "--csv", "--theta-deg", str(theta), "--points", "60"],
                          check=True, capture_output=True, text=True).stdout
    rows = list(csv.DictReader(io.StringIO(
        "\n".join(line for line in text.splitlines() if not line.startswith("#")))))
    return {key: np.array([float(r[key]) for r in rows])
            for key in ("u0", "du_accel", "du_decel")}


def stair_delta_u(stair, out_dir, written):
    if stair is None:
        note("no --stair PATH to granflow-stair: no Delta u curves of the stair model")
        return
    try:
        low, high = stair_table(stair, 12), stair_table(stair, 30)
    except (OSError, subprocess.CalledProcessError) as e:
        note(f"granflow-stair failed ({e}): no Delta u curves")
        return
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(low["u0"], low["du_accel"], color="black", label="(Delta u)^a")
    ax.plot(low["u0"], low["du_decel"], color="blue", label="(Delta u)^d, theta = 12 deg")
    ax.plot(high["u0"], high["du_decel"], color="blue", ls=":",
            label="(Delta u)^d, theta = 30 deg")
    ax.set_xlabel("u0_x,p / (g d_p)^(1/2)")
    ax.set_ylabel("Delta u_x,p / (g d_p)^(1/2)")
    ax.legend()
    save(fig, out_dir, "stair_delta_u.png", written)


def escape_groups(run):
    """Groups whose path contains 'escape' and that hold a 1-D 'vx' dataset
    (one row per escape; optional 'species' and 'edge' rows beside it)."""
    found = []

    def visit(name, obj):
        if ("escape" in name.lower() and isinstance(obj, h5py.Group) and "vx" in obj
                and obj["vx"].ndim == 1):
            found.append((name, obj))
    run.file.visititems(visit)
    return found


def escape_species(run, g):
    """{species index: (name, diameter, critical speed)} for an escape group: its
    own table when it has one (granflow-engine writes the attributes
    species_names, species_diameters, critical_speeds), else the species and
    diameters of /particles/all with sqrt(g d / 2) for g = 1 (reduced units)."""
    a = g.attrs
    if "species_diameters" in a:
        diameters = [float(d) for d in a["species_diameters"]]
        names = ([n.decode() if isinstance(n, bytes) else str(n) for n in a["species_names"]]
                 if "species_names" in a else [f"species {k}" for k in range(len(diameters))])
        critical = ([float(u) for u in a["critical_speeds"]] if "critical_speeds" in a
                    else [math.sqrt(d / 2) for d in diameters])
        return {k: (names[k], diameters[k], critical[k]) for k in range(len(diameters))}
    species, diameter = run.particles["species"][()], run.particles["diameter"][()]
    table = {}
    for k in np.unique(species):
        d = float(diameter[species == k][0])
        table[int(k)] = (f"species {int(k)}", d, math.sqrt(d / 2))
    return table


def is_left(edge):
    """Rows of the left edge, whether edges are stored as numbers (0 left) or names."""
    if edge.dtype.kind in "SUO":
        return np.array([(e.decode() if isinstance(e, bytes) else str(e)).lower().startswith("l")
                         for e in edge])
    return edge == 0


def escape_cdfs(run, g):
    """The escapes of group g per species: a list of (name, diameter, critical
    speed, sorted outward velocities, fraction faster outward than the critical
    speed), and which edges they come from. Outward is away from the stream:
    -u_x at the left edge, +u_x at the right; both edges pooled (the flow is
    symmetric). Without an 'edge' row every escape is taken as the left edge's
    (the paper's figure 2g shows that edge)."""
    vx = g["vx"][()]
    if "edge" in g and g["edge"].shape == vx.shape:
        outward = np.where(is_left(g["edge"][()]), -vx, vx)
        edges = "both edges"
    else:
        outward = -vx
        edges = "left edge (no edge row)"
    keep = np.isfinite(outward)
    if getattr(run, "until", None) is not None and "time" in g:  # granflow.load(..., until)
        keep &= g["time"][()] <= run.until * (1 + 1e-9)
    if "species" in g and g["species"].shape == vx.shape:
        species = g["species"][()]
        groups = [(name, d, u, species == k) for k, (name, d, u) in escape_species(run, g).items()]
    else:
        groups = [("all grains", math.nan, math.nan, np.ones_like(keep))]
    out = []
    for name, d, u, rows in groups:
        v = np.sort(outward[keep & rows])
        if v.size:
            out.append((name, d, u, v, float(np.mean(v > u)) if math.isfinite(u) else math.nan))
    return out, edges


def escape_velocity(runs, out_dir, written):
    series = [(run, name, g) for run in runs for name, g in escape_groups(run)]
    if not series:
        note("no file has escape-velocity data (no group whose path contains 'escape' with a "
             "'vx' dataset): no escape-velocity CDFs")
        return
    fig, ax = plt.subplots(figsize=(6, 4.5))
    drawn = 0
    styles = ["-", "--", "-.", ":"]
    for r, (run, name, g) in enumerate(series):
        cdfs, edges = escape_cdfs(run, g)
        for k, (species, d, u, v, faster) in enumerate(cdfs):
            colour = f"C{k % 10}"
            label = f"{run.stem} {name}: {species}"
            if math.isfinite(d):
                label += f" (d = {d:g}), {v.size} escapes, {faster:.0%} > {u:.2f}"
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=colour,
                    ls=styles[r % len(styles)], label=f"{label}; {edges}")
            if math.isfinite(u) and r == 0:
                ax.axvline(u, color=colour, ls=":", lw=1,
                           label=f"(g d / 2)^(1/2) = {u:.2f} for d = {d:g}")
            drawn += 1
    ax.set_title("grains escaping the feed stream's edges", fontsize=9)
    finish_panel(fig, ax, drawn, "the escape-velocity groups hold no finite velocities: no CDFs",
                 "outward u_x / (g d_p)^(1/2)  (-u_x at the left edge, +u_x at the right)", "CDF",
                 out_dir, "escape_velocity_cdf.png", written)


def free_surface_angle(runs, out_dir, written):
    """theta_left, theta_right per frame (a band of +- one standard error) and
    per window (markers spanning the window) against time; 12 deg marked."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    drawn = 0
    for r, run in enumerate(runs):
        for side, ls, marker in (("left", "-", "o"), ("right", "--", "s")):
            series = run.observable(f"theta_{side}_deg")
            if series is None:
                continue
            t, theta, _ = series
            if not np.any(np.isfinite(theta)):
                note(f"{run.path}: theta_{side}_deg is NaN in every frame (no surface fitted)")
                continue
            colour = f"C{(2 * r + (side == 'right')) % 10}"
            ax.plot(t, theta, color=colour, ls=ls, lw=1, label=f"{run.stem}: theta_{side}")
            se = run.observable(f"theta_{side}_se_deg")
            if se is not None:
                ax.fill_between(t, theta - se[1], theta + se[1], color=colour, alpha=0.15, lw=0)
            beside = f"solids_fraction/free_surface/theta_{side}_deg"
            if run.has_average and beside in run.averages:
                t0, t1 = run.averages["t_first"].values, run.averages["t_last"].values
                ax.errorbar(0.5 * (t0 + t1), run.averages[beside].values, xerr=0.5 * (t1 - t0),
                            fmt=marker, color=colour, ms=4, capsize=2,
                            label=f"{run.stem}: theta_{side} of the window's mean")
            drawn += 1
    ax.axhline(12.0, color="grey", ls=":", label="paper: theta ~ 12 deg")
    finish_panel(fig, ax, drawn,
                 "no file has a finite theta_left_deg or theta_right_deg: no free-surface angle plot",
                 "t / (d_p / g)^(1/2)", "free-surface angle theta / deg", out_dir,
                 "free_surface_angle.png", written)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("files", nargs="+", metavar="RUN.h5")
    parser.add_argument("-o", "--out-dir", default="figures")
    parser.add_argument("--stair", help="path of granflow-stair, for the Delta u curves")
    args = parser.parse_args(argv)
    if student_t is None:
        note("scipy not found: window error bars use 1.96 instead of Student's t")
    os.makedirs(args.out_dir, exist_ok=True)
    runs = [Run(path) for path in args.files]
    written = []
    for run in runs:
        fraction_maps(run, args.out_dir, written)
        streamlines(run, args.out_dir, written)
        shear_temperature(run, args.out_dir, written)
        temperature_midplane(run, args.out_dir, written)
    uy_profiles(runs, args.out_dir, written)
    exit_difference(runs, args.out_dir, written)
    stair_delta_u(args.stair, args.out_dir, written)
    escape_velocity(runs, args.out_dir, written)
    free_surface_angle(runs, args.out_dir, written)
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
