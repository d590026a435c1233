#!/usr/bin/python3
"""The report of a study: the paper's figures across its cases and the table
of the paper's statements against what granflow measured.

  /usr/bin/python3 scripts/study.py DIR [-o OUTDIR] [--steady-from T] [--until T]
                                        [--reference REFDIR] [--targets FILE]
                                        [--add-cases DIR2=SET ...]
                                        [--update-doc docs/study.md [--doc-block NAME]]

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
  figures/exit_stream.png         (n_l - n_s)(t) of the stream leaving the slot (the
                                  slot's width, 8 d_p below the plate), window means
  figures/escape_velocity_cdf.png outward u_x of grains escaping the feed stream,
                                  per species, sqrt(g d / 2) marked
  figures/free_surface_angle.png  theta of the window means per case
  figures/discharge.png           discharged mass against time per case
  figures/depth_series.png        with --reference: the depth table's quantities per frame,
                                  the study's case against the reference's runs of it
  figures/depth_nl_maps.png       with --reference: n_l of the windows both have closed, per run
  table.md                        the paper's statements against the measurement, and
                                  for a case run at several fill seeds each quantity
                                  at every seed against the lowest (within or beyond
                                  the window CIs), and with --reference each case
                                  against the reference study's runs of it at another
                                  depth, window by window (scripts/study_report/depth.py)
  metrics.json                    every number of the table, per case

"Steady" is every averaging window that starts at or after --steady-from
(default: 2 windows in, 250 for the paper's windows of 125). An uncertainty
is the 95% half-width over the steady windows (Student t over the window
values, each window one sample), or the fit's own 95% limits where a fit is
the number. A statement that the data cannot test says so ("not measurable")
with the reason, never a guess. A job fetched as far as it got (study fetch
--partial) is a case with the windows closed by then, and the table says so.

A parameter study (study submit --vary, --sets: cases KEY@SET) is reported
set by set (scripts/study_report/calibration.py): every statement of the
table per set side by side, then each set's own table; with --targets FILE
the sets ranked against the targets in it (calibration.json beside
metrics.json) and figures/calibration.png, each target against each scene
field the sets vary. --add-cases DIR2=SET adds the cases of another fetched
study (of the keys DIR has) as the set SET, e.g. a study run before with
the default parameters; --add-cases DIR2 adds those of another parameter
study with their own sets (a stage submitted as a study of its own). --until T reads every case as if its run had
stopped at T (granflow.load's until), so that runs of other lengths compare
over the same windows.

--reference REFDIR: another fetched study (e.g. results/paper-B5 for a run
at B = 20) whose cases of the same key at another depth the depth table and
figures compare with, over the reference's averaging windows up to the case's
last frame.

--update-doc FILE replaces the text between the lines `<!-- study table begin -->`
and `<!-- study table end -->` of FILE with table.md (`--doc-block NAME`: the lines
`<!-- NAME begin -->` and `<!-- NAME end -->` instead).
"""
import argparse
import json
import math
import os
import sys
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from study_report.cases import Value, load_cases, note, relabel  # noqa: E402
from study_report.measures import measure  # noqa: E402
from study_report.plots import (discharge, escape_cdf, exit_difference, exit_stream,  # noqa: E402
                                free_surface, nl_maps, shear_temperature, streamlines,
                                temperature_midplane, velocity_profiles)
from study_report.depth import depth_markdown, depth_rows  # noqa: E402
from study_report.plots import depth_figures  # noqa: E402
from study_report.table import build_table, seed_markdown, seed_rows, table_markdown  # noqa: E402
from study_report.calibration import calibration_report  # noqa: E402


def metrics_json(cases, metrics):
    out = []
    for c in cases:
        m = metrics[c]
        entry = {"key": c.key, "set": c.set, "seed": c.seed, "file": os.path.basename(c.path),
                 "inserts": c.n_inserts, "L": c.L if math.isfinite(c.L) else None,
                 "depth": c.depth, "duration": c.duration, "partial": c.partial,
                 "reach": c.reach if math.isfinite(c.reach) else None,
                 "steady_windows": [list(map(float, c.spans[w])) for w in c.steady]}
        for name, v in m.items():
            if isinstance(v, Value):
                entry[name] = v.json()
        entry["fit_b"], entry["fit_a"] = m["fit"]["b"].json(), m["fit"]["a"].json()
        entry["stream_fit_b"] = m["stream_fit"]["b"].json()
        entry["stream_fit_a"] = m["stream_fit"]["a"].json()
        if m.get("escapes"):
            entry["escapes"] = {f"{s}/{w}": {k: (x.json() if isinstance(x, Value) else x)
                                             for k, x in e.items()} for (s, w), e in m["escapes"].items()}
        if "heap" in m:
            entry["heap_ux_uy_over_inflow"] = [[v.json() for v in h] for h in m["heap"]]
            entry["stagnant_cap_height_and_descent_speed"] = m["stagnant_cap"]
        out.append(entry)
    return out


def paper_figures(cases, metrics, fig_dir, written):
    """The paper's figures across the cases (each needs an averaging window)."""
    nl_maps(cases, fig_dir, written)
    streamlines(cases, fig_dir, written)
    velocity_profiles(cases, fig_dir, written)
    shear_temperature(cases, fig_dir, written)
    temperature_midplane(cases, fig_dir, written)
    exit_difference(cases, metrics, fig_dir, written)
    exit_stream(cases, metrics, fig_dir, written)
    escape_cdf(cases, fig_dir, written)
    free_surface(cases, fig_dir, written)
    discharge(cases, fig_dir, written)


def update_doc(path, table, block="study table"):
    begin, end = f"<!-- {block} begin -->", f"<!-- {block} end -->"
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
    parser.add_argument("--reference", help="a fetched study whose cases at another depth to compare with")
    parser.add_argument("--until", type=float, default=None,
                        help="read every case as if its run had stopped at this time")
    parser.add_argument("--targets", help="a parameter study's targets (scripts/study_report/calibration.py)")
    parser.add_argument("--add-cases", action="append", default=[], metavar="DIR2[=SET]",
                        help="the cases of another fetched study, as the parameter set SET "
                             "(without =SET: with the sets its own jobs carry)")
    parser.add_argument("--update-doc", help="write the table into this markdown file's study block")
    parser.add_argument("--doc-block", default="study table",
                        help="the block of --update-doc: <!-- NAME begin --> ... <!-- NAME end -->")
    args = parser.parse_args(argv)
    # Empty bins (NaN) are expected in a channel (above the bed, in an insert):
    # a mean over none of them is NaN, said by the table, not by numpy.
    warnings.filterwarnings("ignore", message="Mean of empty slice")
    warnings.filterwarnings("ignore", message="All-NaN slice encountered")
    out = args.out_dir or args.dir
    manifest, cases = load_cases(args.dir, args.steady_from, args.until)
    if not cases:
        raise SystemExit(f"study: {args.dir}: no succeeded job with a file; nothing to report")
    for added in args.add_cases:
        other, sep, set_name = added.rpartition("=")
        if not sep:
            other, set_name = added, None  # the other study's own sets
        if not other or set_name == "":
            raise SystemExit(f"study: --add-cases {added}: give DIR or DIR=SET")
        _, extra = load_cases(other, args.steady_from, args.until, as_set=set_name,
                              keys={c.key for c in cases})
        # The (key, seed) pairs the study has: a set is compared case by case.
        extra = [c for c in extra if any(x.key == c.key and x.seed == c.seed for x in cases)]
        relabel(extra)
        if not extra:
            raise SystemExit(f"study: --add-cases {added}: no case of the keys and seeds of {args.dir}")
        cases = extra + cases
    if args.targets and not any(c.set for c in cases):
        raise SystemExit("study: --targets ranks the sets of a parameter study; these cases have none")
    refs = []
    if args.reference:
        _, refs = load_cases(args.reference, args.steady_from)
        refs = [r for r in refs if r.run.windows() > 0]
    # The depth table reads frames, so a partial run short of its first
    # averaging window still compares; the paper's table and figures need one.
    depth = depth_rows(cases, refs)
    everything = cases
    cases = [c for c in cases if c.run.windows() > 0]
    if not cases and not depth:
        raise SystemExit(f"study: {args.dir}: no case has averaging windows")
    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    metrics = {c: measure(c) for c in cases}
    written = []
    if cases:
        paper_figures(cases, metrics, fig_dir, written)
    depth_figures(everything, refs, fig_dir, written)
    table = depth_markdown(depth)
    result = None
    if cases and any(c.set for c in cases):
        text, result = calibration_report(cases, metrics, manifest, args.targets, fig_dir, written)
        table = text + table
    elif cases:
        table = (table_markdown(build_table(cases, metrics), cases, manifest)
                 + seed_markdown(seed_rows(cases, metrics)) + table)
    else:
        table = (f"Study `{manifest.get('study', '?')}`: no case has closed an averaging window "
                 "yet (" + ", ".join(c.label() for c in everything) + "), so the paper's "
                 "table and figures wait for one; the frames so far are compared below.\n" + table)
        note("no averaging window closed yet: only the depth table and figures")
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(table)
    with open(os.path.join(out, "metrics.json"), "w") as f:
        json.dump(metrics_json(cases, metrics), f, indent=1)
    written += [os.path.join(out, "table.md"), os.path.join(out, "metrics.json")]
    if result is not None:
        with open(os.path.join(out, "calibration.json"), "w") as f:
            json.dump(result, f, indent=1)
        written.append(os.path.join(out, "calibration.json"))
    if args.update_doc:
        update_doc(args.update_doc, table, args.doc_block)
        written.append(args.update_doc)
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
