"""The cases of a study: each fetched file with its scene, its steady
windows, and values over them with their 95% half-widths (Student t)."""
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import figures as fig_lib  # noqa: E402  (scripts/figures.py: the per-run reading and panels)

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
    """One job of the study: its summary file read through figures.Run (a
    granflow.Result), its scene, and the channel's geometry."""

    def __init__(self, key, seed, path, steady_from, partial=False, set_name="", until=None):
        self.key, self.seed, self.path = key, seed, path
        # The parameter set of a parameter study (study submit --vary, --sets;
        # "" for none): its cases are compared set by set (calibration.py).
        self.set = set_name
        # A summary as far as a job not yet succeeded got (study fetch
        # --partial): its windows are those closed by then.
        self.partial = partial
        # Read as if the run had stopped at `until` (granflow.load's until).
        self.run = fig_lib.Run(path, until)
        self.run.stem = self.name()  # load_cases adds the seed where a case has several
        self.scene = self.run.scene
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
        # How far the file goes: its last frame (the run's end when whole).
        mass = self.run.observable("discharged_mass")
        self.reach = float(mass[0][-1]) if mass is not None and len(mass[0]) else math.nan

    def name(self):
        """KEY, or KEY@SET in a parameter study."""
        return f"{self.key}@{self.set}" if self.set else self.key

    def label(self):
        return self.run.stem + (f" (to t = {self.reach:g})" if self.partial else "")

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

    def per_window_each(self, fn):
        """fn(w) -> a sequence of numbers, over the steady windows: one Value
        per position (fn called once per window)."""
        return [over_windows(list(col)) for col in zip(*[fn(w) for w in self.steady])]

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


def load_cases(study_dir, steady_from, until=None, as_set=None, keys=None):
    """The study's cases. until: each read as if it had stopped then; as_set:
    every case taken as of that parameter set (a study run before, beside a
    parameter study's sets); keys: only the cases of these keys."""
    manifest_path = os.path.join(study_dir, "study.json")
    with open(manifest_path) as f:
        manifest = json.load(f)
    cases = []
    for job in manifest.get("jobs", []):
        if keys is not None and job.get("key") not in keys:
            continue
        entry = job.get("summary") or job.get("result")
        partial = bool(entry and entry.get("partial"))
        if (job.get("state") != "SUCCEEDED" and not partial) or not entry:
            note(f"{job.get('key')} seed {job.get('seed')}: {job.get('state')}, no file: left out")
            continue
        path = os.path.join(study_dir, entry["name"])
        if not os.path.exists(path):
            note(f"{path} is listed in study.json but missing: left out")
            continue
        set_name = as_set if as_set is not None else job.get("set", "")
        cases.append(Case(job["key"], int(job.get("seed", 1)), path, steady_from, partial,
                          set_name, until))
    relabel(cases)
    order = {k: i for i, k in enumerate(PAPER_ORDER)}
    cases.sort(key=lambda c: (c.n_inserts, -c.L if math.isfinite(c.L) else 0,
                              order.get(c.key, 99), c.key, c.set, c.seed))
    return manifest, cases


def relabel(cases):
    """Each case's stem: its name, with its seed where the name has several."""
    for c in cases:
        several = sum(1 for x in cases if x.name() == c.name()) > 1
        c.run.stem = f"{c.name()} seed {c.seed}" if several else c.name()


# ---------------------------------------------------------------------------
# Per-case measurements
