#!/usr/bin/python3
"""The report of a study: the paper's figures across its cases and the table
of the paper's statements against what granflow measured.

  /usr/bin/python3 scripts/study.py DIR [-o OUTDIR] [--steady-from T]
                                        [--update-doc docs/study.md]

DIR is what `granflow study fetch NAME -o DIR` wrote: study.json and one
summary (or result) file per job. Nothing is run: every number comes from the
files. Writes into OUTDIR (default DIR):

  figures/nl_maps.png             n_l (of counts) per case at each averaging window
  figures/streamlines.png         streamlines of the steady mean flow over log10 S
  figures/velocity_profiles.png   u_y along y at x = W (no insert, one insert), at x = W
                                  and W/2 (two inserts), u_x at W/2 (two inserts)
  figures/shear_temperature.png   log10 shear rate, log10 T, T_y - T_x per case
  figures/temperature_midplane.png  T, T_x, T_y along y at x = W per case
  figures/exit_difference.png     (n_l - n_s)(t) in the exit region, window means with
                                  95% limits and the fit b (1 - e^{-at}): one panel
                                  for one insert, one for two, no insert on both
  figures/escape_velocity_cdf.png outward u_x of grains escaping the feed stream,
                                  per species, sqrt(g d / 2) marked
  figures/free_surface_angle.png  theta of the window means per case
  figures/discharge.png           discharged mass against time per case
  table.md                        the paper's statements against the measurement
  metrics.json                    every number of the table, per case

"Steady" is every averaging window that starts at or after --steady-from
(default: 2 windows in, 250 for the paper's windows of 125). An uncertainty
is the 95% half-width over the steady windows (Student t over the window
values, each window one sample), or the fit's own 95% limits where a fit is
the number. A statement that the data cannot test says so ("not measurable")
with the reason, never a guess.

--update-doc FILE replaces the text between the lines `<!-- study table begin -->`
and `<!-- study table end -->` of FILE with table.md.
"""
import argparse
import json
import math
import os
import sys
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import figures as fig_lib  # noqa: E402  (scripts/figures.py: the per-run reading and panels)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

try:
    from scipy.stats import t as student_t
except ImportError:
    student_t = None

PAPER_ORDER = ["no-insert", "one-insert-L45", "one-insert-L30", "one-insert-L15",
               "two-inserts-L45", "two-inserts-L30", "two-inserts-L15"]


def note(message):
    print(f"study: note: {message}", file=sys.stderr)


# ---------------------------------------------------------------------------
# Numbers with their 95% limits

class Value:
    """A measured number, its 95% half-width (NaN when unknown) and how many
    independent samples it rests on."""

    def __init__(self, value, half=math.nan, n=1):
        self.value, self.half, self.n = float(value), float(half), int(n)

    def finite(self):
        return math.isfinite(self.value)

    def text(self, digits=3):
        if not self.finite():
            return "n/a"
        v = f"{self.value:.{digits}g}"
        return v if not math.isfinite(self.half) else f"{v} ± {self.half:.2g}"

    def json(self):
        return {"value": self.value if self.finite() else None,
                "half_width_95": self.half if math.isfinite(self.half) else None, "n": self.n}


def t_quantile(n):
    if n < 2:
        return math.nan
    return student_t.ppf(0.975, n - 1) if student_t is not None else 1.96


def over_windows(values):
    """Mean and 95% half-width of per-window values (NaNs dropped)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return Value(math.nan, math.nan, 0)
    if v.size == 1:
        return Value(v[0], math.nan, 1)
    return Value(v.mean(), t_quantile(v.size) * v.std(ddof=1) / math.sqrt(v.size), v.size)


def difference(a, b):
    """a - b of two independent Values, half-widths added in quadrature."""
    return Value(a.value - b.value, math.hypot(a.half, b.half), min(a.n, b.n))


def ratio(a, b):
    """a / b with first-order error propagation."""
    if not (a.finite() and b.finite()) or b.value == 0:
        return Value(math.nan)
    r = a.value / b.value
    rel = math.hypot(a.half / a.value if a.value else math.nan, b.half / b.value)
    return Value(r, abs(r) * rel, min(a.n, b.n))


# ---------------------------------------------------------------------------
# The study's cases

class Case:
    """One job of the study: its summary file read through figures.Run, its
    scene, and the channel's geometry."""

    def __init__(self, key, seed, path, steady_from):
        self.key, self.seed, self.path = key, seed, path
        self.run = fig_lib.Run(path)
        self.run.stem = key  # load_cases adds the seed where a key has several
        self.scene = json.loads(self.run.file["parameters/scene"][()])
        ch = self.scene.get("channel", {})
        self.width = float(ch.get("width", 2 * self.run.half_width))
        self.height = float(ch.get("height", self.run.y_edges[-1]))
        self.slot = float(ch.get("slot_width", 0.0))
        self.depth = float(ch.get("depth", 0.0))
        self.inserts = [(float(i.get("x", 0)), float(i.get("height", 0)), float(i.get("diameter", 0)))
                        for i in ch.get("inserts", [])]
        self.n_inserts = len(self.inserts)
        self.L = self.inserts[0][1] if self.inserts else math.nan
        self.W = 0.5 * self.width
        self.x0 = self.run.x_edges[0]
        spans = [self.run.window_span(w) for w in range(self.run.windows())]
        self.spans = spans
        if steady_from is None:
            steady_from = spans[2][0] if len(spans) > 2 else (spans[-1][0] if spans else 0.0)
        self.steady = [w for w, (t0, _) in enumerate(spans) if t0 >= steady_from - 1e-9]
        if not self.steady and spans:
            self.steady = [len(spans) - 1]
        self.duration = float(self.scene.get("run", {}).get("duration", math.nan))

    def label(self):
        return self.run.stem

    def field(self, name, w):
        return self.run.mean(name, w)

    def columns(self, lo, hi):
        """Bin columns whose centres lie in [lo, hi) (x measured from the left wall)."""
        xc = self.run.xc - self.x0
        return (xc >= lo) & (xc < hi)

    def rows(self, lo, hi):
        yc = self.run.yc
        return (yc >= lo) & (yc < hi)

    def observable(self, name):
        return self.run.observable(name)

    def per_window(self, fn):
        """fn(w) over the steady windows, as a Value."""
        return over_windows([fn(w) for w in self.steady])

    def observable_per_window(self, name, reduce=np.nanmean):
        s = self.observable(name)
        if s is None:
            return Value(math.nan, math.nan, 0)
        t, v, _ = s

        def one(w):
            t0, t1 = self.spans[w]
            inside = (t >= t0) & (t <= t1) & np.isfinite(v)
            return float(reduce(v[inside])) if inside.any() else math.nan
        return self.per_window(one)


def load_cases(study_dir, steady_from):
    manifest_path = os.path.join(study_dir, "study.json")
    with open(manifest_path) as f:
        manifest = json.load(f)
    cases = []
    for job in manifest.get("jobs", []):
        entry = job.get("summary") or job.get("result")
        if job.get("state") != "SUCCEEDED" or not entry:
            note(f"{job.get('key')} seed {job.get('seed')}: {job.get('state')}, no file: left out")
            continue
        path = os.path.join(study_dir, entry["name"])
        if not os.path.exists(path):
            note(f"{path} is listed in study.json but missing: left out")
            continue
        cases.append(Case(job["key"], int(job.get("seed", 1)), path, steady_from))
    for c in cases:
        if sum(1 for x in cases if x.key == c.key) > 1:
            c.run.stem = f"{c.key} seed {c.seed}"
    order = {k: i for i, k in enumerate(PAPER_ORDER)}
    cases.sort(key=lambda c: (c.n_inserts, -c.L if math.isfinite(c.L) else 0,
                              order.get(c.key, 99), c.key, c.seed))
    return manifest, cases


# ---------------------------------------------------------------------------
# Per-case measurements

def column_fraction_large(case, w, cols, y_lo, y_hi):
    """n_l of all the grains in the bins of columns `cols` between y_lo and y_hi
    (mean counts of window w summed, so a bin weighs as many grains as it holds)."""
    rows = case.rows(y_lo, y_hi)
    large = case.field("count_large", w)[np.ix_(rows, cols)]
    small = case.field("count_small", w)[np.ix_(rows, cols)]
    total = np.nansum(large) + np.nansum(small)
    return float(np.nansum(large) / total) if total > 0 else math.nan


def bed_top(case):
    v = case.observable_per_window("bed_height")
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


def heap_above(case, x):
    """Above an insert at x: the steady mean |u_x| and |u_y| in the two bins
    just above its top, over |u_y| 10-16 d_p higher in the same column (the
    flow arriving). A heap: both small (the material at rest on the insert).
    Values of the last steady window."""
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


def escape_shares(case, t_from=3.0):
    """Per species: outward |u_x| shares from /escapes after t_from: faster
    than sqrt(g d / 2), and (large) between the stair model's rolling regimes'
    boundary 0.16 and 0.71 (edge-rolling regime 2). Left edge (as the paper's
    figure) and both edges."""
    f = case.run.file
    if "escapes" not in f or f["escapes/vx"].shape[0] == 0:
        return None
    g = f["escapes"]
    t, vx, species, edge = g["time"][()], g["vx"][()], g["species"][()], g["edge"][()]
    diam, crit = g.attrs["species_diameters"], g.attrs["critical_speeds"]
    names = [n.decode() if isinstance(n, bytes) else str(n) for n in g.attrs["species_names"]]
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
    f = case.run.file
    if "escapes" not in f or f["escapes/vx"].shape[0] == 0:
        return None
    g = f["escapes"]
    t, vx, y, surface = g["time"][()], g["vx"][()], g["y"][()], g["surface"][()]
    species, edge = g["species"][()], g["edge"][()]
    crit = g.attrs["critical_speeds"]
    names = [n.decode() if isinstance(n, bytes) else str(n) for n in g.attrs["species_names"]]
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


def disk_area_in_slab(radius, yc, y0, y1):
    """The area of the disk of `radius` about height yc between y0 and y1."""
    def F(u):
        u = min(max(u, -radius), radius)
        return u * math.sqrt(max(radius * radius - u * u, 0.0)) + radius * radius * math.asin(u / radius)
    if y1 <= y0:
        return 0.0
    return max(F(y1 - yc) - F(y0 - yc), 0.0)


def bulk_open_fraction(case, w):
    """The engine's bulk_solids_fraction (grain volume in the slab from 5 d_p
    above the plate to 5 d_p below the surface, over the slab's volume) over
    the part of the slab open to grains: the inserts' cross-sections (to
    their coated outer diameter) are no room for grains, so each sample is
    scaled by slab / (slab - inserts in it), with that sample's bed height."""
    phi, height = case.observable("bulk_solids_fraction"), case.observable("bed_height")
    if phi is None or height is None:
        return math.nan
    t, v, _ = phi
    _, h, _ = height
    t0, t1 = case.spans[w]
    out = []
    for k in np.nonzero((t >= t0) & (t <= t1) & np.isfinite(v))[0]:
        y0, y1 = 5.0, float(h[k]) - 5.0
        blocked = sum(disk_area_in_slab(0.5 * d, yc, y0, y1) for _, yc, d in case.inserts)
        out.append(float(v[k]) * case.width * (y1 - y0) / (case.width * (y1 - y0) - blocked))
    return float(np.mean(out)) if out else math.nan


def outside_inserts(case):
    """The bins whose centres lie outside every insert's disk."""
    xc = (case.run.xc - case.x0)[None, :]
    yc = case.run.yc[:, None]
    keep = np.ones((len(case.run.yc), len(case.run.xc)), dtype=bool)
    for x, y, d in case.inserts:
        keep &= (xc - x) ** 2 + (yc - y) ** 2 >= (0.5 * d) ** 2
    return keep


def whole_bed_fraction(case, w):
    """Grain volume over the volume of the region the material occupies: the
    window's mean solids fraction over every bin whose centre lies below the
    bed's surface (bed_height) and outside the inserts, stagnant zones and
    the surface layer included."""
    h = bed_top(case)
    rows = case.rows(0, h)
    phi = case.field("solids_fraction", w)[rows, :][outside_inserts(case)[rows, :]]
    return float(np.nanmean(phi)) if phi.size else math.nan


def exit_plateau(case):
    """The fit b (1 - e^{-at}) stored with the file (b, a with 95% limits),
    and the steady windows' mean of (n_l - n_s) in the exit region."""
    s = case.observable("exit_difference")
    fit = {"b": Value(math.nan), "a": Value(math.nan), "converged": False}
    if s is None:
        return fit, Value(math.nan)
    t, y, attrs = s
    if attrs.get("fit_converged", 0) == 1:
        fit = {"b": Value(attrs["fit_b"], 0.5 * (attrs["fit_b_hi"] - attrs["fit_b_lo"]),
                          int(attrs.get("fit_samples", 0))),
               "a": Value(attrs["fit_a"], 0.5 * (attrs["fit_a_hi"] - attrs["fit_a_lo"]),
                          int(attrs.get("fit_samples", 0))),
               "converged": True}

    def one(w):
        t0, t1 = case.spans[w]
        inside = (t >= t0) & (t <= t1) & np.isfinite(y)
        return float(np.mean(y[inside])) if inside.any() else math.nan
    return fit, case.per_window(one)


def theta(case):
    """The free-surface angle of the steady windows' mean solids fraction, both
    sides averaged per window."""
    f = case.run.file
    base = "fields_average/solids_fraction/free_surface"
    if f"{base}/theta_left_deg" not in f:
        return Value(math.nan, math.nan, 0)
    left, right = f[f"{base}/theta_left_deg"][()], f[f"{base}/theta_right_deg"][()]
    return case.per_window(lambda w: float(np.nanmean([left[w], right[w]])))


def measure(case):
    """Every per-case number of the table."""
    wall, band, centre = zones(case)
    y0, y1 = bulk_rows(case)
    m = {}
    m["solids_fraction"] = case.per_window(lambda w: bulk_open_fraction(case, w))
    m["solids_fraction_bed"] = case.per_window(lambda w: whole_bed_fraction(case, w))
    m["discharge_rate"] = case.per_window(lambda w: discharge_rate(case, w))
    m["nl_wall"] = case.per_window(lambda w: column_fraction_large(case, w, wall, y0, y1))
    m["nl_band"] = case.per_window(lambda w: column_fraction_large(case, w, band, y0, y1))
    m["nl_centre"] = case.per_window(lambda w: column_fraction_large(case, w, centre, y0, y1))

    def band_peak(w):
        p = profile_nl(case, w)
        return float(np.nanmax(np.where(band, p, np.nan))) if np.any(np.isfinite(p[band])) else math.nan

    def band_peak_x(w):
        p = np.where(band & (case.run.xc - case.x0 < case.W), profile_nl(case, w), np.nan)
        return float(case.run.xc[int(np.nanargmax(p))] - case.x0) if np.any(np.isfinite(p)) else math.nan
    m["nl_band_peak"] = case.per_window(band_peak)
    m["band_peak_x"] = case.per_window(band_peak_x)
    m["speed_wall"] = case.per_window(lambda w: speed_mean(case, w, wall, y0, y1))
    m["speed_centre"] = case.per_window(lambda w: speed_mean(case, w, centre, y0, y1))
    m["nl_above_stagnant"] = case.per_window(lambda w: stagnant_layer(case, w))
    m["plug_spread"] = case.per_window(lambda w: plug_spread(case, w))
    m["shear_centre_over_wall"] = case.per_window(lambda w: shear_ratio(case, w))
    m["theta"] = theta(case)
    m["fit"], m["exit_steady"] = exit_plateau(case)
    m["escapes"] = escape_shares(case)
    m["escape_bands"] = escape_bands(case)
    if case.inserts:
        m["heap"] = [heap_above(case, x) for x, _, _ in case.inserts]
    return m


# ---------------------------------------------------------------------------
# The table

def verdict_within(value, target, tolerance):
    """agrees when |value - target| <= tolerance + the 95% half-width."""
    if not value.finite():
        return "not measurable"
    slack = tolerance + (value.half if math.isfinite(value.half) else 0.0)
    return "agrees" if abs(value.value - target) <= slack else "disagrees"


def verdict_sign(value, positive=True):
    """agrees when the 95% interval lies on the stated side of 0."""
    if not value.finite():
        return "not measurable"
    half = value.half if math.isfinite(value.half) else 0.0
    lo, hi = value.value - half, value.value + half
    if (positive and lo > 0) or (not positive and hi < 0):
        return "agrees"
    if (positive and hi < 0) or (not positive and lo > 0):
        return "disagrees"
    return "not resolved"


def build_table(cases, metrics):
    rows = []  # (claim, paper, measured, uncertainty text inside measured, verdict, criterion)
    by_key = {c.key: c for c in cases if c.seed == min(x.seed for x in cases if x.key == c.key)}
    base = by_key.get("no-insert")

    def row(claim, paper, measured, verdict, criterion):
        rows.append((claim, paper, measured, verdict, criterion))

    def each(name, fmt=lambda v: v.text()):
        return "; ".join(f"{c.label()}: {fmt(metrics[c][name])}" for c in cases)

    # Section 3: the flow.
    for c in cases:
        v, bed = metrics[c]["solids_fraction"], metrics[c]["solids_fraction_bed"]
        row(f"flowing solids fraction ({c.label()})", "~0.59",
            f"{v.text()} (bulk: 5 d_p above the plate to 5 d_p below the surface, over the room the inserts leave); "
            f"{bed.text()} (the whole bed up to its surface)",
            verdict_within(v, 0.59, 0.01), "bulk: |phi - 0.59| <= 0.01 + CI")
    if base is not None:
        b = metrics[base]["discharge_rate"]
        row("discharge rate, no insert [rho_p d_p^3 per (d_p/g)^1/2]",
            "not given", b.text(), "not measurable",
            "the paper gives no rate; reference for the rows below")
        for c in cases:
            if c is base:
                continue
            r = ratio(metrics[c]["discharge_rate"], b)
            change = Value(100 * (r.value - 1), 100 * r.half, r.n)
            row(f"discharge rate with {c.label()}, against no insert",
                "'the same mass flow rate' (an operating condition held fixed)",
                f"{metrics[c]['discharge_rate'].text()} ({change.text(2)}%)",
                "agrees" if r.finite() and abs(r.value - 1) <= 0.05 + (r.half if math.isfinite(r.half) else 0)
                else ("disagrees" if r.finite() else "not measurable"),
                "same rate to within 5% + CI")
    ref = base or (cases[0] if cases else None)
    if ref is not None:
        m = metrics[ref]
        d = difference(m["nl_wall"], Value(0.5, 0.0))
        row(f"small grains accumulate near the walls ({ref.label()})", "n_l < 0.5 in the wall layers",
            f"n_l wall layers (4 d_p) {m['nl_wall'].text()}", verdict_sign(d, positive=False),
            "95% interval of n_l(wall) - 0.5 below 0")
        s = ratio(m["speed_wall"], m["speed_centre"])
        row(f"... in slow layers near the walls ({ref.label()})", "slow near the walls",
            f"S(wall) / S(centre) {s.text()}",
            "agrees" if s.finite() and s.value + (s.half if math.isfinite(s.half) else 0) < 0.5
            else ("disagrees" if s.finite() else "not measurable"),
            "S(wall) / S(centre) < 0.5 with its CI")
        a = m["nl_above_stagnant"]
        row(f"... and just above the stagnant zones ({ref.label()})",
            "small grains concentrated there", f"n_l of the 2 bins above the stagnant zone {a.text()}",
            verdict_sign(difference(a, Value(0.5, 0.0)), positive=False),
            "stagnant: speed < 5% of the exit's, from the plate up; n_l - 0.5 below 0")
        peak = m["nl_band_peak"]
        off = difference(peak, Value(max(m["nl_wall"].value, m["nl_centre"].value), 0.0))
        row(f"bands of large grains offset from the walls ({ref.label()})",
            "n_l peaks between the walls and the centre",
            f"peak n_l of the band columns {peak.text()} at x = {m['band_peak_x'].text(2)} "
            f"(wall {m['nl_wall'].text()}, centre {m['nl_centre'].text()})",
            verdict_sign(off, positive=True), "band peak above both the wall and centre n_l")
        p = m["plug_spread"]
        row(f"plug-like central zone ({ref.label()})", "the centre moves as a plug",
            f"(max - min) / mean of u_y over the central columns {p.text()}; shear rate centre / "
            f"wall {m['shear_centre_over_wall'].text()}",
            "agrees" if p.finite() and p.value < 0.1 else ("disagrees" if p.finite() else "not measurable"),
            "spread of u_y across the central zone < 10%")
        esc = m["escapes"]
        if esc is None:
            row("escapes from the feed stream", "", "no escapes recorded", "not measurable", "")
        else:
            for (species, which), e in sorted(esc.items()):
                if which != "left" or "faster" not in e:
                    continue
                if e["diameter"] < 1.0:
                    row(f"small grains escaping faster than {e['critical']:.2f} ({ref.label()}, left edge)",
                        "~50%", f"{100 * e['faster'].value:.1f}% ± {100 * e['faster'].half:.1f} of {e['n']}",
                        verdict_within(e["faster"], 0.5, 0.10), "within 10 points of 50%")
                else:
                    row(f"large grains escaping faster than {e['critical']:.2f} ({ref.label()}, left edge)",
                        "negligible", f"{100 * e['faster'].value:.1f}% ± {100 * e['faster'].half:.1f} of {e['n']}",
                        "agrees" if e["faster"].value < 0.05 else "disagrees", "below 5%")
                    row(f"large grains in edge-rolling regime 2, 0.16 < u < 0.71 ({ref.label()}, left edge)",
                        "~60%", f"{100 * e['regime2'].value:.1f}% ± {100 * e['regime2'].half:.1f}",
                        verdict_within(e["regime2"], 0.6, 0.10), "within 10 points of 60%")
        bands = m.get("escape_bands") or []
        for species in sorted({e["species"] for e in bands}):
            rows_ = [e for e in bands if e["species"] == species]
            crit = rows_[0]["critical"]
            small = crit < 0.6
            target = (0.5, 0.10) if small else (0.0, 0.05)

            def band(e):
                lo, hi = e["band"]
                return f"< {hi:g}" if not math.isfinite(lo) else f">= {lo:g}" if not math.isfinite(hi) \
                    else f"{lo:g}-{hi:g}"
            text = "; ".join(f"{band(e)}: {100 * e['faster'].value:.0f}% of {e['n']} (median {e['median']:.2f})"
                             for e in rows_ if e["n"])
            top = rows_[-1]
            row(f"{species} grains faster than {crit:.2f}, by the crossing's height above the surface "
                f"[d_p] ({ref.label()}, both edges)", "~50%" if small else "negligible",
                text or "no escapes",
                verdict_within(top["faster"], *target) if top["n"] else "not measurable",
                f"the highest band (leaving the falling stream, not thrown out where it lands): "
                f"{100 * top['faster'].value:.0f}% ± {100 * top['faster'].half:.0f} within "
                f"{100 * target[1]:.0f} points of {100 * target[0]:.0f}%" if top["n"] else "")
        th = m["theta"]
        row(f"free-surface angle ({ref.label()})", "~12 deg", f"{th.text()} deg",
            verdict_within(th, 12.0, 2.0), "|theta - 12| <= 2 deg + CI")

    # Section 3.2: the inserts, through the exit region's plateau.
    def plateau(c):
        fit = metrics[c]["fit"]
        return fit["b"] if fit["converged"] else metrics[c]["exit_steady"]

    def compare(a, b, claim, paper, expect):
        """expect: '>' , '<' or '~' of plateau(a) against plateau(b)."""
        if a not in by_key or b not in by_key:
            return
        pa, pb = plateau(by_key[a]), plateau(by_key[b])
        d = difference(pa, pb)
        if expect == "~":
            v = "agrees" if d.finite() and abs(d.value) <= (d.half if math.isfinite(d.half) else 0) + 0.05 \
                else ("disagrees" if d.finite() else "not measurable")
            crit = "plateaus within 0.05 + CI"
        else:
            v = verdict_sign(d, positive=(expect == ">"))
            crit = f"95% interval of the difference {'above' if expect == '>' else 'below'} 0"
        row(claim, paper, f"b({a}) {pa.text()}, b({b}) {pb.text()}, difference {d.text()}", v, crit)

    compare("one-insert-L45", "no-insert", "one insert at L = 45: close to no insert",
            "profile for L = 45 closer to no insert", "~")
    compare("one-insert-L30", "one-insert-L45", "one insert: segregation reduced from L = 45 to 30",
            "reduced as L decreases", "<")
    compare("one-insert-L15", "one-insert-L30", "one insert: segregation reduced from L = 30 to 15",
            "reduced as L decreases", "<")
    compare("two-inserts-L15", "no-insert", "two inserts at L = 15: reverse segregation enhanced",
            "greatly enhanced against no insert", ">")
    compare("two-inserts-L15", "two-inserts-L30", "two inserts: most at L = 15 (against L = 30)",
            "most enhanced at L = 15", ">")
    compare("two-inserts-L45", "no-insert", "two inserts at L = 45: weaker bands than no insert",
            "tend to weaken the bands", "<")
    keyed = [c for c in cases if c.key in by_key and by_key[c.key] is c]
    if keyed:
        ordered = sorted(keyed, key=lambda c: -plateau(c).value if plateau(c).finite() else 0)
        row("ordering of the exit-region plateaus b, all cases",
            "two-L15 > two-L30 > no ~ one-L45 > one-L30 > one-L15 (read from sec. 3.2)",
            " > ".join(f"{c.key} {plateau(c).text(2)}" for c in ordered),
            "see rows above", "the pairwise rows above test it")
        row("fitted rates a of b (1 - e^{-at})", "not given",
            "; ".join(f"{c.key} {metrics[c]['fit']['a'].text(2)}" for c in keyed if metrics[c]["fit"]["converged"])
            or "no fit converged", "not measurable", "the paper gives no rates")

    for key, paper_heap in (("one-insert-L15", True), ("two-inserts-L15", True),
                            ("two-inserts-L30", False), ("one-insert-L30", False)):
        if key not in by_key:
            continue
        c = by_key[key]
        hx, hy = metrics[c]["heap"][0]
        heap = math.isfinite(hx) and hx < 0.2 and hy < 0.2
        row(f"heap above the insert ({key})", "heap" if paper_heap else "no heap (u_x stays finite)",
            f"|u_x| / u_in {hx:.2g}, |u_y| / u_in {hy:.2g} just above the insert at x = {c.inserts[0][0]:g}",
            ("agrees" if heap == paper_heap else "disagrees") if math.isfinite(hx) else "not measurable",
            "heap: |u_x| and |u_y| within 4 d_p above the insert both < 0.2 x |u_y| 10-16 d_p above")
    return rows


def table_markdown(rows, cases, manifest):
    head = (f"Study `{manifest.get('study', '?')}`: {len(cases)} cases "
            f"({', '.join(sorted({c.key for c in cases}))}); steady windows "
            + ", ".join(sorted({'[{:g}, {:g}]'.format(*c.spans[w]) for c in cases[:1] for w in c.steady}))
            + ". Numbers ± their 95% half-widths over the steady windows (or the fit's limits).\n\n")
    lines = ["| statement of the paper | paper | granflow | verdict | criterion |",
             "|---|---|---|---|---|"]
    for claim, paper, measured, verdict, criterion in rows:
        cells = [claim, paper, measured, f"**{verdict}**", criterion]
        lines.append("| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |")
    return head + "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# Figures

def draw_inserts(ax, case):
    for x, L, D in case.inserts:
        ax.add_patch(plt.Circle((case.x0 + x, L), D / 2, color="lightgrey", ec="black", lw=0.5))


def grid_axes(n, width=2.6, height=3.2):
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False,
                             layout="constrained")
    axes = list(axes.flat)
    for ax in axes[n:]:
        ax.set_visible(False)
    return fig, axes[:n]


def nl_maps(cases, out, written):
    windows = max(c.run.windows() for c in cases)
    fig, axes = plt.subplots(len(cases), windows, figsize=(2.2 * windows, 2.7 * len(cases)),
                             squeeze=False, layout="constrained")
    mesh = None
    for r, c in enumerate(cases):
        for w in range(windows):
            ax = axes[r][w]
            if w >= c.run.windows():
                ax.set_visible(False)
                continue
            mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, c.field("fraction_large_of_counts", w),
                                 cmap="viridis", vmin=0.2, vmax=0.8)
            draw_inserts(ax, c)
            t0, t1 = c.spans[w]
            fig_lib.channel_axes(ax, c.run, f"{c.label()}\nt in [{t0:.4g}, {t1:.4g}]")
    if mesh is not None:
        fig.colorbar(mesh, ax=axes, label="n_l of the window's counts", shrink=0.6)
    fig_lib.save(fig, out, "nl_maps.png", written)


def streamlines(cases, out, written):
    fig, axes = grid_axes(len(cases), 3.2, 3.6)
    for ax, c in zip(axes, cases):
        w = c.steady[-1]
        ux, uy = c.field("ux", w), c.field("uy", w)
        mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, fig_lib.positive_log10(np.hypot(ux, uy)),
                             cmap="magma", vmin=-3, vmax=0)
        ax.streamplot(c.run.xc, c.run.yc, np.nan_to_num(ux), np.nan_to_num(uy), color="white",
                      density=1.0, linewidth=0.6, arrowsize=0.6)
        draw_inserts(ax, c)
        fig_lib.channel_axes(ax, c.run, c.label())
    fig.colorbar(mesh, ax=list(axes), label="log10 S of the steady mean flow", shrink=0.6)
    fig_lib.save(fig, out, "streamlines.png", written)


def velocity_profiles(cases, out, written):
    panels = [("u_y at x = W: no insert, one insert", lambda c: c.n_inserts <= 1, "uy", 1.0),
              ("u_y at x = W: two inserts", lambda c: c.n_inserts == 2 or c.n_inserts == 0, "uy", 1.0),
              ("u_y at x = W/2: two inserts", lambda c: c.n_inserts == 2, "uy", 0.5),
              ("u_x at x = W/2: two inserts", lambda c: c.n_inserts == 2, "ux", 0.5)]
    fig, axes = plt.subplots(1, 4, figsize=(17, 4.2), layout="constrained")
    for ax, (title, which, name, fraction) in zip(axes, panels):
        for k, c in enumerate(cases):
            if not which(c):
                continue
            w = c.steady[-1]
            i = c.run.column(c.x0 + fraction * c.W)
            ax.plot(c.run.yc, c.field(name, w)[:, i], marker="o", ms=2.5, lw=1, color=f"C{k % 10}",
                    label=f"{c.label()} (x = {c.run.xc[i] - c.x0:g})")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("y / d_p")
        ax.axhline(0, color="grey", lw=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    axes[0].set_ylabel("steady mean velocity / (g d_p)^(1/2)")
    fig_lib.save(fig, out, "velocity_profiles.png", written)


def shared_limits(arrays, low=2, high=98):
    """Colour limits shared by the cases: percentiles of every finite value."""
    v = np.concatenate([a[np.isfinite(a)].ravel() for a in arrays] or [np.array([0.0, 1.0])])
    return (float(np.percentile(v, low)), float(np.percentile(v, high))) if v.size else (0.0, 1.0)


def shear_temperature(cases, out, written):
    """The paper's figure 6: log10 of the shear rate (of the mean flow), of T
    and of T_y - T_x (bins where T_y <= T_x left blank), each with limits
    shared by the cases."""
    rows = [("shear_rate_of_mean", "log10 shear rate", "viridis"),
            ("T", "log10 T", "inferno"),
            ("Ty_minus_Tx", "log10 (T_y - T_x), blank where <= 0", "cividis")]
    fig, axes = plt.subplots(3, len(cases), figsize=(2.6 * len(cases), 9.5), squeeze=False,
                             layout="constrained")
    for r, (name, label, cmap) in enumerate(rows):
        maps = [fig_lib.positive_log10(c.field(name, c.steady[-1])) for c in cases]
        lo, hi = shared_limits(maps)
        for k, (c, values) in enumerate(zip(cases, maps)):
            ax = axes[r][k]
            mesh = ax.pcolormesh(c.run.x_edges, c.run.y_edges, values, cmap=cmap, vmin=lo, vmax=hi)
            draw_inserts(ax, c)
            fig_lib.channel_axes(ax, c.run, c.label())
        fig.colorbar(mesh, ax=list(axes[r]), label=label, shrink=0.8)
    fig_lib.save(fig, out, "shear_temperature.png", written)


def temperature_midplane(cases, out, written):
    fig, axes = grid_axes(len(cases), 3.6, 3.0)
    for ax, c in zip(axes, cases):
        w = c.steady[-1]
        i = c.run.column(c.x0 + c.W)
        for name, colour in (("T", "black"), ("Tx", "red"), ("Ty", "blue")):
            ax.semilogy(c.run.yc, c.field(name, w)[:, i], color=colour, marker="o", ms=2, lw=1,
                        label=name)
        ax.set_title(f"{c.label()}: x = W", fontsize=8)
        ax.set_xlabel("y / d_p")
        ax.legend(fontsize=6)
    fig_lib.save(fig, out, "temperature_midplane.png", written)


def exit_difference(cases, metrics, out, written):
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), sharey=True, layout="constrained")
    for ax, n, title in ((axes[0], 1, "one insert"), (axes[1], 2, "two inserts")):
        for k, c in enumerate([c for c in cases if c.n_inserts in (0, n)]):
            s = c.observable("exit_difference")
            if s is None:
                continue
            t, y, attrs = s
            colour = f"C{k % 10}"
            ax.plot(t, y, color=colour, alpha=0.25, lw=0.7)
            wm = fig_lib.window_means(c.run, t, y)
            ax.errorbar(wm[:, 0], wm[:, 1], yerr=np.nan_to_num(wm[:, 2]), fmt="o", color=colour,
                        capsize=3, label=f"{c.label()}: window means, 95%")
            fit = metrics[c]["fit"]
            if fit["converged"]:
                tt = np.linspace(0, t.max(), 200)
                b, a = fit["b"].value, fit["a"].value
                ax.plot(tt, b * (1 - np.exp(-a * tt)), color=colour,
                        label=f"fit b = {fit['b'].text(2)}, a = {fit['a'].text(2)}")
        ax.set_title(f"exit region: {title} (and no insert)", fontsize=9)
        ax.set_xlabel("t / (d_p / g)^(1/2)")
        ax.axhline(0, color="grey", lw=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    axes[0].set_ylabel("n_l - n_s")
    fig_lib.save(fig, out, "exit_difference.png", written)


def escape_cdf(cases, out, written):
    """Left: the outward u_x CDFs per species and case (both edges, after
    t = 3), sqrt(g d / 2) marked. Right: the first case's, split by the height
    of the crossing above the surface line (ESCAPE_BANDS)."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8), layout="constrained")
    drawn = 0
    for r, c in enumerate(cases):
        if "escapes" not in c.run.file:
            continue
        cdfs, edges = fig_lib.escape_cdfs(c.run, c.run.file["escapes"])
        for k, (species, d, u, v, faster) in enumerate(cdfs):
            axes[0].step(v, np.arange(1, v.size + 1) / v.size, where="post", color=f"C{k}",
                         ls=["-", "--", "-.", ":"][r % 4], lw=1,
                         label=f"{c.label()}: {species}, {faster:.0%} > {u:.2f} ({v.size})")
            if r == 0:
                axes[0].axvline(u, color=f"C{k}", ls=":", lw=1)
            drawn += 1
    if not drawn:
        plt.close(fig)
        note("no escapes in any case: no escape-velocity CDFs")
        return
    first = next(c for c in cases if "escapes" in c.run.file)
    g = first.run.file["escapes"]
    t, vx, y, surface = g["time"][()], g["vx"][()], g["y"][()], g["surface"][()]
    species, edge = g["species"][()], g["edge"][()]
    outward, height = np.where(edge == 0, -vx, vx), y - surface
    names = [n.decode() if isinstance(n, bytes) else str(n) for n in g.attrs["species_names"]]
    for k, name in enumerate(names):
        for b, (lo, hi) in enumerate(ESCAPE_BANDS):
            v = np.sort(outward[(t >= 3) & (species == k) & (height >= lo) & (height < hi)])
            if v.size:
                axes[1].step(v, np.arange(1, v.size + 1) / v.size, where="post", color=f"C{k}",
                             ls=["-", "--", "-.", ":"][b], lw=1,
                             label=f"{name}, {lo:g} <= y - surface < {hi:g} ({v.size})")
        axes[1].axvline(g.attrs["critical_speeds"][k], color=f"C{k}", ls=":", lw=1)
    axes[1].set_title(f"{first.label()}: by the crossing's height above the surface", fontsize=9)
    for ax in axes:
        ax.set_xlabel("outward u_x / (g d_p)^(1/2) leaving the feed stream (both edges)")
        ax.set_ylabel("CDF")
        ax.legend(fontsize=6)
    fig_lib.save(fig, out, "escape_velocity_cdf.png", written)


def free_surface(cases, out, written):
    fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
    base = "fields_average/solids_fraction"
    for k, c in enumerate(cases):
        f = c.run.file
        if f"{base}/free_surface/theta_left_deg" not in f:
            continue
        t0, t1 = f[f"{base}/t_first"][()], f[f"{base}/t_last"][()]
        for side, marker in (("left", "o"), ("right", "s")):
            ax.plot(0.5 * (t0 + t1), f[f"{base}/free_surface/theta_{side}_deg"][()], marker=marker,
                    color=f"C{k % 10}", ls="-" if side == "left" else "--", label=f"{c.label()} {side}")
    ax.axhline(12, color="grey", ls=":", label="paper: ~12 deg")
    ax.set_xlabel("window centre t")
    ax.set_ylabel("theta of the window's mean solids fraction / deg")
    ax.legend(fontsize=6, ncol=2)
    fig_lib.save(fig, out, "free_surface_angle.png", written)


def discharge(cases, out, written):
    fig, ax = plt.subplots(figsize=(6.5, 4.5), layout="constrained")
    for k, c in enumerate(cases):
        s = c.observable("discharged_mass")
        if s is not None:
            ax.plot(s[0], s[1], color=f"C{k % 10}", label=c.label())
    ax.set_xlabel("t / (d_p / g)^(1/2)")
    ax.set_ylabel("mass through the slot / rho_p d_p^3")
    ax.legend(fontsize=7)
    fig_lib.save(fig, out, "discharge.png", written)


# ---------------------------------------------------------------------------

def metrics_json(cases, metrics):
    out = []
    for c in cases:
        m = metrics[c]
        entry = {"key": c.key, "seed": c.seed, "file": os.path.basename(c.path),
                 "inserts": c.n_inserts, "L": c.L if math.isfinite(c.L) else None,
                 "depth": c.depth, "duration": c.duration,
                 "steady_windows": [list(map(float, c.spans[w])) for w in c.steady]}
        for name, v in m.items():
            if isinstance(v, Value):
                entry[name] = v.json()
        entry["fit_b"], entry["fit_a"] = m["fit"]["b"].json(), m["fit"]["a"].json()
        if m.get("escapes"):
            entry["escapes"] = {f"{s}/{w}": {k: (x.json() if isinstance(x, Value) else x)
                                             for k, x in e.items()} for (s, w), e in m["escapes"].items()}
        if "heap" in m:
            entry["heap_ux_uy_over_inflow"] = m["heap"]
        out.append(entry)
    return out


def update_doc(path, table):
    begin, end = "<!-- study table begin -->", "<!-- study table end -->"
    with open(path) as f:
        text = f.read()
    if begin not in text or end not in text:
        raise SystemExit(f"study: {path} has no '{begin}' ... '{end}' block")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    with open(path, "w") as f:
        f.write(head + begin + "\n" + table + end + tail)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("dir", help="a directory written by granflow study fetch")
    parser.add_argument("-o", "--out-dir", help="default: DIR")
    parser.add_argument("--steady-from", type=float, default=None,
                        help="windows starting at or after this time are steady (default: the third)")
    parser.add_argument("--update-doc", help="write the table into this markdown file's study block")
    args = parser.parse_args(argv)
    # Empty bins (NaN) are expected in a channel (above the bed, in an insert):
    # a mean over none of them is NaN, said by the table, not by numpy.
    warnings.filterwarnings("ignore", message="Mean of empty slice")
    warnings.filterwarnings("ignore", message="All-NaN slice encountered")
    out = args.out_dir or args.dir
    manifest, cases = load_cases(args.dir, args.steady_from)
    if not cases:
        raise SystemExit(f"study: {args.dir}: no succeeded job with a file; nothing to report")
    cases = [c for c in cases if c.run.has_average]
    if not cases:
        raise SystemExit(f"study: {args.dir}: no case has averaging windows")
    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    metrics = {c: measure(c) for c in cases}
    written = []
    nl_maps(cases, fig_dir, written)
    streamlines(cases, fig_dir, written)
    velocity_profiles(cases, fig_dir, written)
    shear_temperature(cases, fig_dir, written)
    temperature_midplane(cases, fig_dir, written)
    exit_difference(cases, metrics, fig_dir, written)
    escape_cdf(cases, fig_dir, written)
    free_surface(cases, fig_dir, written)
    discharge(cases, fig_dir, written)
    table = table_markdown(build_table(cases, metrics), cases, manifest)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(table)
    with open(os.path.join(out, "metrics.json"), "w") as f:
        json.dump(metrics_json(cases, metrics), f, indent=1)
    written += [os.path.join(out, "table.md"), os.path.join(out, "metrics.json")]
    if args.update_doc:
        update_doc(args.update_doc, table)
        written.append(args.update_doc)
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
