"""The free surface: its heights per column and theta per side, over the
report's windows."""
import math

import numpy as np

from .m_inserts import covered_fraction


def surface_options(case):
    """The engine's free-surface options, from the theta observable's
    attributes (the engine's defaults where a file lacks one)."""
    s = case.observable("theta_left_deg")
    a = s[2] if s is not None else {}
    return {"threshold": float(a.get("threshold", 0.3)), "y_min": float(a.get("y_min", 2.0)),
            "wall_left": float(a.get("wall_left", 0.0)), "wall_right": float(a.get("wall_right", case.width)),
            "wall_margin": float(a.get("wall_margin", 2.0)),
            "stream_centre": float(a.get("stream_centre", case.W)),
            "stream_half_width": float(a.get("stream_half_width", 0.5 * case.slot + 1.0))}


def engine_surface_counts_inserts(case):
    """Whether the engine's free surface counts the inserts' room as bed
    (attribute `obstacles`): always without inserts. Earlier engines read an
    insert buried in the bed as the bed's end."""
    s = case.observable("theta_left_deg")
    return not case.inserts or (s is not None and "obstacles" in s[2])


def surface_heights(case, w):
    """The engine's free surface (granflow/measure/free_surface.hpp) of window
    w's mean solids fraction, the inserts' room counted as bed at twice the
    threshold and the surface above every insert standing in bed: per bin
    column its centre x, its height (NaN where none is found) and its side
    ("left", "right", or None: the stream or a wall). Made once per window
    (theta, its parts and the figure read the same surface)."""
    cache = case.__dict__.setdefault("_surfaces", {})
    if w not in cache:
        cache[w] = _surface_heights(case, w)
    return cache[w]


def _surface_heights(case, w):
    o = surface_options(case)
    thr = o["threshold"]
    cover = covered_fraction(case)
    phi = case.field("solids_fraction", w) + cover * 2.0 * thr
    xc, yc = case.run.xc - case.x0, case.run.yc
    j0 = int(np.searchsorted(yc, o["y_min"], side="left"))
    heights = np.full(len(xc), math.nan)
    for i in range(len(xc)):
        if j0 >= len(yc) or not (np.isfinite(phi[j0, i]) and phi[j0, i] >= thr):
            continue
        # A drop counts only above the bins where an insert stands in bed (a
        # cavity under an insert, or its loose wake, is not the surface).
        solid = np.nonzero((cover[:, i] > 0) & (phi[:, i] >= thr))[0]
        top_covered = int(solid[-1]) if solid.size else -1
        for j in range(j0 + 1, len(yc)):
            here, below = phi[j, i], phi[j - 1, i]
            if not np.isfinite(here):
                break
            if here < thr <= below and j > top_covered:
                heights[i] = yc[j - 1] + (below - thr) / (below - here) * (yc[j] - yc[j - 1])
                break
    c, half, margin = o["stream_centre"], o["stream_half_width"], o["wall_margin"]
    side = [None if abs(x - c) < half else
            ("left" if x >= o["wall_left"] + margin else None) if x < c else
            ("right" if x <= o["wall_right"] - margin else None) for x in xc]
    return xc, heights, side


def surface_theta(case, w, part=None):
    """theta of window w per side (left, right) [deg], positive when the
    surface rises towards the stream, from surface_heights. part "outer"
    fits only the columns less than W/2 from their wall, "inner" the others
    (W/2 from the wall to the stream's edge); None all of a side's columns."""
    xc, hgt, side = surface_heights(case, w)
    out = []
    for name, sign in (("left", 1.0), ("right", -1.0)):
        from_wall = xc if name == "left" else case.width - xc
        keep = np.array([s == name for s in side]) & np.isfinite(hgt)
        if part == "outer":
            keep &= from_wall < 0.5 * case.W
        elif part == "inner":
            keep &= from_wall >= 0.5 * case.W
        if keep.sum() < 2:
            out.append(math.nan)
            continue
        slope = np.polyfit(xc[keep], hgt[keep], 1)[0]
        out.append(math.degrees(math.atan(sign * slope)))
    return tuple(out)


def surface_under_inserts(case):
    """(lowest surface, lowest insert bottom) when, in the last steady window,
    some side column's surface lies below the lower edge of every insert: the
    inserts then stand out of the bed, and a line over the columns runs from
    the bed beside them up onto whatever rests on their tops, not along one
    surface. None otherwise (and without inserts)."""
    if not case.inserts or not case.steady:
        return None
    _, hgt, side = surface_heights(case, case.steady[-1])
    on_side = np.array([s is not None for s in side]) & np.isfinite(hgt)
    if not on_side.any():
        return None
    low = float(hgt[on_side].min())
    bottom = min(y - 0.5 * d for _, y, d in case.inserts)
    return (low, bottom) if low < bottom else None


def theta(case, part=None):
    """The free-surface angle of the steady windows' mean solids fraction, both
    sides averaged per window (surface_theta; for runs without inserts the
    engine's own numbers, to rounding: tests/study_report_check.py)."""
    def both(w):
        sides = [v for v in surface_theta(case, w, part) if math.isfinite(v)]
        return float(np.mean(sides)) if sides else math.nan
    return case.per_window(both)
