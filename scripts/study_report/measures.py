"""Every per-case number of the study's table, from a case's fields,
observables, exit-region fit, free surface and escapes."""
import math
import warnings

import numpy as np

from .cases import *  # noqa: F401,F403  (Value, over_windows, Case, ...)
from .cases import Value, note

def column_fraction_large(case, w, cols, y_lo, y_hi):
    """n_l of all the grains in the bins of columns `cols` between y_lo and y_hi
    (mean counts of window w summed, so a bin weighs as many grains as it holds)."""
    rows = case.rows(y_lo, y_hi)
    large = case.field("count_large", w)[np.ix_(rows, cols)]
    small = case.field("count_small", w)[np.ix_(rows, cols)]
    total = np.nansum(large) + np.nansum(small)
    return float(np.nansum(large) / total) if total > 0 else math.nan


def engine_bed_is_open_room(case):
    """Whether the engine's bed_height and bulk_solids_fraction are over the
    room the inserts leave: always without inserts; with them, from engines
    that say so (attribute open_room). Earlier engines divided by the whole
    slab, so where two inserts block most of the width at their axis the
    slab fraction halves there and bed_height stops at their lower half."""
    s = case.observable("bed_height")
    return not case.inserts or (s is not None and s[2].get("open_room", 0) == 1)


def open_rows_fraction(case, w):
    """Per bin row, the window's mean solids fraction over the bins outside the
    inserts (NaN for a row wholly inside them)."""
    phi = case.field("solids_fraction", w)
    keep = outside_inserts(case)
    rows = np.where(keep, phi, np.nan)
    with np.errstate(invalid="ignore"):
        return np.nanmean(rows, axis=1) if keep.any() else np.full(phi.shape[0], math.nan)


def fields_bed_top(case, w):
    """bed_height's rule on the binned fields of window w, over the room the
    inserts leave: the first row centre from below where the open rows'
    solids fraction falls below half the median of the filled rows (> 0.05),
    interpolated between the row centres."""
    phi = open_rows_fraction(case, w)
    yc = case.run.yc
    filled = phi[np.isfinite(phi) & (phi > 0.05)]
    if not filled.size:
        return math.nan
    half = 0.5 * float(np.median(filled))
    last = None
    for j in range(len(yc)):
        if not np.isfinite(phi[j]):
            continue
        if last is not None and phi[j] < half <= phi[last]:
            return float(yc[last] + (yc[j] - yc[last]) * (phi[last] - half) / (phi[last] - phi[j]))
        last = j
    return float(yc[-1])


def bed_top(case):
    if engine_bed_is_open_room(case):
        v = case.observable_per_window("bed_height")
    else:
        v = case.per_window(lambda w: fields_bed_top(case, w))
    return v.value if v.finite() else case.height


def bulk_rows(case):
    """The bed away from the plate's zones and the surface: y from 2 slot
    widths (the exit's converging flow and the stagnant corners) up to 5 d_p
    below the bed's surface."""
    return 2.0 * case.slot, bed_top(case) - 5.0


def profile_nl(case, w):
    """n_l per bin column over the bulk rows."""
    y0, y1 = bulk_rows(case)
    return np.array([column_fraction_large(case, w, np.arange(len(case.run.xc)) == i, y0, y1)
                     for i in range(len(case.run.xc))])


def segregation_intensity(case, w):
    """Danckwerts' intensity of segregation over the bulk rows' bins of window
    w: the grain-weighted standard deviation of the bins' n_l about the bulk's
    n_l, over sqrt(n_l (1 - n_l)) (0 mixed, 1 each bin of one species).
    Bins without grains (inside the inserts) do not count."""
    y0, y1 = bulk_rows(case)
    rows = case.rows(y0, y1)
    return intensity_of_segregation(case.field("count_large", w)[rows, :],
                                    case.field("count_small", w)[rows, :])


def intensity_of_segregation(large, small, less_sampling=False):
    """Danckwerts' intensity of bins holding `large` and `small` grains
    (arrays of one shape; bins without grains left out).

    A random mixture is not 0: a bin of N grains drawn at random has
    n_l (1 - n_l) / N of variance about the mean, so the grain-weighted
    intensity of one frame's counts has a floor of 1 / sqrt(mean N per bin)
    (0.14 for a 2 x 2 d_p bin at B = 5, half that at B = 20, where a bin holds
    four times the grains). With less_sampling that floor is taken out in
    quadrature: sqrt(max(I^2 - bins / grains, 0)), comparable across depths."""
    n = large + small
    keep = np.isfinite(n) & (n > 0)
    if not keep.any():
        return math.nan
    n_l, weight = large[keep] / n[keep], n[keep]
    mean = float(np.sum(large[keep]) / np.sum(weight))
    if not 0 < mean < 1:
        return math.nan
    value = float(math.sqrt(np.sum(weight * (n_l - mean) ** 2) / np.sum(weight)) /
                  math.sqrt(mean * (1 - mean)))
    if less_sampling:
        value = math.sqrt(max(value * value - float(keep.sum() / np.sum(weight)), 0.0))
    return value


def zones(case):
    """Column masks: the wall layers (centres within 4 d_p of a wall), the
    central zone (over the slot, |x - W| < d_E / 2) and the bands between."""
    wall = case.columns(0, 4) | case.columns(case.width - 4, case.width + 1)
    centre = case.columns(case.W - case.slot / 2, case.W + case.slot / 2)
    band = ~(wall | centre)
    return wall, band, centre


def speed_mean(case, w, cols, y0, y1):
    s = np.hypot(case.field("ux", w), case.field("uy", w))[np.ix_(case.rows(y0, y1), cols)]
    return float(np.nanmean(s)) if np.any(np.isfinite(s)) else math.nan


def stagnant_layer(case, w):
    """n_l in the layer just above the stagnant zones: in each column beside
    the slot (between the wall layer and the slot), the stagnant zone is the
    bins from the plate up whose mean speed is below 5% of the exit's; the
    layer is the two bins above its top. NaN when no column has such a zone."""
    ux, uy = case.field("ux", w), case.field("uy", w)
    s = np.hypot(ux, uy)
    exit_cols = case.columns(case.W - case.slot / 2, case.W + case.slot / 2)
    exit_speed = np.nanmean(s[np.ix_(case.rows(0, case.slot), exit_cols)])
    threshold = 0.05 * exit_speed
    large, small = case.field("count_large", w), case.field("count_small", w)
    nl_sum = ns_sum = 0.0
    found = 0
    wall, _, _ = zones(case)
    for i in range(len(case.run.xc)):
        x = case.run.xc[i] - case.x0
        if wall[i] or abs(x - case.W) < case.slot / 2:
            continue
        j = 0
        while j < len(case.run.yc) and math.isfinite(s[j, i]) and s[j, i] < threshold:
            j += 1
        if j == 0 or j + 2 > len(case.run.yc):
            continue
        found += 1
        nl_sum += np.nansum(large[j:j + 2, i])
        ns_sum += np.nansum(small[j:j + 2, i])
    return nl_sum / (nl_sum + ns_sum) if found and nl_sum + ns_sum > 0 else math.nan


SPEED_BANDS = (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, math.inf)  # fractions of the exit's speed


def nl_by_speed(case, w, y_top=20.0):
    """n_l of the grains in the bins beside the slot (outside the wall layers
    and the slot's columns) below y_top, per band of the bins' mean speed
    over the exit's (SPEED_BANDS): the composition from the stagnant corners
    up into the flow, with no threshold for where the stagnant zone ends."""
    s = np.hypot(case.field("ux", w), case.field("uy", w))
    exit_cols = case.columns(case.W - case.slot / 2, case.W + case.slot / 2)
    exit_speed = np.nanmean(s[np.ix_(case.rows(0, case.slot), exit_cols)])
    large, small = case.field("count_large", w), case.field("count_small", w)
    wall, _, _ = zones(case)
    beside = ~wall & (np.abs(case.run.xc - case.x0 - case.W) >= case.slot / 2)
    region = case.rows(0, y_top)[:, None] & beside[None, :]
    out = []
    for lo, hi in zip(SPEED_BANDS, SPEED_BANDS[1:]):
        m = region & (s >= lo * exit_speed) & (s < hi * exit_speed)
        n_l, n_s = np.nansum(large[m]), np.nansum(small[m])
        out.append(float(n_l / (n_l + n_s)) if n_l + n_s > 0 else math.nan)
    return out


def plug_spread(case, w):
    """(max - min) / |mean| of u_y over the central zone's columns at mid-bed."""
    y0, y1 = bulk_rows(case)
    _, _, centre = zones(case)
    uy = case.field("uy", w)[np.ix_(case.rows(y0, y1), centre)]
    col = np.nanmean(uy, axis=0)
    if not np.any(np.isfinite(col)) or np.nanmean(col) == 0:
        return math.nan
    return float((np.nanmax(col) - np.nanmin(col)) / abs(np.nanmean(col)))


def shear_ratio(case, w):
    """Mean shear rate of the mean flow in the central zone over that in the
    wall layers, bulk rows."""
    y0, y1 = bulk_rows(case)
    wall, _, centre = zones(case)
    g = case.field("shear_rate_of_mean", w)
    rows = case.rows(y0, y1)
    c, wl = np.nanmean(g[np.ix_(rows, centre)]), np.nanmean(g[np.ix_(rows, wall)])
    return float(c / wl) if wl > 0 else math.nan


def discharge_rate(case, w):
    s = case.observable("discharged_mass")
    if s is None:
        return math.nan
    t, m, _ = s
    t0, t1 = case.spans[w]
    inside = (t >= t0) & (t <= t1)
    if inside.sum() < 2:
        return math.nan
    tt, mm = t[inside], m[inside]
    return float((mm[-1] - mm[0]) / (tt[-1] - tt[0]))


def slot_flow(case, w):
    """The mean solids fraction and u_y of window w in the bin row on the
    slot (y 0 to one bin, the slot's columns): the discharge is about
    phi |u_y| d_E B there, so a changed rate shows which of the two moved."""
    cols = case.columns(case.W - case.slot / 2, case.W + case.slot / 2)
    row = case.rows(0, case.run.yc[0] + 1e-9)
    phi = case.field("solids_fraction", w)[np.ix_(row, cols)]
    uy = case.field("uy", w)[np.ix_(row, cols)]
    return float(np.nanmean(phi)), float(np.nanmean(uy))


def heap_above(case, x, w=None):
    """Above an insert at x: window w's mean |u_x| and |u_y| in the two bins
    just above its top, over |u_y| 10-16 d_p higher in the same column (the
    flow arriving). A heap: both small (the material at rest on the insert).
    Default: the last steady window."""
    if w is None:
        w = case.steady[-1]
    i = case.run.column(case.x0 + x)
    top = case.L + case.inserts[0][2] / 2.0
    near = case.rows(top, top + 4.0)
    far = case.rows(top + 10.0, top + 16.0)
    ux, uy = case.field("ux", w)[:, i], case.field("uy", w)[:, i]
    ref = np.nanmean(np.abs(uy[far])) if np.any(far) else math.nan
    if not (ref > 0) or not np.any(near):
        return math.nan, math.nan
    return float(np.nanmean(np.abs(ux[near])) / ref), float(np.nanmean(np.abs(uy[near])) / ref)


def stagnant_cap(case, x):
    """The height [d_p] of the material at rest on an insert at x: from its
    top, the run of bins up the column through its axis whose steady mean
    speed (u_x^2 + u_y^2)^1/2 is below 0.1 u_b, u_b = Q / (phi 2W B) the
    bed's mean descent speed (Q the discharge rate in rho_p d_p^3 per time,
    phi the bulk solids fraction); 0 when the first bin moves. Bins of the
    last steady window; resolution one bin. Also u_b."""
    w = case.steady[-1]
    q, phi = discharge_rate(case, w), bulk_open_fraction(case, w)
    if not (q > 0 and phi > 0 and case.depth > 0):
        return math.nan, math.nan
    u_b = q / (phi * case.width * case.depth)
    i = case.run.column(case.x0 + x)
    top = case.L + case.inserts[0][2] / 2.0
    speed = np.hypot(case.field("ux", w)[:, i], case.field("uy", w)[:, i])
    height = 0.0
    for j in np.nonzero(case.run.yc > top)[0]:
        if not speed[j] < 0.1 * u_b:
            break
        height = case.run.y_edges[j + 1] - top
    return float(height), float(u_b)


def escapes_of(case):
    """The case's escapes (granflow.Result.escapes), or None when it has none."""
    e = case.run.escapes
    return None if e is None or len(e) == 0 else e


def escape_shares(case, t_from=3.0):
    """Per species: outward |u_x| shares from /escapes after t_from: faster
    than sqrt(g d / 2), and (large) between the stair model's rolling regimes'
    boundary 0.16 and 0.71 (edge-rolling regime 2). Left edge (as the paper's
    figure) and both edges."""
    e = escapes_of(case)
    if e is None:
        return None
    t, vx, species, edge = (e[k].values for k in ("time", "vx", "species", "edge"))
    diam, crit, names = (e.attrs[k] for k in ("species_diameters", "critical_speeds", "species_names"))
    keep = (t >= t_from) & np.isfinite(vx)
    outward = np.where(edge == 0, -vx, vx)
    out = {}
    for k, name in enumerate(names):
        for which, rows in (("left", keep & (species == k) & (edge == 0)),
                            ("both", keep & (species == k))):
            v = outward[rows]
            n = int(v.size)
            entry = {"n": n, "critical": float(crit[k]), "diameter": float(diam[k])}
            if n:
                p = float(np.mean(v > crit[k]))
                entry["faster"] = Value(p, 1.96 * math.sqrt(max(p * (1 - p), 1.0 / n) / n), n)
                r2 = float(np.mean((v > 0.16) & (v < crit[k])))
                entry["regime2"] = Value(r2, 1.96 * math.sqrt(max(r2 * (1 - r2), 1.0 / n) / n), n)
            out[(name, which)] = entry
    return out


ESCAPE_BANDS = ((-math.inf, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, math.inf))


def escape_bands(case, t_from=3.0):
    """Per species and band of the escape's height above the surface line at
    the edge (y - surface): the count, the median outward |u_x| and the
    fraction faster than sqrt(g d / 2), both edges, after t_from. Grains that
    cross the stream's edge just above the bed are mostly thrown out where the
    stream lands; those crossing higher up leave the falling stream itself."""
    e = escapes_of(case)
    if e is None:
        return None
    t, vx, y, surface, species, edge = (e[k].values for k in ("time", "vx", "y", "surface",
                                                               "species", "edge"))
    crit, names = e.attrs["critical_speeds"], e.attrs["species_names"]
    outward = np.where(edge == 0, -vx, vx)
    height = y - surface
    out = []
    for k, name in enumerate(names):
        for lo, hi in ESCAPE_BANDS:
            rows = (t >= t_from) & (species == k) & (height >= lo) & (height < hi) & np.isfinite(vx)
            v = outward[rows]
            p = float(np.mean(v > crit[k])) if v.size else math.nan
            half = 1.96 * math.sqrt(max(p * (1 - p), 1.0 / v.size) / v.size) if v.size else math.nan
            out.append({"species": name, "critical": float(crit[k]), "band": (lo, hi), "n": int(v.size),
                        "median": float(np.median(v)) if v.size else math.nan,
                        "faster": Value(p, half, int(v.size))})
    return out


def bulk_open_fraction(case, w):
    """The bulk solids fraction (grain volume in the slab from 5 d_p above the
    plate to 5 d_p below the surface) over the part of the slab open to
    grains: the engine's bulk_solids_fraction where it is over that room
    (engine_bed_is_open_room); otherwise, with inserts, the window's mean
    solids-fraction field over the open bins of the slab, its top from
    fields_bed_top."""
    phi, height = case.observable("bulk_solids_fraction"), case.observable("bed_height")
    if phi is None or height is None:
        return math.nan
    if not engine_bed_is_open_room(case):
        rows = case.rows(5.0, fields_bed_top(case, w) - 5.0)
        field = case.field("solids_fraction", w)[rows, :][outside_inserts(case)[rows, :]]
        return float(np.nanmean(field)) if field.size else math.nan
    t, v, _ = phi
    _, h, _ = height
    t0, t1 = case.spans[w]
    inside = (t >= t0) & (t <= t1) & np.isfinite(v)
    return float(np.mean(v[inside])) if inside.any() else math.nan


def outside_inserts(case):
    """The bins whose centres lie outside every insert's disk."""
    xc = (case.run.xc - case.x0)[None, :]
    yc = case.run.yc[:, None]
    keep = np.ones((len(case.run.yc), len(case.run.xc)), dtype=bool)
    for x, y, d in case.inserts:
        keep &= (xc - x) ** 2 + (yc - y) ** 2 >= (0.5 * d) ** 2
    return keep


def disk_area_in_rect(cx, cy, r, x0, x1, y0, y1):
    """The area of the disk (centre cx, cy, radius r) inside the rectangle
    [x0, x1] x [y0, y1], exact: the engine's disk_area_in_rect
    (engine/src/measure/free_surface.cpp), the chord clipped to [y0, y1]
    integrated in closed form between the points where its ends meet y0 or y1."""
    if not (r > 0 and x1 > x0 and y1 > y0):
        return 0.0
    u0, u1 = max(x0 - cx, -r), min(x1 - cx, r)
    if not u1 > u0:
        return 0.0
    b0, b1 = y0 - cy, y1 - cy

    def h(u):
        return math.sqrt(max(r * r - u * u, 0.0))

    def H(u):  # the integral of h from 0 to u
        return 0.5 * (u * h(u) + r * r * math.asin(min(max(u / r, -1.0), 1.0)))
    cuts = [u0, u1]
    for b in (b0, b1):
        if abs(b) < r:
            cuts += [u for u in (-h(b), h(b)) if u0 < u < u1]
    cuts.sort()
    area = 0.0
    for p, q in zip(cuts, cuts[1:]):
        hm = h(0.5 * (p + q))
        if q > p and min(hm, b1) > max(-hm, b0):
            arc = H(q) - H(p)
            area += (b1 * (q - p) if b1 < hm else arc) - (b0 * (q - p) if b0 > -hm else -arc)
    return area


def covered_fraction(case):
    """Per bin (rows y, columns x), the fraction of its area the inserts'
    disks cover, exact, at most 1."""
    if getattr(case, "_covered", None) is None:
        xe, ye = case.run.x_edges - case.x0, case.run.y_edges
        c = np.zeros((len(ye) - 1, len(xe) - 1))
        for x, y, d in case.inserts:
            for j in range(len(ye) - 1):
                for i in range(len(xe) - 1):
                    c[j, i] += disk_area_in_rect(x, y, 0.5 * d, xe[i], xe[i + 1], ye[j], ye[j + 1])
        case._covered = np.minimum(c / np.outer(np.diff(ye), np.diff(xe)), 1.0)
    return case._covered


def open_area(case):
    """Per bin, the fraction of its area outside every insert's disk."""
    return 1.0 - covered_fraction(case)


def whole_bed_fraction(case, w):
    """Grain volume over the volume of the region the material occupies (the
    paper's definition): the window's mean solids fraction summed over the
    bins whose centres lie below the bed's surface (bed_height), over the
    part of those bins the inserts leave open, so that bins cut by an
    insert's edge count by their open room; stagnant zones, the wake below
    an insert and the surface layer included."""
    rows = case.rows(0, bed_top(case))
    phi = case.field("solids_fraction", w)[rows, :]
    room = open_area(case)[rows, :]
    keep = np.isfinite(phi) & (room > 0)
    return float(phi[keep].sum() / room[keep].sum()) if keep.any() else math.nan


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


def measure(case):
    """Every per-case number of the table."""
    wall, band, centre = zones(case)
    y0, y1 = bulk_rows(case)
    m = {}
    m["solids_fraction"] = case.per_window(lambda w: bulk_open_fraction(case, w))
    m["solids_fraction_bed"] = case.per_window(lambda w: whole_bed_fraction(case, w))
    m["discharge_rate"] = case.per_window(lambda w: discharge_rate(case, w))
    m["slot_phi"], m["slot_uy"] = case.per_window_each(lambda w: slot_flow(case, w))
    m["nl_wall"] = case.per_window(lambda w: column_fraction_large(case, w, wall, y0, y1))
    m["nl_band"] = case.per_window(lambda w: column_fraction_large(case, w, band, y0, y1))
    m["nl_centre"] = case.per_window(lambda w: column_fraction_large(case, w, centre, y0, y1))

    def band_peak(w):
        p = profile_nl(case, w)
        return float(np.nanmax(np.where(band, p, np.nan))) if np.any(np.isfinite(p[band])) else math.nan

    def band_peak_x(w):
        p = np.where(band & (case.run.xc - case.x0 < case.W), profile_nl(case, w), np.nan)
        return float(case.run.xc[int(np.nanargmax(p))] - case.x0) if np.any(np.isfinite(p)) else math.nan
    m["segregation_intensity"] = case.per_window(lambda w: segregation_intensity(case, w))

    def band_contrast(w):
        return band_peak(w) - max(column_fraction_large(case, w, wall, y0, y1),
                                  column_fraction_large(case, w, centre, y0, y1))
    m["nl_band_peak"] = case.per_window(band_peak)
    m["band_contrast"] = case.per_window(band_contrast)
    m["band_peak_x"] = case.per_window(band_peak_x)
    m["speed_wall"] = case.per_window(lambda w: speed_mean(case, w, wall, y0, y1))
    m["speed_centre"] = case.per_window(lambda w: speed_mean(case, w, centre, y0, y1))
    m["nl_above_stagnant"] = case.per_window(lambda w: stagnant_layer(case, w))
    m["nl_by_speed"] = case.per_window_each(lambda w: nl_by_speed(case, w))
    m["plug_spread"] = case.per_window(lambda w: plug_spread(case, w))
    m["shear_centre_over_wall"] = case.per_window(lambda w: shear_ratio(case, w))
    m["theta"] = theta(case)
    m["theta_outer"] = theta(case, "outer")
    m["theta_inner"] = theta(case, "inner")
    m["fit"], m["exit_last"] = exit_plateau(case)
    m["stream_fit"], m["exit_stream_last"] = exit_stream(case)
    m["exit_regions"] = exit_regions(case)
    m["escapes"] = escape_shares(case)
    m["escape_bands"] = escape_bands(case)
    if case.inserts:
        # Per steady window, as Values: (|u_x|, |u_y|) over the inflow.
        m["heap"] = [case.per_window_each(lambda w, x=x: heap_above(case, x, w))
                     for x, _, _ in case.inserts]
        m["stagnant_cap"] = [stagnant_cap(case, x) for x, _, _ in case.inserts]
    return m


# ---------------------------------------------------------------------------
# The table
