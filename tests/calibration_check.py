#!/usr/bin/python3
"""Checks a parameter study's report (scripts/study_report/calibration.py) on
made-up numbers whose answer is known, and granflow.load's until on a
committed summary.

  calibration_check.py STUDY_DIR      (results/paper-B5)

- judge(): a target met when the 95% interval reaches within the tolerance
  (or beyond a bound), the distance beyond it in tolerances otherwise;
- rank_sets(): three made-up sets whose values put them in a known order
  (most targets met first, then the smaller sum of squared distances), a
  set without the judged case left out, a missing metric counted last;
- sharpness(): the sets meeting a target and the separation of the two
  closest in their half-widths;
- varied_parameters(): the scene fields that differ between the sets, read
  from the scenes (numbers only, the seed left out);
- until: the committed no-insert run read to t = 375 has the frames,
  observables, escapes and windows up to 375 and no later.
"""
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "scripts"))
sys.path.insert(0, os.path.join(HERE, "..", "client", "python"))

from study_report.calibration import (judge, rank_sets, sharpness,  # noqa: E402
                                      varied_parameters)
from study_report.cases import Value  # noqa: E402

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print(f"FAILED: {what}", file=sys.stderr)


class FakeCase:
    def __init__(self, set_name, key="no-insert", seed=1, scene=None):
        self.set, self.key, self.seed = set_name, key, seed
        self.scene = scene or {}

    def __hash__(self):
        return hash((self.set, self.key, self.seed))


def law_scene(mu, e=None, seed=1):
    law = {"k_n": 2e5, "mu": mu}
    if e is not None:
        law["restitution"] = e
    return {"name": f"s{mu}", "contacts": {"default_law": {"linear": law}},
            "channel": {"seed": seed, "depth": 5}}


def main():
    study_dir = sys.argv[1]
    t_target = {"metric": "theta", "target": 12.0, "tolerance": 2.0}
    t_below = {"metric": "share", "below": 0.05, "tolerance": 0.05}
    t_above = {"metric": "contrast", "above": 0.0, "tolerance": 0.1}

    # judge: within tolerance + interval, bounds, and distances in tolerances.
    check(judge(Value(13.5, 0.1), t_target) == (True, 0.0), "13.5 +- 0.1 is within 12 +- 2")
    met, d = judge(Value(16.0, 1.0), t_target)
    check(not met and abs(d - 0.5) < 1e-12, f"16 +- 1 against 12 +- 2: distance 0.5, got {d}")
    check(judge(Value(15.0, math.nan), t_target)[1] == 0.5, "no interval: the value itself")
    met, d = judge(Value(0.2, 0.05), t_below)
    check(not met and abs(d - 2.0) < 1e-12, f"0.2 +- 0.05 against < 0.05: distance 2, got {d}")
    check(judge(Value(0.08, 0.04), t_below)[0], "0.08 +- 0.04 reaches below 0.05")
    check(judge(Value(-0.05, 0.1), t_above)[0], "-0.05 +- 0.1 reaches above 0")
    check(judge(Value(math.nan), t_target) == (False, math.inf), "NaN: not met, infinitely far")

    # rank_sets: A meets all three, B two (theta far), C two but closer, D's
    # case is of another key, E lacks a metric.
    targets = [t_target, t_below, t_above]
    values = {"A": (12.5, 0.01, 0.3), "B": (30.0, 0.01, 0.3), "C": (16.5, 0.01, 0.3),
              "E": (12.0, math.nan, 0.3)}
    cases, metrics = [], {}
    for s, (theta, share, contrast) in values.items():
        c = FakeCase(s, scene=law_scene(0.5 if s != "C" else 0.3, e=0.7 if s == "B" else None))
        cases.append(c)
        metrics[c] = {"theta": Value(theta, 0.5), "share": Value(share, 0.005),
                      "contrast": Value(contrast, 0.05)}
    metrics[cases[-1]]["share"] = Value(math.nan)
    other = FakeCase("D", key="two-inserts-L15")
    cases.append(other)
    metrics[other] = {"theta": Value(12.0, 0.1)}
    ranked = rank_sets(cases, metrics, "no-insert", targets)
    order = [r["set"] for r in ranked]
    check(order == ["A", "C", "B", "E"], f"rank order: {order}")
    check([r["met"] for r in ranked] == [3, 2, 2, 2], f"met counts: {[r['met'] for r in ranked]}")
    # C: theta 16.5 +- 0.5 is 2 beyond its tolerance, distance 1; B: 30 +- 0.5, distance 7.75.
    check(abs(ranked[1]["score"] - 1.0) < 1e-12 and abs(ranked[2]["score"] - 7.75 ** 2) < 1e-9,
          f"scores: {[r['score'] for r in ranked]}")
    meeting, sep = sharpness(ranked, 0)
    check(meeting == ["A", "E"], f"sets meeting theta: {meeting}")
    check(abs(sep - 0.5 / math.hypot(0.5, 0.5)) < 1e-12, f"theta separation of A and E: {sep}")

    # varied_parameters: mu differs (A, B, E 0.5, C 0.3); restitution only in B (one set: no plot).
    varied = varied_parameters(cases, "no-insert")
    check(list(varied) == ["contacts.default_law.linear.mu"], f"varied: {varied}")
    check(varied["contacts.default_law.linear.mu"] == {"A": 0.5, "B": 0.5, "C": 0.3, "E": 0.5},
          f"mu per set: {varied}")

    # until on the committed no-insert run (t = 0 to 600, windows of 125).
    import granflow
    path = os.path.join(study_dir, "no-insert-seed-1.summary.h5")
    whole, cut = granflow.load(path), granflow.load(path, until=375)
    check(float(whole.fields["time"][-1]) > 599 and float(cut.fields["time"][-1]) == 375.0,
          f"frames up to 375: {float(cut.fields['time'][-1])}")
    check(len(cut.fields["time"]) == sum(t <= 375 + 1e-6 for t in whole.fields["time"].values),
          "every frame up to 375 is kept")
    check(float(cut.averages["t_last"][-1]) <= 375 and cut.averages.sizes["window"] == 3,
          f"windows closed by 375: {cut.averages['t_last'].values}")
    check(cut.observables.index[-1] == 375.0 and cut.series("discharged_mass").index[-1] == 375.0,
          "observables up to 375")
    check(len(cut.escapes) > 0 and cut.escapes["time"].max() <= 375.0
          and whole.escapes["time"].max() > 375.0, "escapes up to 375")
    if failures:
        print(f"calibration_check: {len(failures)} failures", file=sys.stderr)
        return 1
    print("calibration_check: judge, rank, sharpness, varied fields and until as they must be")
    return 0


if __name__ == "__main__":
    sys.exit(main())
