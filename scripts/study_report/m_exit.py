"""The exit region and the stream leaving the slot: their (n_l - n_s)(t) and its
saturating fit."""
import math
import warnings

import numpy as np

from .cases import Value, note, t_quantile
from .m_bed import bed_top


NO_FIT = {"b": Value(math.nan), "a": Value(math.nan), "converged": False, "determined": False}


def fit_record(a, b):
    """A fit b (1 - e^{-at}) that converged: determined when the 95% interval
    of a excludes 0. One that reaches 0 is a series still rising about
    linearly, b (1 - e^{-at}) ~ a b t, which fixes the product, not b: its b
    is no plateau to compare."""
    return {"a": a, "b": b, "converged": True, "determined": a.value - a.half > 0}


def exit_plateau(case):
    """The engine's exit region: the fit b (1 - e^{-at}) stored with the file
    (b, a with 95% limits) and the last window's mean of (n_l - n_s), which is
    what the cases are compared by (equal times: most are still changing at
    the end, their fit's a undetermined)."""
    s = case.observable("exit_difference")
    if s is None:
        return NO_FIT, Value(math.nan, math.nan, 0)
    t, y, attrs = s
    fit = NO_FIT
    if attrs.get("fit_converged", 0) == 1:
        n = int(attrs.get("fit_samples", 0))
        fit = fit_record(Value(attrs["fit_a"], 0.5 * (attrs["fit_a_hi"] - attrs["fit_a_lo"]), n),
                         Value(attrs["fit_b"], 0.5 * (attrs["fit_b_hi"] - attrs["fit_b_lo"]), n))
    return fit, last_window_mean(case, (t, y))


STREAM_DEPTH = 8.0  # d_p below the plate: the stream as it leaves the slot


def region_series(case, x_lo, x_hi, y_lo, y_hi):
    """(t, n_l - n_s) per frame of the grains whose centres lie in the bins
    with centres in [x_lo, x_hi) x [y_lo, y_hi) (x from the left wall), from
    the binned count fields; None without per-frame count fields."""
    f = case.run.fields if case.run.has_fields else None
    if f is None or "count_large" not in f:
        return None
    cols, rows = case.columns(x_lo, x_hi), case.rows(y_lo, y_hi)
    n_l = f["count_large"].values[:, rows][:, :, cols].sum(axis=(1, 2))
    n_s = f["count_small"].values[:, rows][:, :, cols].sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return f["time"].values, (n_l - n_s) / (n_l + n_s)


def stream_blocked(case):
    """The top of the highest insert whose top lies in the stream leaving the
    slot (y above H - STREAM_DEPTH, across the slot's width), or 0."""
    tops = [y + 0.5 * d for x, y, d in case.inserts
            if y + 0.5 * d > case.height - STREAM_DEPTH and abs(x - case.W) < 0.5 * (d + case.slot)]
    return max(tops) if tops else 0.0


def exit_stream_series(case):
    """(t, n_l - n_s) per frame of the stream leaving the slot: the slot's
    width and the STREAM_DEPTH d_p below the plate (in the periodic box the
    top of the channel below, y in [H - 8, H)). The paper's section 3.2 reads
    the exit zone as the exit stream of one tray, the inlet of the next; this
    is that stream, free of the choice of a region inside the bed. None (with
    a note) without per-frame count fields, when the bed reaches within 2 d_p
    of the region, or when an insert's top lies in it (one insert at L = 45:
    its top at 52.5, the stream lands on it at once and heaps there, so the
    region holds that heap and not a falling stream; stream_blocked)."""
    y0 = case.height - STREAM_DEPTH
    if bed_top(case) > y0 - 2.0:
        note(f"{case.label()}: the bed reaches {bed_top(case):.3g}, into the stream below the slot "
             f"(from {y0:g}): no exit-stream composition")
        return None
    if stream_blocked(case):
        note(f"{case.label()}: an insert's top ({stream_blocked(case):.3g}) lies in the stream "
             f"below the slot (from {y0:g}): no exit-stream composition")
        return None
    s = region_series(case, case.W - 0.5 * case.slot, case.W + 0.5 * case.slot, y0, case.height)
    if s is None:
        note(f"{case.label()}: no per-frame count fields: no exit-stream composition")
    return s


def last_window_mean(case, s):
    """The last averaging window's mean of a per-frame series (t, y) with its
    95% half-width over the frames in it (Student t; frames 5 time units
    apart taken as independent)."""
    if s is None or not case.spans:
        return Value(math.nan, math.nan, 0)
    t, y = s
    t0, t1 = case.spans[-1]
    v = y[(t >= t0) & (t <= t1) & np.isfinite(y)]
    if v.size < 2:
        return Value(v[0] if v.size else math.nan, math.nan, int(v.size))
    return Value(v.mean(), t_quantile(v.size) * v.std(ddof=1) / math.sqrt(v.size), v.size)


# Regions for the exit zone's definition (measures.exit_regions): (name, half
# width about the centre line, y range) in d_p, None for the slot's half width
# and for y in [0, slot width): the first is the engine's exit region.
EXIT_REGIONS = (("slot width, y 0-10 (the engine's exit region)", None, None),
                ("slot width, y 0-4", None, (0.0, 4.0)),
                ("slot width, y 0-20", None, (0.0, 20.0)),
                ("W +- 9, y 0-10", 9.0, (0.0, 10.0)),
                ("W +- 15, y 0-10", 15.0, (0.0, 10.0)))


def exit_regions(case):
    """The last window's (n_l - n_s) in each of EXIT_REGIONS: how much the
    exit zone's value depends on where it is drawn."""
    out = []
    for name, half, ys in EXIT_REGIONS:
        half = 0.5 * case.slot if half is None else half
        ys = (0.0, case.slot) if ys is None else ys
        out.append((name, last_window_mean(case, region_series(case, case.W - half,
                                                               case.W + half, *ys))))
    return out


def saturating_fit(t, y):
    """b (1 - e^{-at}) fitted to (t, y) as the engine fits exit_difference
    (unweighted least squares, covariance (J^T J)^-1 rss / (n - 2), Student t
    limits at 95%): a fit_record, or NO_FIT."""
    from scipy.optimize import curve_fit
    none = NO_FIT
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    if t.size < 3 or np.ptp(t) <= 0:
        return none
    a0 = 3.0 / np.ptp(t)
    b0 = float(np.mean(y[t >= np.median(t)])) / (1 - math.exp(-a0 * np.median(t)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an undetermined covariance is no fit
        try:
            p, cov = curve_fit(lambda tt, a, b: b * (1 - np.exp(-a * tt)), t, y, p0=(a0, b0),
                               maxfev=10000)
        except (RuntimeError, ValueError, Warning):
            return none
    se = np.sqrt(np.diag(cov))
    if not np.all(np.isfinite(se)):
        return none
    q = t_quantile(t.size - 1)  # t_{0.975, n - 2}
    return fit_record(Value(p[0], q * se[0], t.size), Value(p[1], q * se[1], t.size))


def exit_stream(case):
    """exit_stream_series: its fit b (1 - e^{-at}) (the paper's model) and
    its last window's mean. The stream is still changing at t = 600, so the
    last window, not a steady mean, is what the cases are compared by."""
    s = exit_stream_series(case)
    if s is None:
        return NO_FIT, Value(math.nan, math.nan, 0)
    return saturating_fit(*s), last_window_mean(case, s)
