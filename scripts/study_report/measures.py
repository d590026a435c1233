"""Every per-case number of the study's table, from a case's fields,
observables, exit-region fit, free surface and escapes: measure() gathers
them from the modules of each concern (m_bed, m_flow, m_escapes,
m_inserts, m_fractions, m_exit, m_surface), which this module re-exports."""
import math

import numpy as np

from .cases import *  # noqa: F401,F403  (Value, over_windows, Case, ...)
from .m_bed import *  # noqa: F401,F403
from .m_flow import *  # noqa: F401,F403
from .m_escapes import *  # noqa: F401,F403
from .m_inserts import *  # noqa: F401,F403
from .m_fractions import *  # noqa: F401,F403
from .m_exit import *  # noqa: F401,F403
from .m_surface import *  # noqa: F401,F403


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
