"""The inserts over the bins: which bins they leave open, the share of a bin
they cover, the open area."""
import math

import numpy as np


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
