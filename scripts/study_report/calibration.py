"""A parameter study's sets side by side (granflow study submit --vary,
--sets): every statement of the paper's table per set, the sets ranked
against targets a user gives, and each target against each varied parameter.

Targets (study.py --targets FILE), JSON:

  {"case": "no-insert",                       # the key whose cases are judged
   "targets": [
     {"name": "free-surface angle", "metric": "theta", "target": 12, "tolerance": 2},
     {"name": "large grains faster than 0.71", "metric": "escapes.large/left.faster",
      "below": 0.05, "tolerance": 0.05},
     ...]}

A metric is a name of the report's per-case numbers (metrics.json: "theta",
"solids_fraction_bed", "nl_wall", "discharge_rate", "fit.b", ...; an escape
share as "escapes.<species>/<left|both>.<faster|regime2>"). A target is met
when the number's 95% interval reaches within `tolerance` of `target`, or
when it reaches `below` / `above` its bound. Its distance is how far the
interval stays outside that, in tolerances (0 when met). Sets rank by the
targets they meet, then by the sum of their squared distances.
"""
import json
import math
import os
from collections import OrderedDict

from .cases import Value, note, relabel
from .table import build_table, table_markdown


# ---------------------------------------------------------------------------
# Sets

def by_set(cases):
    """The cases per parameter set, in the order the sets first appear."""
    out = OrderedDict()
    for c in cases:
        out.setdefault(c.set, []).append(c)
    return out


def table_of_set(cases, metrics):
    """build_table on one set's cases, labelled by their keys (the set is the
    column), so that the rows of every set line up."""
    saved = [(c, c.run.stem, c.set) for c in cases]
    for c in cases:
        c.set = ""
    relabel(cases)
    try:
        return build_table(cases, metrics)
    finally:
        for c, stem, s in saved:
            c.run.stem, c.set = stem, s


def set_rows(cases, metrics):
    """[(claim, paper, {set: (measured, verdict)}, criterion)] over every
    set's table, in the order the claims first appear."""
    rows = OrderedDict()
    for name, cs in by_set(cases).items():
        for claim, paper, measured, verdict, criterion in table_of_set(cs, metrics):
            entry = rows.setdefault(claim, [claim, paper, {}, criterion])
            entry[2][name] = (measured, verdict)
    return [tuple(r) for r in rows.values()]


def set_markdown(rows, sets):
    head = ("| statement of the paper | paper | " + " | ".join(f"`{s}`" for s in sets) + " |\n" +
            "|---|---|" + "---|" * len(sets) + "\n")
    lines = []
    counts = {s: {} for s in sets}
    for claim, paper, per_set, _ in rows:
        cells = []
        for s in sets:
            measured, verdict = per_set.get(s, ("", "not run"))
            counts[s][verdict] = counts[s].get(verdict, 0) + 1
            cells.append(f"**{verdict}**" if verdict != "not run" else "not run")
        lines.append("| " + " | ".join(str(x).replace("|", "\\|") for x in [claim, paper] + cells) + " |")
    tally = ["| **statements agreeing** | | " + " | ".join(
        f"{counts[s].get('agrees', 0)} of {sum(n for v, n in counts[s].items() if v != 'not run')} "
        f"({counts[s].get('disagrees', 0)} disagree)" for s in sets) + " |"]
    return head + "\n".join(tally + lines) + "\n"


# ---------------------------------------------------------------------------
# Targets

def load_targets(path):
    with open(path) as f:
        spec = json.load(f)
    targets = spec.get("targets")
    if not isinstance(targets, list) or not targets:
        raise SystemExit(f"study: {path}: 'targets' must be a non-empty list")
    for i, t in enumerate(targets):
        where = f"{path}: targets[{i}]"
        if not isinstance(t.get("metric"), str):
            raise SystemExit(f"study: {where}: 'metric' (a string) is missing")
        kinds = [k for k in ("target", "below", "above") if k in t]
        if len(kinds) != 1:
            raise SystemExit(f"study: {where}: give one of 'target', 'below', 'above'")
        tol = t.get("tolerance")
        if not isinstance(tol, (int, float)) or not tol > 0 or not math.isfinite(tol):
            raise SystemExit(f"study: {where}: 'tolerance' must be a number > 0")
        t.setdefault("name", t["metric"])
    return spec.get("case", "no-insert"), targets


def metric_value(m, path):
    """The Value at `path` of one case's metrics (measures.measure()), NaN
    when the case does not have it."""
    parts = path.split(".")
    v = m
    for p in parts:
        if isinstance(v, dict) and p in v:
            v = v[p]
        elif isinstance(v, dict) and "/" in p and tuple(p.split("/")) in v:  # escapes' (species, edge)
            v = v[tuple(p.split("/"))]
        else:
            return Value(math.nan)
    return v if isinstance(v, Value) else Value(math.nan)


def judge(v, t):
    """(met, distance in tolerances beyond the interval) of a Value against a target."""
    if not v.finite():
        return False, math.inf
    half = v.half if math.isfinite(v.half) else 0.0
    lo, hi = v.value - half, v.value + half
    tol = float(t["tolerance"])
    if "target" in t:
        gap = max(0.0, max(lo - t["target"], t["target"] - hi) - tol)
    elif "below" in t:
        gap = max(0.0, lo - t["below"])
    else:
        gap = max(0.0, t["above"] - hi)
    return gap == 0.0, gap / tol


def rank_sets(cases, metrics, key, targets):
    """Per set (its first seed's case of `key`): each target's Value, met and
    distance; the sets in rank order, best first."""
    out = []
    for name, cs in by_set(cases).items():
        mine = sorted((c for c in cs if c.key == key), key=lambda c: c.seed)
        if not mine:
            continue
        c = mine[0]
        judged = []
        for t in targets:
            v = metric_value(metrics[c], t["metric"])
            met, dist = judge(v, t)
            judged.append((v, met, dist))
        met = sum(1 for _, ok, _ in judged if ok)
        score = sum(d * d for _, _, d in judged if math.isfinite(d))
        missing = sum(1 for _, _, d in judged if not math.isfinite(d))
        out.append({"set": name, "case": c, "judged": judged, "met": met, "score": score,
                    "missing": missing})
    out.sort(key=lambda r: (-r["met"], r["missing"], r["score"]))
    return out


def target_text(t):
    if "target" in t:
        return f"{t['target']:g} ± {t['tolerance']:g}"
    if "below" in t:
        return f"< {t['below']:g} (scale {t['tolerance']:g})"
    return f"> {t['above']:g} (scale {t['tolerance']:g})"


def sharpness(ranked, i):
    """How sharply target i picks a set: the sets meeting it, and the gap
    between the closest set and the next, over their intervals in quadrature."""
    meeting = [r["set"] for r in ranked if r["judged"][i][1]]
    order = sorted(ranked, key=lambda r: r["judged"][i][2])
    if len(order) < 2 or not math.isfinite(order[1]["judged"][i][2]):
        return meeting, math.nan
    a, b = order[0]["judged"][i][0], order[1]["judged"][i][0]
    spread = math.hypot(a.half if math.isfinite(a.half) else 0.0, b.half if math.isfinite(b.half) else 0.0)
    return meeting, abs(a.value - b.value) / spread if spread > 0 else math.inf


def ranking_markdown(ranked, key, targets):
    if not ranked:
        return f"No set has a `{key}` case: no ranking.\n"
    sets = [r["set"] for r in ranked]
    lines = [f"Sets ranked against the targets on their `{key}` case (met: the 95% interval "
             "within the tolerance of the target or beyond its bound; distance: how far the "
             "interval stays outside, in tolerances):\n",
             "| target | aim | " + " | ".join(f"`{s}`" for s in sets) + " | sets meeting it | separation |",
             "|---|---|" + "---|" * len(sets) + "---|---|"]
    for i, t in enumerate(targets):
        cells = []
        for r in ranked:
            v, met, dist = r["judged"][i]
            cells.append(f"{v.text(3)} **{'met' if met else 'missed'}**"
                         + ("" if met or not math.isfinite(dist) else f" ({dist:.1f})"))
        meeting, sep = sharpness(ranked, i)
        sep_text = "n/a" if not math.isfinite(sep) else f"{sep:.1f} sigma" if sep < 100 else "> 100 sigma"
        lines.append("| " + " | ".join(str(x).replace("|", "\\|") for x in
                                       [t["name"], target_text(t)] + cells +
                                       [", ".join(meeting) or "none", sep_text]) + " |")
    lines.append("| **targets met** | | " + " | ".join(
        f"**{r['met']} of {len(targets)}** (sum of distances² {r['score']:.3g})" for r in ranked)
        + " | | |")
    best = ranked[0]
    text = "\n".join(lines) + "\n\n"
    text += (f"Best: `{best['set']}`, {best['met']} of {len(targets)} targets met"
             + (f"; next `{ranked[1]['set']}` with {ranked[1]['met']}" if len(ranked) > 1 else "")
             + ". Separation: the closest set's value against the next closest's, over their 95% "
             "half-widths in quadrature (how sharply the target tells them apart).\n")
    return text


# ---------------------------------------------------------------------------
# What the sets vary

def flatten(obj, prefix=""):
    """A scene JSON as {path: value} over its leaves (lists indexed as [i])."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = obj
    return out


def varied_parameters(cases, key):
    """{path: {set: number}} of the scene fields whose values differ between
    the sets' cases of `key` (read from each run's own scene), numbers only,
    the fill seed and the name left out."""
    per_set = {}
    for name, cs in by_set(cases).items():
        mine = [c for c in cs if c.key == key]
        if mine:
            per_set[name] = flatten(min(mine, key=lambda c: c.seed).scene)
    paths = sorted({p for f in per_set.values() for p in f})
    out = {}
    for p in paths:
        if p in ("name", "channel.seed"):
            continue
        values = {s: f.get(p) for s, f in per_set.items()}
        numbers = {s: float(v) for s, v in values.items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)}
        if len(set(values.values())) > 1 and len(numbers) >= 2:
            out[p] = numbers
    return out


def parameter_figure(ranked, targets, varied, out_dir, written):
    """Each target (rows) against each varied parameter (columns), a point
    per set that has the parameter, its 95% interval, the target's band."""
    if not ranked or not varied:
        note("no varied scene field with numbers in two sets or more: no parameter figure")
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    params = list(varied)
    fig, axes = plt.subplots(len(targets), len(params), figsize=(2.8 * len(params), 2.2 * len(targets)),
                             squeeze=False)
    for i, t in enumerate(targets):
        for j, p in enumerate(params):
            ax = axes[i][j]
            xs, ys, hs, labels = [], [], [], []
            for r in ranked:
                if r["set"] not in varied[p]:
                    continue
                v = r["judged"][i][0]
                if v.finite():
                    xs.append(varied[p][r["set"]])
                    ys.append(v.value)
                    hs.append(v.half if math.isfinite(v.half) else 0.0)
                    labels.append(r["set"])
            if xs:
                ax.errorbar(xs, ys, yerr=hs, fmt="o", ms=4, capsize=2)
                for x, y, s in zip(xs, ys, labels):
                    ax.annotate(s, (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points")
            if "target" in t:
                ax.axhspan(t["target"] - t["tolerance"], t["target"] + t["tolerance"], color="g", alpha=0.15)
            else:
                ax.axhline(t.get("below", t.get("above")), color="g", ls="--", lw=0.8)
            if i == len(targets) - 1:
                ax.set_xlabel(p.split(".")[-1], fontsize=7)
            if j == 0:
                ax.set_ylabel(t["name"], fontsize=6)
            ax.tick_params(labelsize=6)
    fig.suptitle("targets against the varied scene fields (green: the target)", fontsize=9)
    fig.tight_layout()
    path = os.path.join(out_dir, "calibration.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)


def calibration_json(ranked, targets, varied):
    return {"targets": targets,
            "varied": varied,
            "ranking": [{"set": r["set"], "met": r["met"], "score": r["score"],
                         "values": [{"target": t["name"], **v.json(), "met": met,
                                     "distance": d if math.isfinite(d) else None}
                                    for t, (v, met, d) in zip(targets, r["judged"])]}
                        for r in ranked]}


def calibration_report(cases, metrics, manifest, targets_path, fig_dir, written):
    """The markdown of a parameter study: the sets' verdicts side by side,
    the ranking (with targets), then every set's own table."""
    sets = list(by_set(cases))
    text = (f"Parameter study `{manifest.get('study', '?')}`: {len(sets)} sets ("
            + ", ".join(f"`{s}`" for s in sets) + ").\n\n")
    result = None
    if targets_path:
        key, targets = load_targets(targets_path)
        ranked = rank_sets(cases, metrics, key, targets)
        varied = varied_parameters(cases, key)
        parameter_figure(ranked, targets, varied, fig_dir, written)
        text += ranking_markdown(ranked, key, targets) + "\n"
        if varied:
            text += "Scene fields the sets vary (their values in each run's scene):\n\n"
            text += "| field | " + " | ".join(f"`{s}`" for s in sets) + " |\n|---|" + "---|" * len(sets) + "\n"
            for p, values in varied.items():
                text += f"| `{p}` | " + " | ".join(f"{values[s]:.6g}" if s in values else "-"
                                                   for s in sets) + " |\n"
            text += "\n"
        result = calibration_json(ranked, targets, varied)
    text += "Every statement of the paper's table, set by set:\n\n" + set_markdown(set_rows(cases, metrics), sets)
    for name, cs in by_set(cases).items():
        text += f"\n### Set `{name or '(none)'}`\n\n" + table_markdown(table_of_set(cs, metrics), cs, manifest)
    return text, result
