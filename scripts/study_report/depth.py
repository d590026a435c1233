"""The same case at another depth B: a study's cases against a reference
study's (scripts/study.py --reference), window by window over the reference's
averaging windows, each cut at how far the case got, from the frames in it.

A run at the paper's depth (B = 20) takes four times as long as one at B = 5,
so the comparison usually stands on a partial run (a summary as far as the
job got, FetchResultRequest.partial) and its first stretch of flow, not the
steady state. Comparing that stretch at both depths asks whether the depth
changes the answer over the same times of the same protocol. The numbers are
per frame (frames 5 time units apart, taken as independent as the exit rows
do), so they need no closed averaging window, and a single stretch has a 95%
half-width.
"""
import math

import numpy as np

from .cases import Value, over_windows
from .measures import engine_bed_is_open_room, bed_top, intensity_of_segregation, zones

# (key, name in the table): the quantities compared per window.
DEPTH_QUANTITIES = (
    ("bulk_solids_fraction", "bulk solids fraction (engine)"),
    ("bed_height", "bed height [d_p]"),
    ("discharge_per_depth", "discharge rate per unit depth [m_p / (sqrt(d_p/g) d_p)]"),
    ("theta", "free-surface angle, both sides [deg]"),
    ("exit_difference", "(n_l - n_s) in the exit region"),
    ("nl_wall", "n_l in the wall layers"),
    ("nl_band", "n_l in the bands"),
    ("nl_centre", "n_l in the central zone"),
    ("intensity", "intensity of segregation (bulk)"),
    ("intensity_less_sampling", "intensity of segregation less its sampling floor (bulk)"),
)


def per_frame(case):
    """{quantity: (t, per-frame values)} of DEPTH_QUANTITIES for one case,
    read once per case (the table and the figure read the same series)."""
    if "_per_frame" not in case.__dict__:
        case.__dict__["_per_frame"] = frame_series(case)
    return case.__dict__["_per_frame"]


def frame_series(case):
    out = {}
    for key in ("bulk_solids_fraction", "bed_height", "exit_difference"):
        s = case.observable(key)
        if s is not None:
            out[key] = (s[0], s[1])
    s = case.observable("discharged_mass")
    if s is not None and len(s[0]) > 1 and case.depth > 0:
        t, m = s[0], s[1]
        # Each interval's rate, at its end: the frames inside a window are
        # the intervals that end in it.
        out["discharge_per_depth"] = (t[1:], np.diff(m) / np.diff(t) / case.depth)
    left, right = case.observable("theta_left_deg"), case.observable("theta_right_deg")
    if left is not None and right is not None and np.array_equal(left[0], right[0]):
        with np.errstate(invalid="ignore"):
            out["theta"] = (left[0], np.nanmean(np.vstack([left[1], right[1]]), axis=0))
    f = case.run.fields if case.run.has_fields else None
    if f is not None and "count_large" in f and "count_small" in f:
        t = f["time"].values
        large, small = f["count_large"].values, f["count_small"].values
        # The bulk rows per frame: 2 slot widths up to 5 d_p below that frame's
        # bed surface (the engine's, where it is over the open room).
        if engine_bed_is_open_room(case) and "bed_height" in out and np.array_equal(out["bed_height"][0], t):
            tops = out["bed_height"][1]
        else:
            tops = np.full(len(t), bed_top(case))
        wall, band, centre = zones(case)
        series = {"nl_wall": [], "nl_band": [], "nl_centre": [], "intensity": [],
                  "intensity_less_sampling": []}
        for k in range(len(t)):
            rows = case.rows(2.0 * case.slot, tops[k] - 5.0)
            lk, sk = large[k][rows, :], small[k][rows, :]
            for name, cols in (("nl_wall", wall), ("nl_band", band), ("nl_centre", centre)):
                nl, ns = np.nansum(lk[:, cols]), np.nansum(sk[:, cols])
                series[name].append(nl / (nl + ns) if nl + ns > 0 else math.nan)
            series["intensity"].append(intensity_of_segregation(lk, sk))
            series["intensity_less_sampling"].append(intensity_of_segregation(lk, sk, True))
        for name, v in series.items():
            out[name] = (t, np.asarray(v, float))
    return out


def window_value(series, span):
    """The mean of a per-frame series (t, v) over the frames in [t0, t1], with
    its 95% half-width (Student t, each frame one sample: over_windows)."""
    if series is None:
        return Value(math.nan, math.nan, 0)
    t, v = series
    t0, t1 = span
    return over_windows(v[(t >= t0 - 1e-9) & (t <= t1 + 1e-9)])


def depth_verdict(other, references):
    """"beyond" when `other` differs from every reference run by more than
    both the 95% half-width of the difference (the two in quadrature) and the
    largest difference between the reference runs themselves (their fills:
    frames within one window are correlated, so the frames' half-width alone
    understates how far two realisations of one case lie apart); "within"
    otherwise; "not measurable" without a number and a half-width on both
    sides of some comparison."""
    finite = [r for r in references if r.finite()]
    spread = max((abs(a.value - b.value) for a in finite for b in finite), default=0.0)
    judged = []
    for r in finite:
        d = Value(other.value - r.value, math.hypot(other.half, r.half))
        if d.finite() and math.isfinite(d.half):
            judged.append(abs(d.value) > max(d.half, spread))
    if not judged:
        return "not measurable"
    return "beyond" if all(judged) else "within"


def common_spans(case, ref):
    """The reference's averaging windows [t0, t1] that start before the case's
    last frame, each cut at it: [t0, min(t1, reach)]."""
    reach = case.reach if math.isfinite(case.reach) else math.inf
    return [(t0, min(t1, reach)) for t0, t1 in ref.spans if t0 < reach - 1e-9]


def matching_windows(case, ref):
    """(index in case, index in ref, span) of the averaging windows both have
    (the same first and last times)."""
    out = []
    for w, (t0, t1) in enumerate(case.spans):
        for v, (r0, r1) in enumerate(ref.spans):
            if abs(t0 - r0) < 1e-6 and abs(t1 - r1) < 1e-6:
                out.append((w, v, (t0, t1)))
    return out


def depth_rows(cases, refs):
    """Per case of the study with reference cases of its key at another depth:
    per common span (common_spans of the lowest reference seed), each
    quantity: (case, span, quantity name, references, [their Values], the
    case's Value, verdict). References: every seed of the key at the other
    depth, lowest first (they share the protocol's windows)."""
    rows = []
    for c in cases:
        mine = sorted((r for r in refs if r.key == c.key and r.depth != c.depth), key=lambda r: r.seed)
        if not mine:
            continue
        for span in common_spans(c, mine[0]):
            for key, label in DEPTH_QUANTITIES:
                ref_values = [window_value(per_frame(r).get(key), span) for r in mine]
                value = window_value(per_frame(c).get(key), span)
                rows.append((c, span, label, mine, ref_values, value, depth_verdict(value, ref_values)))
    return rows


def depth_markdown(rows):
    """The depth rows as a markdown table, "" without any."""
    if not rows:
        return ""
    within = sum(r[6] == "within" for r in rows)
    beyond = sum(r[6] == "beyond" for r in rows)
    c, refs = rows[0][0], rows[0][3]
    ref_heads = " | ".join(f"B = {r.depth:g}, seed {r.seed}" for r in refs)
    reach = f" (partial: to t = {c.reach:g} of {c.duration:g})" if c.partial else ""
    head = (f"\nAt another depth: {c.run.stem} at B = {c.depth:g}{reach} against the reference "
            f"study's runs of its case at B = {refs[0].depth:g}, over the reference's averaging "
            "windows up to the case's last frame. Each number is the mean over the frames "
            "of the span ± its 95% half-width "
            "(Student t, frames 5 time units apart taken as independent; the discharge rate "
            "per frame interval, over the depth). *beyond*: the value differs from every "
            "reference fill by more than the two half-widths in quadrature and by more than the "
            "reference fills differ from each other (frames within a window are correlated, so "
            "their half-width alone understates the spread between realisations); *within* "
            f"otherwise. {within} within, {beyond} beyond.\n\n")
    lines = [f"| window | quantity | {ref_heads} | B = {c.depth:g} | at B = {c.depth:g} |",
             "|---|---|" + "---|" * len(refs) + "---|---|"]
    for c, span, label, _, ref_values, value, verdict in rows:
        cells = [f"[{span[0]:g}, {span[1]:g}]", label] + [v.text() for v in ref_values] + \
            [value.text(), f"**{verdict}**"]
        lines.append("| " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"
