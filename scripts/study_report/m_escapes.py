"""The grains escaping the feed stream: their shares faster than the critical
speed, and by speed band."""
import math

import numpy as np

from .cases import Value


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
