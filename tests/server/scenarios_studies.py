"""Studies (the presets, parameter sets), partial summaries of running jobs, and the
settled-bed cache."""
import argparse
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import h5py
import numpy as np

from harness import QUICK, Server, check, long_scene  # noqa: F401


def study(t):
    """A study of two tiny channels through the real server and client: the
    server killed (kill -9) while the study's second job runs, the study
    submitted again after each restart, no duplicate job; watched to the
    end, fetched (summaries), fetched again (kept), and the report built from
    what was fetched by scripts/study.py."""
    a = json.loads(json.dumps(QUICK))
    a["name"] = "tiny-a"
    b = long_scene(30.0)
    b["name"] = "tiny-b"
    paths = [t.scene_file("tiny-a.json", a), t.scene_file("tiny-b.json", b)]
    data = os.path.join(t.dir, "data")
    s = Server(t, data, "--checkpoint-interval", "2")

    def submit(server, *scenes, expect=0):
        args = ["study", "submit", "tiny", "--average-window", "2"]
        for p in scenes:
            args += ["--scene", p]
        return t.client(server, *args, expect=expect)[0]

    def jobs(server):
        out, _ = t.client(server, "list", "--all")
        return [line.split()[0] for line in out.splitlines()[1:] if "study tiny:" in line]

    # As if the first submit had been cut short after its first job.
    out = submit(s, paths[0])
    check("tiny-a seed 3: " in out and "(submitted)" in out, f"first submit: {out}")
    out = submit(s, *paths)
    check(out.count("(already submitted)") == 1 and out.count("(submitted)") == 1,
          f"second submit should add tiny-b only: {out}")
    ids = jobs(s)
    check(len(ids) == 2, f"jobs after two submits: {ids}")
    job_b = [line.split()[3] for line in out.splitlines() if line.startswith("tiny-b")][0]
    ckpt = os.path.join(data, "jobs", job_b, "checkpoint.bin")
    t.wait_state(s, job_b, {"RUNNING"}, timeout=120,
                 also=lambda j: os.path.exists(ckpt) and j.get("progress", {}).get("phase") == "flow"
                 and float(j["progress"].get("time", 0)) > 4)
    # As far as it got: tiny-b's summary so far, marked partial (exit 1: not all succeeded).
    so_far = os.path.join(t.dir, "so-far")
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", so_far, "--partial", expect=1)
    partial_entry = [j for j in json.load(open(os.path.join(so_far, "study.json")))["jobs"]
                     if j["key"] == "tiny-b"][0]
    check(partial_entry["state"] == "RUNNING" and partial_entry["summary"]
          and partial_entry["summary"].get("partial") is True, f"--partial: {partial_entry}")
    check(f"{partial_entry['summary']['name']}: RUNNING, so far: " in out, f"--partial: {out}")
    s.stop(signal.SIGKILL)

    s = Server(t, data, "--checkpoint-interval", "2")
    out = submit(s, *paths)
    check(out.count("(already submitted)") == 2, f"submit after the kill: {out}")
    # Other settings under the same study name are refused, naming the study.
    _, err = t.client(s, "study", "submit", "tiny", "--scene", paths[0], "--average-window", "3",
                      expect=5)
    check("request_id:" in err and "study 'tiny' was submitted before with other settings" in err,
          f"changed settings: {err}")
    check(sorted(jobs(s)) == sorted(ids), f"jobs after the restart: {jobs(s)}, before {ids}")

    out, _ = t.client(s, "study", "watch", "tiny", timeout=300)
    check("study tiny: 2 of 2 succeeded" in out, f"watch: {out[-500:]}")
    check(int(t.job(s, job_b).get("attempts", 0)) == 2, "tiny-b did not resume after the kill")
    status, _ = t.client(s, "study", "status", "tiny")
    check(status.count("SUCCEEDED") == 2, f"status: {status}")

    fetched = os.path.join(t.dir, "fetched")
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched)
    manifest = json.load(open(os.path.join(fetched, "study.json")))
    check(len(manifest["jobs"]) == 2 and all(j["summary"] for j in manifest["jobs"]),
          f"study.json: {manifest}")
    for j in manifest["jobs"]:
        with h5py.File(os.path.join(fetched, j["summary"]["name"]), "r") as f:
            check("fields" in f and "fields_average" in f and "observables" in f,
                  f"{j['summary']['name']}: not a summary")
            check("particles/all/position" not in f, f"{j['summary']['name']} holds particle frames")
            # Per frame the grain counts only (what the report reads), every average.
            check(sorted(f["fields"]) == ["count_large", "count_small"]
                  and "ux" in f["fields_average"], f"{j['summary']['name']}: per-frame fields "
                  f"{sorted(f['fields'])}, averages {sorted(f['fields_average'])}")
        check(j["summary"].get("frame_fields") == ["count_large", "count_small"],
              f"study.json does not record the summary's fields: {j['summary']}")
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched)
    check(out.count(": kept (") == 2, f"second fetch should keep both: {out}")
    # Other per-frame fields asked for: fetched again, then kept.
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched, "--frame-fields", "all")
    check(out.count(": kept (") == 0, f"summaries of all fields should be fetched again: {out}")
    with h5py.File(os.path.join(fetched, manifest["jobs"][0]["summary"]["name"]), "r") as f:
        check("ux" in f["fields"], f"--frame-fields all: per-frame fields {sorted(f['fields'])}")
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched, "--frame-fields", "all")
    check(out.count(": kept (") == 2, f"a second fetch of all fields should keep both: {out}")
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched)
    check(out.count(": kept (") == 0, f"back to the counts: both fetched again: {out}")
    # A damaged local copy is fetched again.
    damaged = os.path.join(fetched, manifest["jobs"][0]["summary"]["name"])
    with open(damaged, "r+b") as f:
        f.seek(100)
        f.write(b"\0" * 8)
    out, _ = t.client(s, "study", "fetch", "tiny", "-o", fetched)
    check(out.count(": kept (") == 1, f"a damaged summary should be fetched again: {out}")
    s.stop()

    report = subprocess.run([sys.executable, t.study_script, fetched, "--steady-from", "0"],
                            capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, MPLBACKEND="Agg"))
    check(report.returncode == 0, f"study.py exited {report.returncode}: {report.stderr[-3000:]}")
    for name in ("nl_maps", "streamlines", "velocity_profiles", "shear_temperature",
                 "temperature_midplane", "exit_difference", "free_surface_angle", "discharge"):
        path = os.path.join(fetched, "figures", name + ".png")
        check(os.path.getsize(path) > 5000, f"{path} missing or empty")
    table = open(os.path.join(fetched, "table.md")).read()
    check("| flowing solids fraction (tiny-a)" in table and "tiny-b" in table, f"table: {table}")
    metrics = json.load(open(os.path.join(fetched, "metrics.json")))
    check(sorted(m["key"] for m in metrics) == ["tiny-a", "tiny-b"], f"metrics: {metrics}")
    # The report of the partial fetch: tiny-b as far as it got, and said so.
    report = subprocess.run([sys.executable, t.study_script, so_far, "--steady-from", "0",
                             "--reference", fetched], capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, MPLBACKEND="Agg"))
    check(report.returncode == 0, f"study.py (partial) exited {report.returncode}: {report.stderr[-3000:]}")
    table = open(os.path.join(so_far, "table.md")).read()
    check("tiny-b is partial: its job had not ended" in table, f"partial table: {table[:2000]}")
    partial_metrics = [m for m in json.load(open(os.path.join(so_far, "metrics.json"))) if m["key"] == "tiny-b"]
    check(partial_metrics and partial_metrics[0]["partial"] and 4 <= partial_metrics[0]["reach"] < 30,
          f"partial metrics: {partial_metrics}")
    print(f"study: 2 jobs, submitted 3 times around a kill -9 (no duplicate), watched, fetched "
          f"and reported ({len(table.splitlines())} table lines)")


def parameter_study(t):
    """A parameter study of two tiny sets (--vary over the friction) through
    the real server and client: a path that names no field and a value out of
    its bounds refused at submit, naming them, with nothing submitted; the
    server killed (kill -9) while the first set runs and the study submitted
    again with no duplicate; watched, fetched and reported set by set, ranked
    against targets, the varied field read from the runs' own scenes."""
    scene = long_scene(12.0)
    scene["name"] = "tiny"
    path = t.scene_file("tiny.json", scene)
    data = os.path.join(t.dir, "data")
    s = Server(t, data, "--checkpoint-interval", "2", "--max-concurrent", "1")
    law = "contacts.default_law.linear"

    def submit(server, *extra, expect=0):
        return t.client(server, "study", "submit", "cal", "--scene", path, "--average-window", "4",
                        "--vary", f"{law}.mu=0.3,0.6", *extra, expect=expect)

    def jobs(server):
        out, _ = t.client(server, "list", "--all")
        return [line.split()[0] for line in out.splitlines()[1:] if "study cal:" in line]

    # Refused before anything is queued: every member is checked first.
    _, err = submit(s, "--set", f"{law}.restitutio=0.7", expect=5)
    check("settings[0] (contacts.default_law.linear.restitutio): no field 'restitutio'" in err,
          f"a misspelt path: {err}")
    _, err = submit(s, "--vary", f"{law}.k_n=2000,-1", expect=5)
    check("scene.contacts.default_law.linear.k_n: -1 must be > 0" in err and "tiny@mu-0.3_k_n--1 seed 3" in err,
          f"an out-of-bounds value: {err}")
    _, err = submit(s, "--set", "run.time_step=0.5", expect=5)
    check("exceeds the guard's limit" in err, f"a set that breaks the guard: {err}")
    check(jobs(s) == [], f"refused studies left jobs: {jobs(s)}")

    out, _ = submit(s)
    check("tiny@mu-0.3 seed 3: " in out and "tiny@mu-0.6 seed 3: " in out
          and out.count("(submitted)") == 2, f"first submit: {out}")
    ids = jobs(s)
    first = [line.split()[3] for line in out.splitlines() if line.startswith("tiny@mu-0.3")][0]
    t.wait_state(s, first, {"RUNNING"}, timeout=120,
                 also=lambda j: j.get("progress", {}).get("phase") == "flow"
                 and float(j["progress"].get("time", 0)) > 3)
    s.stop(signal.SIGKILL)
    s = Server(t, data, "--checkpoint-interval", "2", "--max-concurrent", "1")
    out, _ = submit(s)
    check(out.count("(already submitted)") == 2, f"submit after the kill: {out}")
    check(sorted(jobs(s)) == sorted(ids), f"jobs after the restart: {jobs(s)}, before {ids}")
    # The same set with another value under the same name is another request.
    _, err = submit(s, "--set", "run.output_interval=2", expect=5)
    check("study 'cal' was submitted before with other settings" in err, f"changed settings: {err}")
    out, _ = t.client(s, "study", "watch", "cal", timeout=300)
    check("study cal: 2 of 2 succeeded" in out, f"watch: {out[-500:]}")
    fetched = os.path.join(t.dir, "fetched")
    t.client(s, "study", "fetch", "cal", "-o", fetched)
    s.stop()
    manifest = json.load(open(os.path.join(fetched, "study.json")))
    check(sorted((j["key"], j.get("set")) for j in manifest["jobs"])
          == [("tiny", "mu-0.3"), ("tiny", "mu-0.6")], f"study.json: {manifest['jobs']}")
    for j in manifest["jobs"]:
        with h5py.File(os.path.join(fetched, j["summary"]["name"]), "r") as f:
            ran = json.loads(f["parameters/scene"][()])
        check(ran["contacts"]["default_law"]["linear"]["mu"] == float(j["set"][3:]),
              f"{j['set']} ran with {ran['contacts']['default_law']['linear']}")
    targets = os.path.join(t.dir, "targets.json")
    with open(targets, "w") as f:
        json.dump({"case": "tiny", "targets": [
            {"name": "solids fraction", "metric": "solids_fraction_bed", "target": 0.6, "tolerance": 0.1},
            {"name": "discharge", "metric": "discharge_rate", "above": 0.0, "tolerance": 1.0}]}, f)
    report = subprocess.run([sys.executable, t.study_script, fetched, "--steady-from", "0",
                             "--targets", targets], capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, MPLBACKEND="Agg"))
    check(report.returncode == 0, f"study.py exited {report.returncode}: {report.stderr[-3000:]}")
    cal = json.load(open(os.path.join(fetched, "calibration.json")))
    check(sorted(r["set"] for r in cal["ranking"]) == ["mu-0.3", "mu-0.6"], f"ranking: {cal['ranking']}")
    check(cal["varied"] == {f"{law}.mu": {"mu-0.3": 0.3, "mu-0.6": 0.6}}, f"varied: {cal['varied']}")
    check(os.path.getsize(os.path.join(fetched, "figures", "calibration.png")) > 5000, "no calibration.png")
    table = open(os.path.join(fetched, "table.md")).read()
    check("Parameter study `cal`: 2 sets (`mu-0.3`, `mu-0.6`)" in table
          and "### Set `mu-0.6`" in table, f"table: {table[:1500]}")
    print(f"parameter_study: 2 sets, 3 refusals with nothing submitted, resubmitted around a "
          f"kill -9 with no duplicate, reported and ranked ({len(table.splitlines())} table lines)")


def partial_summary(t):
    """A long run's summary as far as it got (FetchResult partial): none for a
    queued job, the frames up to the last checkpoint for a running one (the
    same numbers as the finished result's first frames), refused without
    --partial, and the whole summary once the job has succeeded, its partial
    file gone from the server."""
    s = Server(t, os.path.join(t.dir, "data"), "--checkpoint-interval", "2", "--max-concurrent", "1")
    job = t.submit(s, t.scene_file("long.json", long_scene(40.0)))
    queued = t.submit(s, t.scene_file("quick.json", QUICK))
    part = os.path.join(t.dir, "part.h5")
    _, err = t.client(s, "fetch", queued, "-o", part, "--file", "summary", "--partial", expect=7)
    check(f"job {queued} is queued and has no summary so far" in err, f"a queued job: {err}")
    check(not os.path.exists(part), "a refused fetch left a file")
    t.wait_state(s, job, {"RUNNING"}, also=lambda j: j.get("progress", {}).get("phase") == "flow"
                 and float(j["progress"].get("time", 0)) > 5)
    _, err = t.client(s, "fetch", job, "-o", part, "--file", "summary", expect=7)
    check("only a succeeded job has a result (a summary so far: partial)" in err, f"running: {err}")
    _, err = t.client(s, "fetch", job, "-o", part, "--partial", expect=2)
    check("--partial: only with --file summary" in err, f"--partial of the h5 file: {err}")
    t.client(s, "fetch", job, "-o", part, "--file", "summary", "--partial")
    counts = os.path.join(t.dir, "part-counts.h5")
    t.client(s, "fetch", job, "-o", counts, "--file", "summary", "--partial", "--frame-fields",
             "count_large")
    job_dir = os.path.join(t.dir, "data", "jobs", job)
    check(not [n for n in os.listdir(job_dir) if n.endswith(".held") or "summary-fields" in n],
          f"a fetch of the counts so far left files in {os.listdir(job_dir)}")
    with h5py.File(part, "r") as f, h5py.File(counts, "r") as c:
        check("particles/all/position" not in f and "summary_of" in f.attrs, "not a summary")
        times = f["fields/count_large/time"][()]
        check(2 <= times[-1] < 40, f"the partial summary's frames end at t = {times[-1]}")
        check(sorted(c["fields"]) == ["count_large"], f"--frame-fields: {sorted(c['fields'])}")
        # Fetched later: a checkpoint since may have taken it further, never back.
        n = len(times)
        check(c["fields/count_large/value"].shape[0] >= n and np.array_equal(
            c["fields/count_large/value"][:n], f["fields/count_large/value"][()]),
              "the later partial summary of the counts does not begin with the earlier one's")
        early = {k: f[f"fields/{k}/value"][()] for k in ("count_large", "ux")}
    t.wait_state(s, job, {"SUCCEEDED"}, timeout=300)
    check(not os.path.exists(os.path.join(job_dir, "result.partial-summary.h5")),
          f"the partial summary outlived the run: {os.listdir(job_dir)}")
    whole = os.path.join(t.dir, "whole.h5")
    t.client(s, "fetch", job, "-o", whole, "--file", "summary")
    t.client(s, "fetch", job, "-o", part, "--file", "summary", "--partial")
    check(open(part, "rb").read() == open(whole, "rb").read(),
          "--partial of a succeeded job is not its summary")
    with h5py.File(whole, "r") as f:
        for k, v in early.items():
            later = f[f"fields/{k}/value"][: len(v)]
            check(np.array_equal(later, v, equal_nan=True),
                  f"{k}: the partial summary's {len(v)} frames differ from the result's")
        frames = f["fields/count_large/time"].shape[0]
    check(s.stop() == 0, "server did not exit 0 on SIGTERM")
    print(f"partial_summary: {len(times)} frames to t = {times[-1]:.1f} while running, "
          f"the same as the first of the result's {frames}")


def bed_cache(t):
    """The settled-bed cache: a scene with an insert settles its bed and
    stores it; the same scene without the insert (another preset of the same
    depth and seed) reuses it, and `granflow get` says which did what; the
    reusing job's result is, bit for bit, that of the job settling its own bed
    on a server without the cache."""
    with_insert = long_scene(4.0)
    with_insert["name"] = "insert"
    with_insert["channel"].update({"settle_kinetic_energy": 2e-3, "settle_check_interval": 0.25,
                                   "inserts": [{"x": 8, "height": 6, "diameter": 4}]})
    plain = json.loads(json.dumps(with_insert))
    plain["name"] = "plain"
    plain["channel"].pop("inserts")
    paths = [t.scene_file("insert.json", with_insert), t.scene_file("plain.json", plain)]
    s = Server(t, os.path.join(t.dir, "data"), "--checkpoint-interval", "2")
    first = t.submit(s, paths[0])
    j1 = t.wait_state(s, first, {"SUCCEEDED"}, timeout=300)
    check(j1.get("bed", "").startswith("settled, cached as "), f"the first job's bed: {j1.get('bed')}")
    key = j1["bed"].rsplit(" ", 1)[1]
    check(os.path.exists(os.path.join(t.dir, "data", "beds", key + ".bed")), "no bed in the cache")
    second = t.submit(s, paths[1])
    j2 = t.wait_state(s, second, {"SUCCEEDED"}, timeout=300)
    check(j2.get("bed") == "reused " + key, f"the second job's bed: {j2.get('bed')}")
    out, _ = t.client(s, "get", second)
    check(f"reused {key}" in out, f"granflow get does not say the bed was reused:\n{out}")
    s.stop()
    # Two jobs of a new bed (another fill seed) at once: one settles it, the
    # other waits for it (the bed's lock) and reuses it.
    s = Server(t, os.path.join(t.dir, "data"), "--checkpoint-interval", "2", "--max-concurrent", "2")
    for scene in (with_insert, plain):
        scene["channel"]["seed"] = "4"
    both = [t.submit(s, t.scene_file(f"seed4-{i}.json", sc)) for i, sc in enumerate((with_insert, plain))]
    beds = sorted(t.wait_state(s, j, {"SUCCEEDED"}, timeout=300).get("bed", "") for j in both)
    check(len(beds) == 2 and beds[0].startswith("reused ") and beds[1].startswith("settled, cached as ")
          and beds[0].split()[-1] == beds[1].split()[-1] != key, f"two jobs of one new bed at once: {beds}")
    s.stop()
    own = Server(t, os.path.join(t.dir, "own"), "--checkpoint-interval", "2", "--bed-cache-bytes", "0")
    third = t.submit(own, paths[1])
    j3 = t.wait_state(own, third, {"SUCCEEDED"}, timeout=300)
    check(not j3.get("bed"), f"a server without the cache reported a bed: {j3.get('bed')}")
    check(j3["result_sha256"] == j2["result_sha256"],
          f"the reusing job's result {j2['result_sha256'][:12]} differs from a job settling its own "
          f"bed {j3['result_sha256'][:12]}")
    own.stop()
    print(f"bed_cache: bed {key[:12]} settled once, reused, result sha256 as a job settling its own")


SCENARIOS = (study, parameter_study, partial_summary, bed_cache)
