#!/usr/bin/python3
"""The study report of a partial run at another depth, end to end.

  study_depth_check.py GRANFLOW_ENGINE WORKDIR

A small channel run whole at depth 3 is the reference study; the same channel
at depth 6 is stopped (SIGSTOP, then SIGKILL) after its engine's checkpoint at
t = 0.74, before its first averaging window (t = 1) closes, and its partial
summary (--partial-summary) is the study. scripts/study.py --reference draws
the depth table from the frames alone, says that the paper's table waits for
a window, and draws the depth figure; resumed past t = 1 and stopped again,
the same run gets the paper's table, its window [0, 1] and the cut span
(the reference's second window, to the last frame at t = 1.4) in the depth table, whose exit-region number is the mean of the
frames in it. Exit status 0 when all hold, 1 naming the first that does not.
"""
import json
import math
import os
import shutil
import signal
import subprocess
import sys

import h5py
import numpy as np

here = os.path.dirname(os.path.abspath(__file__))
study = os.path.join(here, "..", "scripts", "study.py")


def scene(depth, grains):
    return {"name": f"depth-{depth}", "gravity": {"y": -1},
            "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
            "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
            "run": {"time_step": 0.001, "duration": 3.0, "output_interval": 0.1},
            "channel": {"width": 10, "height": 16, "depth": depth, "slot_width": 3,
                        "counts": [{"species": "large", "count": str(grains)},
                                   {"species": "small", "count": str(grains)}],
                        "seed": "3", "settle_kinetic_energy": 1e6, "settle_check_interval": 0.01},
            "measure": {"fields": {"bin_size": 2}, "averages": {"window": 1.0}, "exit": {},
                        "free_surface": {}, "escapes": {}, "bed": {}}}


def fail(what):
    print(f"study_depth_check: FAILED: {what}", file=sys.stderr)
    sys.exit(1)


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if r.returncode != 0:
        fail(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    return r


def stopped_at(engine, args, step):
    """Runs the engine until it stops itself after `step`, then kills it."""
    p = subprocess.Popen([engine, *args, "--debug-stop-at-step", str(step)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status = os.waitpid(p.pid, os.WUNTRACED)
    if not os.WIFSTOPPED(status):
        fail(f"the engine did not stop at step {step} (status {status})")
    p.kill()
    p.wait()


def manifest(directory, name, state, summary, partial):
    entry = {"name": summary}
    if partial:
        entry["partial"] = True
    with open(os.path.join(directory, "study.json"), "w") as f:
        json.dump({"study": name, "jobs": [{"key": "channel", "seed": 1, "state": state,
                                            "summary": entry}]}, f)


def report(study_dir, ref_dir):
    out = subprocess.run([sys.executable, study, study_dir, "--reference", ref_dir, "--steady-from", "0"],
                         capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
    if out.returncode != 0:
        fail(f"study.py {study_dir}: exit {out.returncode}\n{out.stderr[-3000:]}")
    with open(os.path.join(study_dir, "table.md")) as f:
        return f.read()


def main():
    engine, work = sys.argv[1], sys.argv[2]
    shutil.rmtree(work, ignore_errors=True)
    ref, deep = os.path.join(work, "ref"), os.path.join(work, "deep")
    os.makedirs(ref)
    os.makedirs(deep)
    for path, s in ((os.path.join(work, "a.json"), scene(3, 100)), (os.path.join(work, "b.json"), scene(6, 200))):
        with open(path, "w") as f:
            json.dump(s, f)

    run([engine, "run", os.path.join(work, "a.json"), "-o", os.path.join(work, "a.h5"), "--threads", "1"])
    run([engine, "summary", os.path.join(work, "a.h5"), "-o", os.path.join(ref, "channel-seed-1.summary.h5")])
    manifest(ref, "ref", "SUCCEEDED", "channel-seed-1.summary.h5", False)

    partial = os.path.join(deep, "channel-seed-1.summary.h5")
    args = ["run", os.path.join(work, "b.json"), "-o", os.path.join(work, "b.h5"), "--threads", "1",
            "--checkpoint", os.path.join(work, "b.ckpt"), "--checkpoint-interval", "0.25",
            "--partial-summary", partial]
    stopped_at(engine, args, 900)  # the last checkpoint at step 750: flow t 0.74
    manifest(deep, "deep", "RUNNING", "channel-seed-1.summary.h5", True)
    with h5py.File(partial, "r") as f:
        reach = f["observables/discharged_mass/time"][-1]
        windows = f["fields_average/count_large/mean"].shape[0] if "fields_average/count_large" in f else 0
    if not (0.5 < reach < 1.0 and windows == 0):
        fail(f"the partial summary reaches t = {reach} with {windows} windows")
    table = report(deep, ref)
    if "no case has closed an averaging window yet" not in table:
        fail(f"no window yet, and the table does not say so:\n{table[:1500]}")
    if f"| [0, {reach:g}] | (n_l - n_s) in the exit region |" not in table:
        fail(f"the depth table lacks the span [0, {reach:g}]:\n{table}")
    if not os.path.getsize(os.path.join(deep, "figures", "depth_series.png")) > 5000:
        fail("no depth_series.png")

    stopped_at(engine, args + ["--resume"], 1600)  # the last checkpoint at step 1500: t 1.49
    table = report(deep, ref)
    with h5py.File(partial, "r") as f:
        reach = f["observables/discharged_mass/time"][-1]
        t, y = f["observables/exit_difference/time"][()], f["observables/exit_difference/value"][()]
    if "| flowing solids fraction (channel (to t = " not in table or "channel is partial" not in table:
        fail(f"one window closed: no paper's table, or it does not say partial:\n{table[:1500]}")
    with h5py.File(os.path.join(ref, "channel-seed-1.summary.h5"), "r") as f:
        t0 = f["fields_average/count_large/t_first"][1]  # the reference's second window
    row = [line for line in table.splitlines()
           if line.startswith(f"| [{t0:g}, {reach:g}] | (n_l - n_s) in the exit region |")]
    if not row:
        fail(f"the depth table lacks the cut span [{t0:g}, {reach:g}]:\n{table}")
    inside = (t >= t0 - 1e-9) & (t <= reach + 1e-9)
    value = float(row[0].split("|")[4].split("±")[0])
    if not math.isclose(value, np.mean(y[inside]), rel_tol=1e-2, abs_tol=1e-3):
        fail(f"the cut span's exit region {value}, the frames' mean {np.mean(y[inside])}")
    print(f"study_depth_check: a partial run at depth 6 against depth 3: frames only to t = 0.74, "
          f"then the paper's table and the span [{t0:g}, {reach:g}] (exit region {value})")


if __name__ == "__main__":
    main()
