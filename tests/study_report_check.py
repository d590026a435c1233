#!/usr/bin/python3
"""Checks the study report's own measurements against what they must equal.

  study_report_check.py STUDY_DIR

On the committed study (results/paper-B5):
- region_series over the engine's exit region (the slot's width, 10 d_p above
  the plate), summed from the binned count fields, is the engine's own
  /observables/exit_difference in every frame: the count fields, the bin
  selection and the composition agree with the engine's grain-by-grain count;
- the bins' open room (open_area) leaves out exactly the inserts' disks;
- the report's free surface (surface_theta) is the engine's in every window
  of every run whose engine counts the inserts as bed (all runs without
  inserts), and with inserts no column's surface ends at an insert;
- the stream leaving the slot lies above the bed, and last_window_mean is the
  mean of the frames in the last averaging window, with Student's t;
- Danckwerts' intensity of segregation on made-up bins of known answer, and
  its sampling floor: a random mixture's intensity is 1 / sqrt(grains per
  bin), and near 0 less the floor;
- the seed rows (seed_rows) on made-up cases: a difference inside the two
  CIs in quadrature is "within", one outside "beyond", one without a CI
  "not measurable", a case at one seed gives no row;
- the depth verdict (depth_verdict) on made-up values: beyond only when the
  difference to every reference fill exceeds both the CIs in quadrature and
  the fills' own spread; and the depth rows (depth_rows) on the committed
  no-insert fills, the second read as if at another depth: a row per
  quantity per common window, whose exit-region and discharge numbers are
  those of the frames in the window;
- saturating_fit's 95% limits hold the true a and b of made-up noisy
  b (1 - e^{-at}) series about 95% of the time, and a series still rising
  linearly gets no plateau.
Exit status 0 when all hold, 1 naming the first that does not.
"""
import math
import os
import sys

import numpy as np

here = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(here, "..", "scripts"))
from study_report.cases import Value, load_cases, t_quantile  # noqa: E402
from study_report.depth import DEPTH_QUANTITIES, depth_rows, depth_verdict  # noqa: E402
from study_report.table import SEED_QUANTITIES, seed_rows  # noqa: E402
from study_report.measures import (STREAM_DEPTH, bed_top, disk_area_in_rect,  # noqa: E402
                                   engine_surface_counts_inserts, exit_stream_series,
                                   intensity_of_segregation,
                                   last_window_mean, open_area, region_series, saturating_fit,
                                   stream_blocked, surface_heights, surface_theta)


def expect(ok, what):
    if not ok:
        print(f"study_report_check: FAILED: {what}", file=sys.stderr)
        sys.exit(1)


class FakeCase:
    def __init__(self, key, seed):
        self.key, self.seed = key, seed


def check_seed_rows():
    a1, a2, b1 = FakeCase("a", 1), FakeCase("a", 2), FakeCase("b", 1)
    nan = Value(math.nan)
    base = {name: nan for name, _ in SEED_QUANTITIES}
    m = {c: dict(base, fit={"converged": False}) for c in (a1, a2, b1)}
    # 0.3 apart: within 0.3 + (0.4, 0.3 in quadrature: 0.5); beyond (0.1, 0.1: 0.14).
    m[a1]["discharge_rate"], m[a2]["discharge_rate"] = Value(10.0, 0.4, 3), Value(10.3, 0.3, 3)
    m[a1]["theta"], m[a2]["theta"] = Value(16.0, 0.1, 3), Value(16.3, 0.1, 3)
    m[a1]["nl_wall"], m[a2]["nl_wall"] = Value(0.2, math.nan, 3), Value(0.25, 0.01, 3)
    m[a1]["fit"] = m[a2]["fit"] = {"converged": True, "b": Value(0.1, 0.02), "a": Value(0.01, 0.001)}
    rows = {(r[0], r[1]): r for r in seed_rows([b1, a2, a1], m)}
    expect(all(case == "a seeds 1 and 2" for case, _ in rows) and len(rows) == len(SEED_QUANTITIES),
           f"seed rows for {sorted({c for c, _ in rows})}, {len(rows)} of them")
    verdict = {label: r[5] for (_, label), r in rows.items()}
    expect(verdict["discharge rate"] == "within" and verdict["free-surface angle [deg]"] == "beyond"
           and verdict["n_l in the wall layers"] == "not measurable"
           and verdict["fit b (exit region)"] == "within",
           f"seed verdicts {verdict}")
    d = rows[("a seeds 1 and 2", "discharge rate")][4]
    expect(math.isclose(d.value, 0.3) and math.isclose(d.half, 0.5), f"difference {d.value} ± {d.half}")


def check_depth_verdict():
    v = Value
    fills = [v(10.0, 0.1, 20), v(10.5, 0.1, 20)]  # two fills 0.5 apart
    expect(depth_verdict(v(10.3, 0.1, 20), fills) == "within", "between the fills")
    expect(depth_verdict(v(10.8, 0.1, 20), fills) == "within", "0.3 from one fill, within their spread")
    expect(depth_verdict(v(11.2, 0.1, 20), fills) == "beyond", "past both fills and their spread")
    expect(depth_verdict(v(10.3, 0.1, 20), fills[:1]) == "beyond", "one fill: 0.3 past 0.14")
    expect(depth_verdict(v(10.1, 0.1, 20), fills[:1]) == "within", "one fill: 0.1 within 0.14")
    expect(depth_verdict(v(10.3), fills) == "not measurable", "no half-width")
    expect(depth_verdict(v(math.nan), fills) == "not measurable", "no number")


def check_depth_rows(study_dir):
    """The second no-insert fill as a run at B = 20 against the first."""
    _, cases = load_cases(study_dir, None)
    refs = [c for c in cases if c.key == "no-insert" and c.seed == 1]
    others = [c for c in cases if c.key == "no-insert" and c.seed == 2]
    if not (refs and others):
        return
    ref, other = refs[0], others[0]
    true_depth, other.depth = other.depth, 20.0
    rows = depth_rows([other], [ref])
    spans = sorted({r[1] for r in rows})
    expect(len(spans) == other.run.windows() and len(rows) == len(spans) * len(DEPTH_QUANTITIES),
           f"depth rows: {len(rows)} over {len(spans)} windows")
    for span in spans:
        at = {r[2]: r for r in rows if r[1] == span}
        t, y, _ = other.observable("exit_difference")
        inside = (t >= span[0] - 1e-9) & (t <= span[1] + 1e-9)
        got = at["(n_l - n_s) in the exit region"][5]
        expect(math.isclose(got.value, y[inside].mean()) and got.n == inside.sum(),
               f"window {span}: exit region {got.value} of {got.n} frames, "
               f"the observable {y[inside].mean()} of {inside.sum()}")
        t, m, _ = other.observable("discharged_mass")
        ends = (t[1:] >= span[0] - 1e-9) & (t[1:] <= span[1] + 1e-9)
        rate = (np.diff(m) / np.diff(t))[ends].mean() / 20.0
        got = [r for k, r in at.items() if k.startswith("discharge rate per unit depth")][0][5]
        expect(math.isclose(got.value, rate), f"window {span}: discharge per depth {got.value}, {rate}")
        # The same grains' fields at 4 times the depth: a quarter of the rate per depth.
        ref_rate = [r for k, r in at.items() if k.startswith("discharge rate per unit depth")][0][4][0]
        expect(0.2 < got.value / ref_rate.value < 0.3, f"window {span}: rates {got.value}, {ref_rate.value}")
    # As if it had got to t = 200 only: the windows cut there, the frames up to it.
    true_reach, other.reach = other.reach, 200.0
    rows = depth_rows([other], [ref])
    spans = sorted({r[1] for r in rows})
    expect(spans == [ref.spans[0], (ref.spans[1][0], 200.0)], f"spans to t = 200: {spans}")
    t, y, _ = other.observable("exit_difference")
    inside = (t >= spans[1][0] - 1e-9) & (t <= 200.0 + 1e-9)
    got = [r for r in rows if r[1] == spans[1] and r[2].startswith("(n_l - n_s)")][0][5]
    expect(math.isclose(got.value, y[inside].mean()) and got.n == inside.sum(),
           f"exit region to t = 200: {got.value} of {got.n}, {y[inside].mean()} of {inside.sum()}")
    other.depth, other.reach = true_depth, true_reach


def main():
    _, cases = load_cases(sys.argv[1], None)
    expect(len(cases) >= 1, f"no finished case in {sys.argv[1]}")
    for c in cases:
        t, d = region_series(c, c.W - 0.5 * c.slot, c.W + 0.5 * c.slot, 0.0, c.slot)
        te, de, _ = c.observable("exit_difference")
        expect(np.array_equal(t, te), f"{c.label()}: the field frames are not the observable's")
        same = np.isclose(d, de, rtol=0, atol=1e-12) | (np.isnan(d) & np.isnan(de))
        expect(same.all(), f"{c.label()}: the exit region from the count fields differs from "
               f"exit_difference in {int((~same).sum())} frames")
        # The room the inserts take from the bins is their cross-section.
        covered = (1 - open_area(c)).sum() * np.diff(c.run.x_edges)[0] * np.diff(c.run.y_edges)[0]
        disks = sum(math.pi * d * d / 4 for _, _, d in c.inserts)
        expect(abs(covered - disks) <= 1e-9 * disks + 1e-12,
               f"{c.label()}: the inserts cover {covered} of the bins, their disks {disks}")
        # The free surface: the engine's where it counts the inserts as bed.
        a = c.run.averages
        for w in range(c.run.windows()):
            left, right = surface_theta(c, w)
            if engine_surface_counts_inserts(c):
                base = "solids_fraction/free_surface"
                el, er = a[f"{base}/theta_left_deg"].values[w], a[f"{base}/theta_right_deg"].values[w]
                expect(math.isclose(left, el, abs_tol=1e-9) and math.isclose(right, er, abs_tol=1e-9),
                       f"{c.label()} window {w}: free surface {left}, {right}, the engine's {el}, {er}")
            xc, hgt, side = surface_heights(c, w)
            for x, y, d in c.inserts:
                # Over the column's centre the insert's top is at y + (r^2 - dx^2)^1/2;
                # the surface may lie up to a bin below it, where the bin is half covered.
                through = (np.abs(xc - x) < 0.5 * d) & np.isfinite(hgt)
                local_top = y + np.sqrt(np.clip((0.5 * d) ** 2 - (xc - x) ** 2, 0, None))
                expect((hgt[through] > local_top[through] - 2.0).all(),
                       f"{c.label()} window {w}: a surface below the top of the insert at x = {x}")
        s = exit_stream_series(c)
        expect(bed_top(c) < c.height - STREAM_DEPTH - 2.0, f"{c.label()}: the bed reaches the stream")
        expect((s is None) == bool(stream_blocked(c)),
               f"{c.label()}: a stream leaving the slot {'read' if s is not None else 'missing'} "
               f"with an insert's top at {stream_blocked(c)}")
        if s is None:
            continue
        ts, ds = s
        expect(np.isfinite(ds[ts > 50]).all(), f"{c.label()}: a flow frame without grains in the stream")
        t0, t1 = c.spans[-1]
        v = ds[(ts >= t0) & (ts <= t1)]
        last = last_window_mean(c, s)
        expect(math.isclose(last.value, v.mean()) and last.n == v.size,
               f"{c.label()}: last window {last.value} of {last.n}, frames {v.mean()} of {v.size}")
        expect(math.isclose(last.half, t_quantile(v.size) * v.std(ddof=1) / math.sqrt(v.size)),
               f"{c.label()}: last window's half-width {last.half}")

    # Danckwerts' intensity: 0 mixed, 1 segregated, 0.6 for bins of n_l 0.8
    # and 0.2 in equal numbers (standard deviation 0.3 about 0.5, over 0.5).
    check_seed_rows()
    check_depth_verdict()
    check_depth_rows(sys.argv[1])
    expect(intensity_of_segregation(np.full(6, 3.0), np.full(6, 5.0)) == 0.0, "mixed bins")
    expect(math.isclose(intensity_of_segregation(np.array([4.0, 0, 7, 0]), np.array([0, 9.0, 0, 2])),
                        1.0), "bins of one species each")
    expect(math.isclose(intensity_of_segregation(np.array([8.0, 2, 8, 2, 0]), np.array([2.0, 8, 2, 8, 0])),
                        0.6), "bins of n_l 0.8 and 0.2 (and one empty)")
    # A random mixture: 400 bins of 50 grains, each grain large with probability 0.5.
    # Its intensity is the sampling floor 1 / sqrt(50) = 0.141; less that, near 0.
    rng = np.random.default_rng(7)
    large = rng.binomial(50, 0.5, 400).astype(float)
    raw, less = intensity_of_segregation(large, 50 - large), intensity_of_segregation(large, 50 - large, True)
    expect(abs(raw - 1 / math.sqrt(50)) < 0.015 and less < 0.05,
           f"a random mixture: intensity {raw} (floor {1 / math.sqrt(50):.3f}), less the floor {less}")
    # Segregated bins keep their intensity less the floor: 0.6 of bins of 50.
    large = np.tile([40.0, 10.0], 200)
    less = intensity_of_segregation(large, 50 - large, True)
    expect(math.isclose(less, math.sqrt(0.36 - 1 / 50)), f"bins of n_l 0.8 and 0.2 of 50: {less}")

    # The disk's area in a rectangle: a quadrant, a tiling, nothing outside.
    r = 7.5
    expect(math.isclose(disk_area_in_rect(3.0, 4.0, r, 3.0, 20.0, 4.0, 20.0), math.pi * r * r / 4),
           "the disk's quadrant")
    tiled = sum(disk_area_in_rect(3.3, 4.4, r, x, x + 2, y, y + 2)
                for x in range(-6, 14, 2) for y in range(-6, 16, 2))
    expect(math.isclose(tiled, math.pi * r * r, rel_tol=1e-12), f"the disk's tiles sum to {tiled}")
    expect(disk_area_in_rect(0.0, 0.0, r, 5.4, 8.0, 5.4, 8.0) == 0.0, "the corner outside the disk")

    # The 95% limits hold the true a and b in about 95% of noisy series.
    t = np.arange(0.0, 600.0, 5.0)
    series, inside = 200, {"a": 0, "b": 0}
    for seed in range(series):
        rng = np.random.default_rng(seed)
        fit = saturating_fit(t, 0.4 * (1 - np.exp(-0.01 * t)) + rng.normal(0, 0.01, t.size))
        expect(fit["converged"] and fit["determined"],
               f"seed {seed}: the made-up saturating series was not fitted with a determined a")
        for name, true in (("a", 0.01), ("b", 0.4)):
            inside[name] += abs(fit[name].value - true) <= fit[name].half
    for name, n in inside.items():
        expect(0.90 <= n / series <= 0.99, f"the 95% limits of {name} hold the true value in "
               f"{n} of {series} series")
    rng = np.random.default_rng(0)
    linear = saturating_fit(t, 1e-4 * t + rng.normal(0, 0.01, t.size))
    expect(not linear["determined"], "a series rising linearly was given a plateau")
    print(f"study_report_check: {len(cases)} cases: exit region = exit_difference, stream and "
          "last window, free surface, fits: ok")


if __name__ == "__main__":
    main()
