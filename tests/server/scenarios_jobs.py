"""The jobs' life: submit, watch and fetch, snapshots, watchers, cancel, refused requests,
a server killed and restarted, an engine that crashes or goes bad, SIGTERM and resume,
the suggested time step."""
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

from harness import (  # noqa: F401
    Failure,
    QUICK,
    Server,
    check,
    file_digests,
    h5_datasets,
    long_scene,
    parse_events)


# ---------------------------------------------------------------------------

def submit_watch_fetch(t):
    s = Server(t, os.path.join(t.dir, "data"))
    for service in ([], ["--service", "granflow.v1.Granflow"]):
        out, _ = t.client(s, "health", *service)
        check(out.strip() == "SERVING", f"health {service}: {out!r}")
    scene = t.scene_file("quick.json", QUICK)
    job = t.submit(s, scene, "--snapshot-fields", "solids_fraction,ux", "--label", "e2e")
    events = t.watch_events(s, job)
    kinds = [e["kind"] for e in events]
    check(kinds[0] == "job", f"the first event is {kinds[0]}, not the job's state")
    check("progress" in kinds, "no progress event arrived")
    check("snapshot" in kinds, "no snapshot event arrived")
    check(events[-1]["kind"] == "job" and events[-1].get("state", "").lower() == "succeeded",
          f"the last event is {events[-1]['line']}")
    seqs = [e["seq"] for e in events[1:]]
    check(seqs == sorted(seqs) and len(set(seqs)) == len(seqs), f"sequence numbers {seqs}")
    out = os.path.join(t.dir, "result.h5")
    t.client(s, "fetch", job, "-o", out)
    j = t.job(s, job)
    check(os.path.getsize(out) == int(j["resultBytes"] if "resultBytes" in j else j["result_bytes"]),
          "fetched size differs from the job's result_bytes")
    with h5py.File(out, "r") as f:
        check("fields" in f and "solids_fraction" in f["fields"], "the file holds no fields")
        frames = f["fields/solids_fraction/value"].shape[0]
        check(frames == 11, f"{frames} field frames, expected 11 (t = 0, 0.1, ..., 1)")
        check("particles" in f and "h5md" in f, "not an H5MD file")
    # A summary of two per-frame fields: only they per frame, every average,
    # made for the fetch and not left on the server.
    some = os.path.join(t.dir, "some.summary.h5")
    t.client(s, "fetch", job, "-o", some, "--file", "summary", "--frame-fields",
             "ux,solids_fraction,ux")
    with h5py.File(some, "r") as f, h5py.File(out, "r") as r:
        per_frame = sorted(k for k in f["fields"] if isinstance(f["fields"][k], h5py.Group))
        check(per_frame == ["solids_fraction", "ux"], f"per-frame fields of the summary: {per_frame}")
        check(np.array_equal(f["fields/ux/value"][()], r["fields/ux/value"][()], equal_nan=True),
              "the summary's ux differs from the result's")
        check(sorted(f["fields_average"]) == sorted(r["fields_average"]),
              "the summary lost window averages")
        check("particles/all/position" not in f, "the summary holds particle frames")
    job_dir = os.path.join(t.dir, "data", "jobs", job)
    check(not [n for n in os.listdir(job_dir) if n.startswith("result.summary-fields")],
          f"a per-fetch summary was left in {os.listdir(job_dir)}")
    # The engine ran on the job's threads (the server's --threads-per-job 1),
    # not on every core.
    with open(os.path.join(job_dir, "engine.log")) as f:
        engine_log = f.read()
    check(", 1 threads" in engine_log and ", 2 threads" not in engine_log,
          f"the engine's threads: {[l for l in engine_log.splitlines() if 'threads' in l]}")
    for flags, code, says in ((["--file", "summary", "--frame-fields", "ux,nope"], 5,
                               "frame_fields[1]: unknown field 'nope'"),
                              (["--frame-fields", "ux"], 2, "--frame-fields: only with --file summary")):
        _, err = t.client(s, "fetch", job, "-o", os.path.join(t.dir, "refused.h5"), *flags,
                          expect=code)
        check(says in err, f"fetch {flags}: {err}")
    # A result without binned fields: the engine's refusal, as INVALID_ARGUMENT.
    bare = json.loads(json.dumps(QUICK))
    bare["measure"] = {"exit": {}}
    bare_job = t.submit(s, t.scene_file("bare.json", bare))
    t.wait_state(s, bare_job, {"SUCCEEDED"})
    _, err = t.client(s, "fetch", bare_job, "-o", os.path.join(t.dir, "refused.h5"), "--file",
                      "summary", "--frame-fields", "ux", expect=5)
    check("INVALID_ARGUMENT" in err and f"frame_fields: job {bare_job}: the result has no "
          "per-frame field 'ux' (it has no /fields)" in err,
          f"a summary of fields the result lacks: {err}")
    check(not os.path.exists(os.path.join(t.dir, "refused.h5")), "a refused fetch left a file")
    listed, _ = t.client(s, "list")
    check(job in listed, f"list does not show {job}:\n{listed}")
    check(t.client(s, "list", "--state", "queued")[0].count(job) == 0, "list --state queued shows a succeeded job")
    check(s.stop() == 0, "server did not exit 0 on SIGTERM")
    print(f"submit_watch_fetch: {len(events)} events ({kinds.count('progress')} progress, "
          f"{kinds.count('snapshot')} snapshot parts); fetched {os.path.getsize(out)} bytes, "
          f"{frames} frames of fields")


def big_snapshot(t):
    """Snapshots over gRPC's 4 MiB receive limit arrive in parts and reassemble."""
    s = Server(t, os.path.join(t.dir, "data"))
    scene = json.loads(json.dumps(QUICK))
    scene["run"].update({"duration": 0.2, "output_interval": 0.1})
    # Bins of 0.03 over 8 x 12: 267 x 400 bins, 0.85 MB per field; five fields
    # make 4.3 MB a frame.
    fields = ["solids_fraction", "ux", "uy", "fraction_large", "T"]
    job = t.submit(s, t.scene_file("fine.json", scene), "--bin-size", "0.03",
                   "--snapshot-fields", ",".join(fields))
    snap_dir = os.path.join(t.dir, "snapshots")
    out, _ = t.client(s, "watch", job, "--events", "--snapshot-dir", snap_dir)
    parts = [e for e in parse_events(out) if e["kind"] == "snapshot"]
    check(parts, "no snapshot parts")
    counts = {int(e["part"].split("/")[1]) for e in parts}
    check(min(counts) >= 5, f"a 4.3 MB snapshot came in {counts} parts (1 MiB each expected)")
    files = sorted(os.listdir(snap_dir))
    check(len([f for f in files if f.endswith(".json")]) == 3,
          f"expected 3 snapshots (t = 0, 0.1, 0.2), found {files}")
    s.stop()
    print(f"big_snapshot: 4.3 MB snapshots in {sorted(counts)} parts each, reassembled into "
          f"{len(files)} files in {snap_dir}")


def watchers(t):
    s = Server(t, os.path.join(t.dir, "data"))
    scene = t.scene_file("long.json", long_scene(40.0))
    job = t.submit(s, scene, "--snapshot-fields", "solids_fraction")
    cmd = [t.client_bin, "--server", s.address, "watch", job, "--events"]
    a = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    b = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    # The late watcher joins once the job has made progress.
    t.wait_state(s, job, {"RUNNING", "running"}, also=lambda j: float(
        j.get("progress", {}).get("time", 0)) > 5 and j.get("progress", {}).get("phase") == "flow")
    c = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    outs = [p.communicate(timeout=600)[0] for p in (a, b, c)]
    for p in (a, b, c):
        check(p.returncode == 0, f"a watcher exited {p.returncode}")
    ea, eb, ec = (parse_events(o) for o in outs)
    join = ec[0]["seq"]
    check(ec[0]["kind"] == "job", "the late watcher's first event is not the job's state")
    after = lambda ev, s0: [e["line"] for e in ev if e["seq"] > s0]
    # Two watchers from the start see the same events; the late one the same
    # from where it joined.
    common = max(ea[0]["seq"], eb[0]["seq"])
    check(after(ea, common) == after(eb, common), "the two early watchers saw different events")
    check(len(after(ec, join)) > 3, "the late watcher saw almost nothing")
    check(after(ea, join) == after(ec, join), "the late watcher saw different events from its join")
    check(ea[-1]["kind"] == "job" and ea[-1]["state"].lower() == "succeeded", "the job did not succeed")
    s.stop()
    print(f"watchers: early watchers {len(ea)} and {len(eb)} events, late watcher joined at "
          f"seq {join} and saw {len(ec) - 1} events, identical to the early ones from there")


def cancel(t):
    s = Server(t, os.path.join(t.dir, "data"), "--max-concurrent", "1")
    scene = t.scene_file("long.json", long_scene(1000.0))
    running = t.submit(s, scene, "--label", "to-cancel-running")
    queued = t.submit(s, scene, "--label", "to-cancel-queued")
    t.wait_state(s, running, {"RUNNING", "running"})
    check(t.job(s, queued)["state"].lower() == "queued", "second job not queued behind the first")
    t.client(s, "cancel", queued)
    check(t.job(s, queued)["state"].lower() == "cancelled", "cancelled queued job not CANCELLED")
    t.client(s, "cancel", running)
    j = t.wait_state(s, running, {"CANCELLED", "cancelled"}, timeout=30)
    check(not s.children(), f"engine processes left after cancel: {s.children()}")
    t.watch_events(s, running, expect=1)  # watching a cancelled job: exit 1
    _, err = t.client(s, "cancel", running, expect=7)
    check("FAILED_PRECONDITION" in err, f"second cancel: {err}")
    _, err = t.client(s, "fetch", running, "-o", os.path.join(t.dir, "x.h5"), expect=7)
    check(not os.path.exists(os.path.join(t.dir, "x.h5")), "fetch of a cancelled job left a file")
    s.stop()
    print(f"cancel: queued job cancelled at once, running job cancelled ({j.get('error')}); "
          f"a second cancel is FAILED_PRECONDITION")


def errors(t):
    s = Server(t, os.path.join(t.dir, "data"), "--max-concurrent", "1", "--max-queued", "1",
               "--max-grains", "50000")
    bad = json.loads(json.dumps(QUICK))
    bad["channel"]["depth"] = 1.0
    _, err = t.client(s, "submit", t.scene_file("bad.json", bad), expect=5)
    check("INVALID_ARGUMENT" in err and "channel.depth" in err, f"bad depth: {err}")
    _, err = t.client(s, "submit", "--preset", "no-such-preset", expect=5)
    check("INVALID_ARGUMENT" in err and "preset" in err, f"unknown preset: {err}")
    # Not a file: refused at once, never read to the end (/dev/zero) or waited on (a FIFO).
    fifo = os.path.join(t.dir, "scene.fifo")
    os.mkfifo(fifo)
    for path in ("/dev/zero", fifo, t.dir):
        _, err = t.client(s, "submit", path, expect=2, timeout=10)
        check("is not a regular file" in err, f"submit {path}: {err}")
    # What ends a line beyond ASCII is escaped in the log (U+2028, U+0085).
    label = "line\u2028break\u0085next"
    quick_job = t.submit(s, t.scene_file("labelled.json", QUICK), "--label", label)
    t.wait_state(s, quick_job, {"SUCCEEDED"})
    log = s.log_text()
    check("\\u2028" in log and "\\u0085" in log and "\u2028" not in log and "\u0085" not in log,
          "a label's U+2028 or U+0085 reached the log unescaped")
    _, err = t.client(s, "submit", "--preset", "no-insert", expect=6)  # 1e5 grains
    check("RESOURCE_EXHAUSTED" in err and "--max-grains" in err, f"over the grain limit: {err}")
    _, err = t.client(s, "submit", t.scene_file("q.json", QUICK), "--snapshot-fields", "nope",
                      expect=5)
    check("snapshot_fields[0]" in err, f"unknown field: {err}")
    _, err = t.client(s, "get", "j000000000000", expect=4)
    check("NOT_FOUND" in err and "j000000000000" in err, f"unknown job: {err}")
    _, err = t.client(s, "watch", "j000000000000", expect=4)
    # Idempotent submission: the same request id gives the same job; with a
    # different request it is refused.
    long_path = t.scene_file("long.json", long_scene(1000.0))
    first = t.submit(s, long_path, "--request-id", "req-1")
    again = t.submit(s, long_path, "--request-id", "req-1")
    check(first == again, f"a retried submit made a second job: {first} {again}")
    _, err = t.client(s, "submit", t.scene_file("q.json", QUICK), "--request-id", "req-1", expect=5)
    check("request_id" in err, f"reused request id: {err}")
    t.wait_state(s, first, {"RUNNING", "running"})
    t.submit(s, long_path)  # queued: the queue (1) is now full
    _, err = t.client(s, "submit", long_path, expect=6)
    check("RESOURCE_EXHAUSTED" in err and "queue" in err, f"full queue: {err}")
    # Nothing stored was lost: the jobs are all still there.
    listed, _ = t.client(s, "list")
    check(first in listed, "the first job disappeared")
    s.stop()
    print("errors: bad scene, unknown preset, unknown field -> INVALID_ARGUMENT with the field; "
          "unknown job -> NOT_FOUND; grain limit and full queue -> RESOURCE_EXHAUSTED; "
          "retried submit -> same job")


def kill_restart(t):
    scene = t.scene_file("long.json", long_scene(60.0))
    ref_server = Server(t, os.path.join(t.dir, "reference"), "--checkpoint-interval", "5")
    ref_job = t.submit(ref_server, scene)
    t.watch_events(ref_server, ref_job)
    ref_digests = file_digests(ref_server, t, ref_job, "reference")
    ref_server.stop()
    reference = os.path.join(t.dir, "reference.h5")
    data = os.path.join(t.dir, "data")
    s = Server(t, data, "--checkpoint-interval", "5")
    job = t.submit(s, scene)
    ckpt = os.path.join(data, "jobs", job, "checkpoint.bin")
    t.wait_state(s, job, {"RUNNING", "running"}, timeout=60,
                 also=lambda j: os.path.exists(ckpt) and j.get("progress", {}).get("phase") == "flow"
                 and float(j["progress"].get("time", 0)) > 12)
    engines = s.children()
    check(engines, "no engine process under the server")
    # A watcher across the kill: it watches again when the server is back
    # (same address) and must see every event once.
    watcher = subprocess.Popen([t.client_bin, "--server", s.address, "watch", job, "--events"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    address = s.address
    s.stop(signal.SIGKILL)
    time.sleep(0.5)
    alive = [p for p in engines if os.path.exists(f"/proc/{p}") and
             open(f"/proc/{p}/stat").read().split()[2] != "Z"]
    check(not alive, f"the engine outlived the killed server: {alive}")
    s = Server(t, data, "--checkpoint-interval", "5", "--listen", address)
    out, err = watcher.communicate(timeout=300)
    check(watcher.returncode == 0, f"the watcher across the kill exited {watcher.returncode}: {err}")
    seqs = [e["seq"] for e in parse_events(out)]
    check(seqs and seqs == list(range(seqs[0], seqs[0] + len(seqs))),
          f"the watcher's events across the kill are not each once, in order: {seqs}")
    check("watching again from event" in err, f"the watcher did not reconnect: {err}")
    events = t.watch_events(s, job)
    check(events[-1]["state"].lower() == "succeeded", f"resumed job ended {events[-1]['line']}")
    j = t.job(s, job)
    check(int(j.get("attempts", 0)) == 2, f"attempts {j.get('attempts')}, expected 2")
    digests = file_digests(s, t, job, "resumed")
    out = os.path.join(t.dir, "resumed.h5")
    s.stop()
    ref, res = h5_datasets(reference), h5_datasets(out)
    # Exact: the checkpoint holds the whole state and is taken at a neighbour
    # rebuild that the uninterrupted run makes at the same step, so the resumed
    # run repeats the same floating-point operations (same thread count, 1).
    compared = 0
    for name, value in ref.items():
        check(name in res, f"{name} missing in the resumed file")
        a, b = np.asarray(value), np.asarray(res[name])
        check(a.shape == b.shape, f"{name}: shape {b.shape} after the kill, {a.shape} without")
        if a.dtype.kind in "fc":
            if not np.array_equal(a, b, equal_nan=True):
                raise Failure(f"{name}: differs by up to {np.nanmax(np.abs(a - b))}")
        else:
            check(np.array_equal(a, b), f"{name}: differs")
        compared += 1
    # The files themselves: no object times in them, so the same data are the same bytes.
    for kind in ref_digests:
        check(digests[kind] == ref_digests[kind],
              f"{kind}: SHA-256 {digests[kind]} after the kill, {ref_digests[kind]} without")
    print(f"kill_restart: job {job} killed with the server (kill -9) in the flow, resumed "
          f"(attempt 2), {compared} datasets identical to the uninterrupted run, and the files "
          f"too (SHA-256 of result.h5 and both sidecars)")


def engine_crash(t):
    s = Server(t, os.path.join(t.dir, "data"))
    job = t.submit(s, t.scene_file("long.json", long_scene(1000.0)))
    t.wait_state(s, job, {"RUNNING", "running"}, also=lambda j: "progress" in j)
    engines = s.children()
    check(len(engines) == 1, f"engine processes: {engines}")
    os.kill(engines[0], signal.SIGSEGV)
    j = t.wait_state(s, job, {"FAILED", "failed"}, timeout=30)
    check("signal 11" in j.get("error", ""), f"error: {j.get('error')}")
    t.watch_events(s, job, expect=1)
    check(s.proc.poll() is None, "the server died with its engine")
    ok = t.submit(s, t.scene_file("quick.json", QUICK))
    t.watch_events(s, ok)
    s.stop()
    print(f"engine_crash: SIGSEGV in the engine failed job {job} ({j['error'].splitlines()[0]}); "
          "the server ran the next job")


def run_gone_bad(t):
    """A job whose run goes bad fails with the engine's diagnostic as its error.

    The quick channel at time_step 0.011 with time_step_fraction 1: the scene
    is valid (the guard admits up to 1 x its time scale 0.0122 of small-small
    contacts) but the step is 1.42 times the integrator's stability limit
    0.00777, so the contacts blow up in the flow's first second and the
    engine's health check stops the run at flow step 100 (exit code 3)."""
    s = Server(t, os.path.join(t.dir, "data"))
    scene = json.loads(json.dumps(QUICK))
    scene["name"] = "gone-bad"
    scene["run"].update({"time_step": 0.011, "time_step_fraction": 1, "duration": 20.0})
    job = t.submit(s, t.scene_file("bad.json", scene))
    j = t.wait_state(s, job, {"FAILED", "failed"}, timeout=60)
    error = j.get("error", "")
    check(error.startswith("the run went bad at step 100 "), f"error: {error}")
    check(any(q in error for q in ("): overlap: ", "): energy: ", "): non-finite: ")),
          f"no quantity named: {error}")
    check("grain" in error and "small-small" in error, f"grains, pair not named: {error}")
    check(error.endswith("(engine exit code 3)"), f"error: {error}")
    events = t.watch_events(s, job, expect=1)
    check(events and events[-1]["state"].lower() == "failed", f"last event: {events[-1:]}")
    ok = t.submit(s, t.scene_file("quick.json", QUICK))
    t.watch_events(s, ok)
    s.stop()
    print(f"run_gone_bad: job {job} failed with the engine's diagnostic ({error[:120]}...); "
          "the server ran the next job")


def sigterm_resume(t):
    data = os.path.join(t.dir, "data")
    s = Server(t, data, "--checkpoint-interval", "5", "--shutdown-deadline", "20")
    job = t.submit(s, t.scene_file("long.json", long_scene(40.0)))
    t.wait_state(s, job, {"RUNNING", "running"}, also=lambda j: j.get("progress", {}).get("phase") == "flow")
    t0 = time.time()
    code = s.stop(signal.SIGTERM)
    took = time.time() - t0
    check(code == 0, f"server exit {code} on SIGTERM")
    check(took < 20, f"shutdown took {took:.1f} s, over the 20 s deadline")
    check("checkpoint" in s.log_text(), "the log does not mention the checkpoint")
    s = Server(t, data, "--checkpoint-interval", "5")
    check(t.job(s, job)["state"].lower() in ("running", "succeeded"), "job not resumed")
    events = t.watch_events(s, job)
    check(events[-1]["state"].lower() == "succeeded", f"ended {events[-1]['line']}")
    check(int(t.job(s, job).get("attempts", 0)) == 2, "not resumed as a second attempt")
    s.stop()
    print(f"sigterm_resume: SIGTERM stopped the server in {took:.2f} s with the job checkpointed; "
          "after the restart it resumed and succeeded")


def suggest_dt(t):
    """SuggestTimeStep through the real client: the answer's fields, never above
    the guard's limit, monotone in the accuracy, and every bad input refused
    with INVALID_ARGUMENT naming the field."""
    s = Server(t, os.path.join(t.dir, "data"))

    def ask(*args):
        out, _ = t.client(s, "suggest-dt", *args)
        return dict(line.split(" ", 1) for line in out.strip().splitlines())

    preset = ["--preset", "no-insert", "--depth", "3"]
    dts = []
    for accuracy in ("1e-4", "3e-4", "1e-3", "1e-2", "0.1"):
        r = ask(*preset, "--quantity", "restitution", "--accuracy", accuracy)
        dt, limit = float(r["time_step"]), float(r["guard_time_step_max"])
        check(0 < dt <= limit, f"accuracy {accuracy}: time_step {dt} above the guard's {limit}")
        check(abs(dt - float(r["fraction"]) * float(r["stability_time_scale"])) <= 1e-6 * dt,
              f"time_step {dt} is not fraction x stability_time_scale: {r}")
        check(float(r["predicted_error"]) <= float(accuracy) * (1 + 1e-9),
              f"predicted error {r['predicted_error']} above the asked {accuracy}")
        check(r["stiffest_pair"] == "small-small", f"stiffest pair {r['stiffest_pair']}")
        dts.append(dt)
    check(dts == sorted(dts), f"time steps not monotone in the accuracy: {dts}")
    check(ask(*preset, "--quantity", "restitution", "--accuracy", "0.1")["limited_by"] == "guard",
          "a loose accuracy is not limited by the guard")
    # A scene file works as well as a preset.
    r = ask(t.scene_file("q.json", QUICK), "--quantity", "contact_duration", "--accuracy", "1e-3")
    check(float(r["time_step"]) <= float(r["guard_time_step_max"]), f"scene file: {r}")

    for args, field in (
            (["--quantity", "restitution", "--accuracy", "0"], "accuracy"),
            (["--quantity", "restitution", "--accuracy", "-1"], "accuracy"),
            (["--quantity", "restitution", "--accuracy", "1e-12"], "accuracy"),
            (["--quantity", "no-such-quantity", "--accuracy", "0.01"], "quantity")):
        _, err = t.client(s, "suggest-dt", *preset, *args, expect=5)
        check("INVALID_ARGUMENT" in err and f"{field}:" in err, f"{args}: {err}")
    bad = json.loads(json.dumps(QUICK))
    bad["channel"]["depth"] = 1.0  # below 2 x (1 + skin) diameters
    _, err = t.client(s, "suggest-dt", t.scene_file("bad.json", bad),
                      "--quantity", "restitution", "--accuracy", "0.01", expect=5)
    check("INVALID_ARGUMENT" in err and "scene.channel.depth" in err, f"bad depth: {err}")
    check(s.stop() == 0, "server did not exit 0 on SIGTERM")
    print(f"suggest_dt: restitution steps {dts} for accuracies 1e-4 .. 0.1, all within the "
          "guard; bad accuracy, unknown quantity and bad scene refused with the field")


def ranks(t):
    """A job over MPI ranks (its `ranks`: granflow-engine-mpi under mpiexec).

    Refused where the server allows none or fewer; on a server that allows 2,
    a 2-rank job stopped by the server's SIGTERM (mpiexec passes the stop on as
    SIGUSR1) checkpoints and, after the restart, resumes over 2 ranks and
    succeeds with every frame; a rank killed (SIGKILL) fails its job as an
    engine crash does, and the server runs the next one."""
    # A server asked for ranks without granflow-engine-mpi refuses to start, naming it.
    r = subprocess.run([t.server_bin, "--listen", "127.0.0.1:0", "--data-dir",
                        os.path.join(t.dir, "nompi"), "--max-ranks-per-job", "2",
                        "--engine-mpi", os.path.join(t.dir, "no-such-engine")],
                       capture_output=True, text=True, timeout=30)
    check(r.returncode != 0 and "--max-ranks-per-job 2: no granflow-engine-mpi at" in r.stderr,
          f"a server without granflow-engine-mpi: exit {r.returncode}, {r.stderr[-500:]}")
    plain = Server(t, os.path.join(t.dir, "plain"))
    _, err = t.client(plain, "submit", t.scene_file("quick.json", QUICK), "--ranks", "2",
                      expect=5)
    check("ranks: must be between 1 and this server's --max-ranks-per-job 1, got 2" in err,
          f"refusal: {err}")
    plain.stop()

    data = os.path.join(t.dir, "data")
    flags = ("--max-ranks-per-job", "2", "--checkpoint-interval", "3", "--shutdown-deadline", "60")
    s = Server(t, data, *flags)
    _, err = t.client(s, "submit", t.scene_file("quick.json", QUICK), "--ranks", "3", expect=5)
    check("ranks: must be between 1 and this server's --max-ranks-per-job 2, got 3" in err,
          f"refusal: {err}")
    job = t.submit(s, t.scene_file("long.json", long_scene(30.0)), "--ranks", "2")
    check(t.job(s, job).get("ranks") == 2, f"the job's ranks: {t.job(s, job).get('ranks')}")
    t.wait_state(s, job, {"RUNNING", "running"}, timeout=120,
                 also=lambda j: j.get("progress", {}).get("phase") == "flow"
                 and float(j["progress"].get("time", 0)) > 4)
    code = s.stop(signal.SIGTERM)
    check(code == 0, f"server exit {code} on SIGTERM")
    log = open(os.path.join(data, "jobs", job, "engine.log")).read()
    check("flow split over 2 ranks" in log, "the engine's log has no split over 2 ranks")
    check("SIGUSR1 at step" in log and "checkpoint" in log, "the ranks did not stop on SIGUSR1")
    s = Server(t, data, *flags)
    events = t.watch_events(s, job)
    check(events[-1]["state"].lower() == "succeeded", f"ended {events[-1]['line']}")
    j = t.job(s, job)
    check(int(j.get("attempts", 0)) == 2, f"attempts {j.get('attempts')}, not resumed once")
    result = os.path.join(t.dir, "ranks.h5")
    t.client(s, "fetch", job, "-o", result)
    with h5py.File(result, "r") as f:
        frames = f["particles/all/position/value"].shape[0]
        discharged = f["observables/discharged_grains/value"][-1]
    check(frames == 31, f"{frames} frames, not 31")
    check(discharged > 0, "nothing discharged")

    crash = t.submit(s, t.scene_file("long2.json", long_scene(1000.0)), "--ranks", "2")
    t.wait_state(s, crash, {"RUNNING", "running"}, timeout=120,
                 also=lambda j: j.get("progress", {}).get("phase") == "flow")
    mpiexec = s.children()
    check(len(mpiexec) == 1, f"the server's children: {mpiexec}")
    ranks_now = [int(p) for p in subprocess.run(["pgrep", "-P", str(mpiexec[0])],
                                                capture_output=True, text=True).stdout.split()]
    check(len(ranks_now) == 2, f"mpiexec's children: {ranks_now}")
    os.kill(ranks_now[1], signal.SIGKILL)
    j = t.wait_state(s, crash, {"FAILED", "failed"}, timeout=60)
    deadline = time.time() + 30
    while time.time() < deadline and any(os.path.exists(f"/proc/{p}") for p in ranks_now):
        time.sleep(0.2)
    check(not any(os.path.exists(f"/proc/{p}") for p in ranks_now), "a rank outlived its job")
    ok = t.submit(s, t.scene_file("quick.json", QUICK), "--ranks", "2")
    check(t.watch_events(s, ok)[-1]["state"].lower() == "succeeded", "the next job failed")
    s.stop()
    print(f"ranks: job {job} over 2 ranks stopped with the server, resumed over 2 ranks and "
          f"succeeded ({frames} frames, {int(discharged)} discharged); a rank killed failed job "
          f"{crash} ({j.get('error', '').splitlines()[0] if j.get('error') else ''}); the next job ran")


SCENARIOS = (submit_watch_fetch, big_snapshot, watchers, cancel, errors, kill_restart, engine_crash,
             run_gone_bad, sigterm_resume, suggest_dt, ranks)
