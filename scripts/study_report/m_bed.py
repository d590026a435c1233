"""The bed as rows and columns of bins: its top, the bulk rows, n_l per column
and zone, the intensity of segregation."""
import math

import numpy as np

from .m_inserts import outside_inserts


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
