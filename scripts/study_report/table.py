"""The paper's statements (sections 3 and 4) against what the cases
measured: a row each, with the number, its uncertainty and a verdict."""
import math

from .cases import *  # noqa: F401,F403
from .measures import *  # noqa: F401,F403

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
        # The paper (sec. 3.1): "the ratio of the volume of all particles to
        # the volume of the region in the channel that the material occupies":
        # the whole bed. The bulk away from the plate and the surface is shown beside.
        row(f"flowing solids fraction ({c.label()})", "~0.59",
            f"{bed.text()} (the whole bed up to its surface, outside the inserts: the paper's "
            f"definition); {v.text()} (bulk: 5 d_p above the plate to 5 d_p below the surface)",
            verdict_within(bed, 0.59, 0.01), "whole bed: |phi - 0.59| <= 0.01 + CI")
    if base is not None:
        b = metrics[base]["discharge_rate"]
        def at_slot(c):
            return (f"on the slot: u_y {metrics[c]['slot_uy'].text()}, phi "
                    f"{metrics[c]['slot_phi'].text()}")
        row("discharge rate, no insert [rho_p d_p^3 per (d_p/g)^1/2]",
            "not given", f"{b.text()}; {at_slot(base)}", "not measurable",
            "the paper gives no rate; reference for the rows below")
        for c in cases:
            if c is base:
                continue
            r = ratio(metrics[c]["discharge_rate"], b)
            change = Value(100 * (r.value - 1), 100 * r.half, r.n)
            u = ratio(metrics[c]["slot_uy"], metrics[base]["slot_uy"])
            row(f"discharge rate with {c.label()}, against no insert",
                "'the same mass flow rate' (an operating condition held fixed)",
                f"{metrics[c]['discharge_rate'].text()} ({change.text(2)}%); {at_slot(c)} "
                f"(u_y {100 * (u.value - 1):+.0f}% against no insert)",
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
        def band(lo, hi):
            return f">= {100 * lo:g}%" if not math.isfinite(hi) else f"{100 * lo:g}-{100 * hi:g}%"
        row(f"... composition from the stagnant corners up into the flow ({ref.label()})",
            "small grains concentrated just above the stagnant zones, an interface close to the "
            "exit slot", "n_l by the bins' speed over the exit's, below y = 20 beside the slot: " +
            "; ".join(f"{band(lo, hi)} {v.text(2)}" for lo, hi, v in
                      zip(SPEED_BANDS, SPEED_BANDS[1:], m["nl_by_speed"])),
            "not measurable", "the paper gives no speed at which the stagnant zone ends; the row "
            "above takes 5%")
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
            text = "; ".join(f"{band(e)}: {100 * e['faster'].value:.0f}% ± {100 * e['faster'].half:.0f} "
                             f"of {e['n']} (median {e['median']:.2f})" for e in rows_ if e["n"])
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
        parts = {verdict_within(m[k], 12.0, 2.0) for k in ("theta_outer", "theta_inner")}
        row(f"free-surface angle by part of each side ({ref.label()})", "~12 deg (one angle)",
            f"outer (less than W/2 from the wall) {m['theta_outer'].text()} deg; inner (W/2 to the "
            f"stream's edge) {m['theta_inner'].text()} deg; both {th.text()} deg",
            parts.pop() if len(parts) == 1 else "not resolved",
            "each part: |theta - 12| <= 2 deg + CI; one agreeing and one not: not resolved")
    if cases:
        def angle(c):
            text = f"{c.label()} {metrics[c]['theta'].text()} deg"
            under = surface_under_inserts(c)
            if under is not None:
                text += (f" (not one surface: beside the inserts the bed ends at y = {under[0]:.3g}, "
                         f"below their lower edges at {under[1]:.3g}; the line runs up onto what "
                         f"rests on their tops)")
            return text
        row("free-surface angle, every case", "~12 deg without inserts; no angle given with them",
            "; ".join(angle(c) for c in cases),
            "not measurable", "the paper gives an angle for no insert only (row above; L = 45 below)")
    l45 = by_key.get("one-insert-L45")
    if base is not None and l45 is not None:
        # Sec. 3.2.1: "the angle of inclination of the free surface near the
        # center of the channel is higher due to the insert" (L = 45).
        d = difference(metrics[l45]["theta_inner"], metrics[base]["theta_inner"])
        row("one insert at L = 45: free surface steeper near the centre",
            "higher near the centre due to the insert",
            f"inner theta (W/2 to the stream's edge) {metrics[l45]['theta_inner'].text()} deg against "
            f"{metrics[base]['theta_inner'].text()} deg without insert, difference {d.text()} deg",
            verdict_sign(d, positive=True), "95% interval of the difference above 0")

    # Section 3.2.1: one insert, the bands and the degree of segregation in
    # the bulk, against no insert and between depths.
    if base is not None:
        mb = metrics[base]
        for key, claim, paper in (
                ("one-insert-L45", "one insert at L = 45: bands shift slightly towards the walls",
                 "a minor shift of the bands towards the walls"),
                ("one-insert-L30", "one insert at L = 30: bands shift towards the walls",
                 "bands of large particles shift towards the walls")):
            if key in by_key:
                mc = metrics[by_key[key]]
                d = difference(mc["band_peak_x"], mb["band_peak_x"])
                row(claim, paper, f"x of the band's peak n_l (left half) {mc['band_peak_x'].text(2)} "
                    f"against {mb['band_peak_x'].text(2)} without insert, difference {d.text(2)} "
                    f"(bins of 2 d_p)", verdict_sign(d, positive=False),
                    "95% interval of the difference below 0")
        if "one-insert-L15" in by_key:
            mc = metrics[by_key["one-insert-L15"]]
            r = ratio(mc["band_contrast"], mb["band_contrast"])
            row("one insert at L = 15: bands almost disappear", "these bands almost disappear",
                f"band contrast (peak n_l of the band columns - the larger of wall and centre n_l) "
                f"{mc['band_contrast'].text()} against {mb['band_contrast'].text()} without insert, "
                f"ratio {r.text(2)}",
                ("agrees" if r.value + (r.half if math.isfinite(r.half) else 0) < 0.5 else
                 "disagrees" if r.value - (r.half if math.isfinite(r.half) else 0) >= 0.5 else
                 "not resolved") if r.finite() else "not measurable",
                "ratio below 0.5 with its CI")
        # (deeper, shallower, expected): the intensity of the first below the
        # second's, or ("~") within 0.05 of it.
        for deep, shallow, expect in (("one-insert-L45", "no-insert", "~"),
                                      ("one-insert-L30", "no-insert", "<"),
                                      ("one-insert-L15", "no-insert", "<"),
                                      ("one-insert-L30", "one-insert-L45", "<"),
                                      ("one-insert-L15", "one-insert-L30", "<")):
            if deep not in by_key or shallow not in by_key:
                continue
            a, b = metrics[by_key[deep]]["segregation_intensity"], \
                metrics[by_key[shallow]]["segregation_intensity"]
            d = difference(a, b)
            if expect == "~":
                slack = (d.half if math.isfinite(d.half) else 0.0) + 0.05
                v = ("agrees" if abs(d.value) <= slack else "disagrees") if d.finite() \
                    else "not measurable"
                claim, crit = f"{deep}: segregation in the bulk close to {shallow}", "within 0.05 + CI"
            else:
                v, claim = verdict_sign(d, positive=False), \
                    f"segregation in the bulk reduced from {shallow} to {deep}"
                crit = "95% interval of the difference below 0"
            row(claim, "the degree of segregation reduces with the depth of the insert from the "
                "free surface; L = 45 similar to no insert",
                f"intensity of segregation {a.text()} against {b.text()}, difference {d.text()}", v, crit)
        if "two-inserts-L45" in by_key:
            # Sec. 3.2.2: "when the inserts are close to the free surface (L = 45),
            # they tend to weaken the formation of strong bands of large particles".
            # Row added with the seventh run's numbers in view.
            mc = metrics[by_key["two-inserts-L45"]]
            d = difference(mc["segregation_intensity"], mb["segregation_intensity"])
            r = ratio(mc["band_contrast"], mb["band_contrast"])
            row("two inserts at L = 45: weaker bands in the bulk than no insert",
                "they tend to weaken the formation of strong bands of large particles",
                f"intensity of segregation {mc['segregation_intensity'].text()} against "
                f"{mb['segregation_intensity'].text()}, difference {d.text()}; band contrast "
                f"{mc['band_contrast'].text()} against {mb['band_contrast'].text()}, ratio {r.text(2)}",
                verdict_sign(d, positive=False),
                "95% interval of the intensity's difference below 0 (row written after the run's "
                "numbers were seen)")
        row("intensity of segregation in the bulk, every case", "not given",
            "; ".join(f"{c.label()} {metrics[c]['segregation_intensity'].text()}" for c in cases),
            "not measurable", "Danckwerts: the grain-weighted standard deviation of the bulk bins' "
            "n_l over sqrt(n_l (1 - n_l)), steady windows")

    # Section 3.2: the inserts, through (n_l - n_s) at the exit, compared at
    # equal times (the last window): most cases are still changing at t = 600
    # and their fits' a is undetermined (the fit rows below).
    def region(c):
        return metrics[c]["exit_last"]

    def stream(c):
        return metrics[c]["exit_stream_last"]

    def compare(a, b, claim, paper, expect, of=region, name="e"):
        """expect: '>' , '<' or '~' of of(a) against of(b): the engine's exit
        region, or (of=stream) the stream leaving the slot, in the last window."""
        if a not in by_key or b not in by_key:
            return
        pa, pb = of(by_key[a]), of(by_key[b])
        d = difference(pa, pb)
        if expect == "~":
            v = "agrees" if d.finite() and abs(d.value) <= (d.half if math.isfinite(d.half) else 0) + 0.05 \
                else ("disagrees" if d.finite() else "not measurable")
            crit = "within 0.05 + CI"
        else:
            v = verdict_sign(d, positive=(expect == ">"))
            crit = f"95% interval of the difference {'above' if expect == '>' else 'below'} 0"
        row(claim, paper, f"{name}({a}) {pa.text()}, {name}({b}) {pb.text()}, difference {d.text()}",
            v, crit)

    comparisons = (
        ("one-insert-L45", "no-insert", "one insert at L = 45: close to no insert",
         "profile for L = 45 closer to no insert", "~"),
        ("one-insert-L30", "no-insert", "one insert at L = 30: segregation reduced against no insert",
         "reduced as L decreases", "<"),
        ("one-insert-L15", "no-insert", "one insert at L = 15: segregation reduced against no insert",
         "bands vanish, mixing enhanced (abstract; sec. 3.2)", "<"),
        ("one-insert-L30", "one-insert-L45", "one insert: segregation reduced from L = 45 to 30",
         "reduced as L decreases", "<"),
        ("one-insert-L15", "one-insert-L30", "one insert: segregation reduced from L = 30 to 15",
         "reduced as L decreases", "<"),
        ("two-inserts-L15", "no-insert", "two inserts at L = 15: reverse segregation enhanced",
         "greatly enhanced against no insert", ">"),
        ("two-inserts-L15", "two-inserts-L30", "two inserts: most at L = 15 (against L = 30)",
         "most enhanced at L = 15", ">"),
        ("two-inserts-L45", "no-insert", "two inserts at L = 45: weaker bands than no insert",
         "tend to weaken the bands", "<"),
        # Rows added with the seventh run's numbers in view, from sec. 3.2.2's
        # "enhanced segregation compared to ... the inserts close to the free surface".
        ("two-inserts-L30", "two-inserts-L45", "two inserts: enhanced at L = 30 against L = 45",
         "enhanced compared to the inserts close to the free surface (added after the run)", ">"),
        ("two-inserts-L15", "two-inserts-L45", "two inserts: enhanced at L = 15 against L = 45",
         "enhanced compared to the inserts close to the free surface (added after the run)", ">"))
    keyed = [c for c in cases if c.key in by_key and by_key[c.key] is c]
    paper_order = ("two-L15 > two-L30 > no ~ one-L45 > one-L30 > one-L15; two-L30 > two-L45, "
                   "whose bands are weaker than no insert's (read from sec. 3.2)")
    # Each claim read from the engine's exit region, then from the stream
    # leaving the slot (measures.exit_stream), each with its ordering.
    readings = (
        (region, "e", "", "the engine's exit region",
         "e: the slot's width, 10 d_p above the plate, the last window's mean (95% over its "
         "frames)"),
        (stream, "s", " (the stream leaving the slot)", "the stream leaving the slot",
         "s: (n_l - n_s) in the slot's width, 8 d_p below the plate, the last window's mean "
         "(still changing at the end: no steady mean)"))
    for of, name, suffix, where, how in readings:
        first = len(rows)
        for a, b, claim, paper, expect in comparisons:
            compare(a, b, claim + suffix, paper, expect, of=of, name=name)
        # The ordering's verdict is that of the pairwise rows it sums up.
        pairs = [r[3] for r in rows[first:]]
        if keyed:
            ordered = sorted([c for c in keyed if of(c).finite()], key=lambda c: -of(c).value)
            missing = [c.key for c in keyed if not of(c).finite()]
            tally = ", ".join(f"{pairs.count(v)} {v}" for v in
                              ("agrees", "disagrees", "not resolved", "not measurable") if pairs.count(v))
            verdict = ("disagrees" if "disagrees" in pairs else "not resolved" if "not resolved" in pairs
                       else "agrees" if "agrees" in pairs else "not measurable")
            row(f"ordering of (n_l - n_s) in {where}, all cases", paper_order,
                " > ".join(f"{c.key} {of(c).text(2)}" for c in ordered) +
                (f" (not measurable: {', '.join(missing)})" if missing else "") +
                f"; the pairwise rows above: {tally or 'none'}", verdict,
                how + "; verdict: disagrees when a pairwise row above disagrees, else not resolved "
                "when one is, else agrees")
    if keyed:
        def fit_text(c, which):
            f = metrics[c][which]
            if not f["converged"]:
                return f"{c.key} no fit"
            text = f"{c.key} b {f['b'].text(2)}, a {f['a'].text(2)}"
            return text if f["determined"] else text + " (a's 95% interval reaches 0: no plateau determined)"
        for which, where in (("fit", "the engine's exit region"), ("stream_fit", "the stream leaving the slot")):
            row(f"fits b (1 - e^{{-at}}) in {where}", "well fitted by b (1 - e^{-at}); no values given",
                "; ".join(fit_text(c, which) for c in keyed), "not measurable",
                "the paper gives no b or a; a plateau b only where a is determined")
        for k, (name, _, _) in enumerate(EXIT_REGIONS):
            row(f"where the exit zone is drawn: (n_l - n_s) in the last window, {name}",
                "a green zone in a schematic (fig:vel_midplane e), no bounds given",
                "; ".join(f"{c.key} {metrics[c]['exit_regions'][k][1].text(2)}" for c in keyed),
                "not measurable", "the paper gives no bounds; the ordering of the one-insert "
                "cases against no insert depends on them")

    for key, paper_heap in (("one-insert-L15", True), ("two-inserts-L15", True),
                            ("two-inserts-L30", False), ("one-insert-L30", False)):
        if key not in by_key:
            continue
        c = by_key[key]
        hx, hy = metrics[c]["heap"][0]
        slack = [v.half if math.isfinite(v.half) else 0.0 for v in (hx, hy)]
        if not (hx.finite() and hy.finite()):
            verdict = "not measurable"
        elif hx.value + slack[0] < 0.2 and hy.value + slack[1] < 0.2:
            verdict = "agrees" if paper_heap else "disagrees"
        elif hx.value - slack[0] >= 0.2 or hy.value - slack[1] >= 0.2:
            verdict = "disagrees" if paper_heap else "agrees"
        else:
            verdict = "not resolved"
        row(f"heap above the insert ({key})", "heap" if paper_heap else "no heap (u_x stays finite)",
            f"|u_x| / u_in {hx.text(2)}, |u_y| / u_in {hy.text(2)} just above the insert at x = {c.inserts[0][0]:g}; "
            f"material at rest on it (speed < 0.1 u_b, u_b = {metrics[c]['stagnant_cap'][0][1]:.2g} the "
            f"bed's mean descent) {metrics[c]['stagnant_cap'][0][0]:g} d_p high",
            verdict,
            "heap: |u_x| and |u_y| within 4 d_p above the insert both < 0.2 x |u_y| 10-16 d_p "
            "above, with their CIs over the steady windows (the last window alone before "
            "2026-12-22's seventh run; the verdicts did not change)")
    return rows


# The quantities compared between fill seeds: (metrics key, its name in the
# table); the fit's b and a are metrics[c]["fit"]'s.
SEED_QUANTITIES = (
    ("solids_fraction_bed", "whole-bed solids fraction"),
    ("discharge_rate", "discharge rate"),
    ("slot_uy", "u_y on the slot"),
    ("nl_wall", "n_l in the wall layers"),
    ("nl_band", "n_l in the bands"),
    ("segregation_intensity", "intensity of segregation (bulk)"),
    ("band_contrast", "band contrast"),
    ("theta", "free-surface angle [deg]"),
    ("theta_outer", "free-surface angle, outer halves [deg]"),
    ("theta_inner", "free-surface angle, inner halves [deg]"),
    ("exit_last", "(n_l - n_s) in the exit region, last window"),
    ("fit_b", "fit b (exit region)"),
    ("fit_a", "fit a (exit region)"),
)


def seed_value(metrics, c, name):
    if name in ("fit_b", "fit_a"):
        f = metrics[c]["fit"]
        return f[name[4:]] if f.get("converged") else Value(math.nan)
    return metrics[c].get(name, Value(math.nan))


def seed_rows(cases, metrics):
    """Per case run at several fill seeds, each quantity of SEED_QUANTITIES at
    every other seed against the lowest: (case, quantity, first, other,
    difference, verdict). "within" when the difference lies inside the 95%
    half-width the two runs' window CIs give it (in quadrature), "beyond"
    when outside, "not measurable" without a number or a CI on both."""
    rows = []
    for key in sorted({c.key for c in cases}):
        runs = sorted((c for c in cases if c.key == key), key=lambda c: c.seed)
        for other in runs[1:]:
            for name, label in SEED_QUANTITIES:
                a, b = seed_value(metrics, runs[0], name), seed_value(metrics, other, name)
                d = difference(b, a)
                if not (d.finite() and math.isfinite(d.half)):
                    verdict = "not measurable"
                else:
                    verdict = "within" if abs(d.value) <= d.half else "beyond"
                rows.append((f"{key} seeds {runs[0].seed} and {other.seed}", label, a, b, d, verdict))
    return rows


def seed_markdown(rows):
    """The seed rows as a markdown table, "" without any."""
    if not rows:
        return ""
    within = sum(r[5] == "within" for r in rows)
    beyond = sum(r[5] == "beyond" for r in rows)
    head = ("\nBetween fill seeds: each quantity at the second seed against the first. The "
            "95% half-widths are the windows' (or the fit's limits); the difference's is theirs "
            "in quadrature. *within*: the two realisations differ by no more than the window CIs "
            "allow; *beyond*: the spread between realisations exceeds what the windows of one run "
            f"show. {within} within, {beyond} beyond.\n\n")
    lines = ["| case | quantity | first seed | second seed | difference | between seeds |",
             "|---|---|---|---|---|---|"]
    for case, label, a, b, d, verdict in rows:
        lines.append(f"| {case} | {label} | {a.text()} | {b.text()} | {d.text(2)} | **{verdict}** |")
    return head + "\n".join(lines) + "\n"


def table_markdown(rows, cases, manifest):
    head = (f"Study `{manifest.get('study', '?')}`: {len(cases)} cases "
            f"({', '.join(sorted({c.key for c in cases}))}); steady windows "
            + ", ".join(sorted({'[{:g}, {:g}]'.format(*c.spans[w]) for c in cases[:1] for w in c.steady}))
            + ". Numbers ± their 95% half-widths over the steady windows (or the fit's limits); "
            "the exit rows (e, s, the regions) are the last window's mean, 95% over its frames.\n"
            + "".join(f"{c.run.stem} is partial: its job had not ended, and its summary goes to "
                      f"t = {c.reach:g} of {c.duration:g}, so its windows are the first "
                      f"{c.run.windows()}, not the steady state.\n" for c in cases if c.partial)
            + "\n")
    lines = ["| statement of the paper | paper | granflow | verdict | criterion |",
             "|---|---|---|---|---|"]
    for claim, paper, measured, verdict, criterion in rows:
        cells = [claim, paper, measured, f"**{verdict}**", criterion]
        lines.append("| " + " | ".join(str(x).replace("|", "\\|") for x in cells) + " |")
    return head + "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# Figures
