"""Solids fractions over the room the inserts leave: the bulk and the whole bed."""
import math

import numpy as np

from .m_bed import bed_top, engine_bed_is_open_room, fields_bed_top
from .m_inserts import open_area, outside_inserts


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
