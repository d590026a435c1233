"""The flow: speeds per zone, the stagnant layer, n_l by speed, the plug, the
shear, the discharge and the stream through the slot, the heaps above the
inserts."""
import math

import numpy as np

from .m_bed import bulk_rows, zones
from .m_fractions import bulk_open_fraction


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
