#!/usr/bin/python3
"""Error against wall time from bench_accuracy's CSV: the plot with the Pareto
front, the Markdown table, and the flow quantities' error models.

    /usr/bin/python3 scripts/accuracy.py docs/accuracy.csv -o docs/accuracy.png [--table]

One panel per flow quantity: each run of the ladder (not the references,
whose error is 0 by definition) at its cost and its error against its group's
reference. The cost axis is the run's measured wall time (--cost wall, the
default: run the ladder on a quiet machine), or its particle-steps (grains x
steps, what the run does: --cost particle-steps, for a ladder measured on a
shared machine, whose wall times scatter by more than the settings differ);
the Pareto front (the runs no cheaper run beats) as a step line; the statistical floor (chaos: runs that differ by 1e-9 d_p or by
the Verlet skin) as a dashed line. Errors below the floor say nothing about
the setting.

The error models (engine/src/accuracy.cpp) for the flow: error = max(floor,
a1 f + a2 f^2), f = dt / t_s, fitted over the dt group's errors that stand
above twice the floor (relative residuals, both coefficients >= 0) when at
least two do and the errors grow with the step; otherwise a1 = a2 = 0 and
the floor is the larger of the statistical floor and the dt group's largest
error.
"""
import argparse
import csv
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

QUANTITIES = [("discharge_rate", "discharge rate Q/B (relative)"),
              ("exit_difference", "exit n_l - n_s (absolute)"),
              ("solids_fraction", "bulk solids fraction (relative)"),
              ("uy_profile", "u_y(x) profile (relative L2)")]
MARKERS = {"dt": "o", "k_n": "s", "depth": "^", "skin": "D", "floor": "x"}


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    runs = [r for r in rows if r["group"] != "floor" or r["setting"] != "statistical floor"]
    floor = next(r for r in rows if r["setting"] == "statistical floor")
    return runs, {q: float(floor["err_" + q]) for q, _ in QUANTITIES}


def pareto(points):
    """(wall, error) pairs no cheaper point beats, by wall time."""
    front, best = [], math.inf
    for w, e in sorted(points):
        if e < best:
            front.append((w, e))
            best = e
    return front


def fit_two_term(x, y, q=2.0):
    """y = a1 x + a2 x^q minimising sum ((model / y) - 1)^2, a1, a2 >= 0."""
    u = [xi / yi for xi, yi in zip(x, y)]
    v = [xi ** q / yi for xi, yi in zip(x, y)]
    s11, s12, s22 = sum(a * a for a in u), sum(a * b for a, b in zip(u, v)), sum(b * b for b in v)
    b1, b2 = sum(u), sum(v)
    det = s11 * s22 - s12 * s12
    if len(x) >= 2 and det > 0:
        a1, a2 = (b1 * s22 - b2 * s12) / det, (s11 * b2 - s12 * b1) / det
        if a1 >= 0 and a2 >= 0:
            return a1, a2
    one, two = (b1 / s11, 0.0), (0.0, b2 / s22)

    def res(m):
        return sum(((m[0] * xi + m[1] * xi ** q) / yi - 1) ** 2 for xi, yi in zip(x, y))
    return one if res(one) <= res(two) else two


def models(runs, floors):
    dt = [r for r in runs if r["group"] == "dt"]
    fs = [float(r["fraction"]) for r in dt]
    out = []
    for q, _ in QUANTITIES:
        errs = sorted((float(r["fraction"]), float(r["err_" + q])) for r in dt if r["reference"] == "0")
        pts = [(f, e) for f, e in errs if e > 2 * floors[q]]
        # A model of the step needs two points above twice the floor at least
        # (one point, unconfirmed by its neighbours, is as likely the floor's
        # tail), and errors that grow with the step: errors that do not are
        # chaos the three-sample floor underestimates. Without both, the model
        # is flat: the larger of the floor and the largest error the dt group
        # measured, a level every measured step was seen to keep.
        grows = all(a[1] <= b[1] for a, b in zip(errs, errs[1:]))
        if len(pts) >= 2 and grows:
            a1, a2 = fit_two_term(*zip(*pts))
            level = floors[q]
        else:
            a1, a2 = 0.0, 0.0
            level = max([floors[q]] + [e for _, e in errs])
        out.append((q, a1, a2, min(fs), max(fs), level, len(pts), grows))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("csv")
    p.add_argument("-o", "--output", default="accuracy.png")
    p.add_argument("--table", action="store_true", help="print the Markdown table of the runs")
    p.add_argument("--cost", choices=["wall", "particle-steps"], default="wall",
                   help="the cost axis: measured wall time, or particle-steps")
    args = p.parse_args()
    cost_key = "wall_s" if args.cost == "wall" else "particle_steps"
    runs, floors = read(args.csv)
    rates = sorted(float(r["particle_steps"]) / float(r["wall_s"]) for r in runs)
    rate = rates[len(rates) // 2]

    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True)
    for ax, (q, title) in zip(axes.flat, QUANTITIES):
        pts = []
        for group, marker in MARKERS.items():
            sel = [r for r in runs if r["group"] == group and r["reference"] == "0"]
            if not sel:
                continue
            w = [float(r[cost_key]) for r in sel]
            e = [float(r["err_" + q]) for r in sel]
            ax.scatter(w, e, marker=marker, label=group, zorder=3)
            for r, wi, ei in zip(sel, w, e):
                ax.annotate(r["setting"].replace(" t_s", ""), (wi, ei), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
            pts += [(wi, ei) for wi, ei in zip(w, e) if ei > 0]
        front = pareto(pts)
        if front:
            fw, fe = zip(*front)
            ax.step(fw, fe, where="post", color="k", lw=1, label="Pareto front")
        ax.axhline(floors[q], color="grey", ls="--", lw=1, label="statistical floor")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if args.cost == "particle-steps":
            top = ax.secondary_xaxis("top", functions=(lambda x: x / rate, lambda t: t * rate))
            top.tick_params(labelsize=7)
            if ax in axes[0]:
                top.set_xlabel(f"wall time at the median rate {rate:.3g} particle-steps/s [s]", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("wall time of the flow [s]" if args.cost == "wall" else "particle-steps of the flow (cost)")
    for ax in axes[:, 0]:
        ax.set_ylabel("error against the group's reference")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("reduced channel: error against run time (bench_accuracy)", fontsize=10, y=0.995)
    fig.tight_layout()
    fig.savefig(args.output, dpi=120)
    print(f"wrote {args.output}")

    print("\nflow error models (engine/src/accuracy.cpp), error = max(floor, a1 f + a2 f^2):")
    for q, a1, a2, fmin, fmax, floor, n, grows in models(runs, floors):
        print(f"    {q:16s} a1 {a1:.4g}, a2 {a2:.4g}, q 2, f in [{fmin:.4g}, {fmax:.4g}], "
              f"floor {floor:.4g}  ({n} points above 2 x floor; errors "
              f"{'grow' if grows else 'do not grow'} with the step)")

    if args.table:
        print(f"\nmedian rate {rate:.3g} particle-steps/s")
        print("\n| group | setting | dt | wall s | particle-steps | Q/B | err Q | err exit | err phi | err u_y |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in runs:
            ref = " (reference)" if r["reference"] == "1" else ""
            print(f"| {r['group']} | {r['setting']}{ref} | {float(r['dt']):.3g} | {float(r['wall_s']):.1f} | "
                  f"{float(r['particle_steps']):.3g} | {float(r['discharge_rate']):.3f} | "
                  + " | ".join(f"{float(r['err_' + q]):.2g}" for q, _ in QUANTITIES) + " |")
        print("| floor | statistical floor | | | | | "
              + " | ".join(f"{floors[q]:.2g}" for q, _ in QUANTITIES) + " |")


if __name__ == "__main__":
    main()
