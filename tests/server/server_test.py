#!/usr/bin/python3
"""End-to-end tests of granflow-server with the real client on loopback.

    server_test.py SCENARIO --server BIN --client BIN --workdir DIR

Each scenario starts its own server (port 0, its own data directory under
DIR/SCENARIO), drives it with the `granflow` client as a user's script would
(exit codes and output), and checks the result files with h5py. Scenarios:
submit_watch_fetch, watchers, cancel, errors, kill_restart, engine_crash,
run_gone_bad, sigterm_resume, suggest_dt, study.
"""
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

# A channel small enough to run in seconds on one core: 8 x 12 x 3 with 60
# grains that count as settled at once (the threshold is huge), flowing for
# 1 time unit with frames every 0.1.
QUICK = {
    "name": "quick-channel", "gravity": {"y": -1},
    "species": [{"name": "large", "diameter": 1}, {"name": "small", "diameter": 0.5}],
    "contacts": {"default_law": {"linear": {"k_n": 2000, "gamma_n": 20, "mu": 0.5}}},
    "run": {"time_step": 0.001, "duration": 1.0, "output_interval": 0.1},
    "channel": {"width": 8, "height": 12, "depth": 3, "slot_width": 2,
                "counts": [{"species": "large", "count": "30"},
                           {"species": "small", "count": "30"}],
                "seed": "3", "settle_kinetic_energy": 1e6, "settle_check_interval": 0.01},
}


def long_scene(duration):
    """The quick channel, wider and with more grains, flowing `duration`: about
    4e5 particle-steps per time unit (a few seconds per 10 units on one core)."""
    s = json.loads(json.dumps(QUICK))
    s["name"] = "long-channel"
    s["run"].update({"duration": duration, "output_interval": 1.0})
    s["channel"].update({"width": 16, "height": 24, "slot_width": 3,
                         "counts": [{"species": "large", "count": "200"},
                                    {"species": "small", "count": "200"}]})
    return s


class Failure(Exception):
    pass


def check(cond, what):
    if not cond:
        raise Failure(what)


class Server:
    """granflow-server on 127.0.0.1, any free port, data in `data_dir`."""

    def __init__(self, t, data_dir, *extra, env=None):
        self.t, self.data_dir = t, data_dir
        os.makedirs(data_dir, exist_ok=True)
        # Beside the data directory, not in it: the disk-full tests fill that.
        port_file = os.path.join(os.path.dirname(os.path.abspath(data_dir)),
                                 os.path.basename(os.path.abspath(data_dir)) + ".port")
        if os.path.exists(port_file):
            os.remove(port_file)
        self.log_path = os.path.join(data_dir, "server.log")
        self.log = open(self.log_path, "a")
        t.servers.append(self)
        self.proc = subprocess.Popen(
            [t.server_bin, "--listen", "127.0.0.1:0", "--data-dir", data_dir,
             "--port-file", port_file, "--threads-per-job", "1", *extra],
            stdout=self.log, stderr=subprocess.STDOUT, env=dict(os.environ, **(env or {})))
        deadline = time.time() + 30
        while not os.path.exists(port_file):
            if self.proc.poll() is not None:
                raise Failure(f"server exited with {self.proc.returncode}:\n" + self.log_text())
            check(time.time() < deadline, "server did not start within 30 s")
            time.sleep(0.05)
        self.address = "127.0.0.1:" + open(port_file).read().strip()

    def log_text(self):
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path) as f:
            return f.read()

    def children(self):
        out = subprocess.run(["pgrep", "-P", str(self.proc.pid)], capture_output=True, text=True)
        return [int(p) for p in out.stdout.split()]

    def stop(self, sig=signal.SIGTERM, timeout=60):
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            self.proc.wait(timeout=timeout)
        self.log.close()
        return self.proc.returncode


class Test:
    def __init__(self, args):
        self.server_bin, self.client_bin = args.server, args.client
        self.fault_inject = args.fault_inject
        self.hostile_client = args.hostile_client
        self.watch_swarm = args.watch_swarm
        self.scenario = args.scenario
        self.servers = []  # every server started, killed at the end if still running
        self.study_script = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                         "scripts", "study.py")
        self.dir = os.path.join(args.workdir, args.scenario)
        shutil.rmtree(self.dir, ignore_errors=True)
        os.makedirs(self.dir)

    def scene_file(self, name, scene):
        path = os.path.join(self.dir, name)
        with open(path, "w") as f:
            json.dump(scene, f)
        return path

    def client(self, server, *args, expect=0, timeout=300):
        """Runs the client; checks its exit code; returns (stdout, stderr)."""
        r = subprocess.run([self.client_bin, "--server", server.address, *args],
                           capture_output=True, text=True, timeout=timeout)
        if expect is not None and r.returncode != expect:
            raise Failure(f"granflow {' '.join(args)}: exit {r.returncode}, expected {expect}\n"
                          f"stdout: {r.stdout}\nstderr: {r.stderr}\nserver log:\n"
                          + server.log_text()[-3000:])
        return r.stdout, r.stderr

    def submit(self, server, scene_path, *args):
        out, _ = self.client(server, "submit", scene_path, *args)
        job = out.strip()
        check(job and "\n" not in job, f"submit printed {out!r}, not one job id")
        return job

    def job(self, server, job_id):
        out, _ = self.client(server, "get", job_id, "--json")
        return json.loads(out)

    def wait_state(self, server, job_id, states, timeout=120, also=lambda j: True):
        deadline = time.time() + timeout
        while True:
            j = self.job(server, job_id)
            if j.get("state") in states and also(j):
                return j
            check(time.time() < deadline,
                  f"job {job_id} still {j.get('state')} after {timeout} s, waiting for {states}")
            time.sleep(0.1)

    def watch_events(self, server, job_id, expect=0):
        out, _ = self.client(server, "watch", job_id, "--events", expect=expect)
        return parse_events(out)


def parse_events(text):
    """`granflow watch --events` lines: seq=N kind=K key=value ..."""
    events = []
    for line in text.splitlines():
        fields = dict(kv.split("=", 1) for kv in line.split() if "=" in kv)
        if "seq" in fields and "kind" in fields:
            fields["seq"] = int(fields["seq"])
            fields["line"] = line
            events.append(fields)
    return events


def h5_datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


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


def file_digests(server, t, job, stem):
    """SHA-256 of a job's result and its two sidecars, fetched as STEM.*"""
    out = {}
    for kind, suffix in (("h5", ".h5"), ("xdmf", ".xdmf"), ("average.xdmf", ".average.xdmf")):
        path = os.path.join(t.dir, stem + suffix)
        t.client(server, "fetch", job, "-o", path, "--file", kind)
        with open(path, "rb") as f:
            out[kind] = hashlib.sha256(f.read()).hexdigest()
    return out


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


def make_certificates(directory):
    """A CA, a server certificate for localhost and 127.0.0.1, a client
    certificate (CN carol) signed by the CA, and one signed by another CA.
    Returns a dict of paths. openssl(1), at test time: nothing committed."""
    os.makedirs(directory, exist_ok=True)
    p = {k: os.path.join(directory, k) for k in
         ("ca.key", "ca.crt", "server.key", "server.csr", "server.crt", "ext.cnf", "carol.key",
          "carol.csr", "carol.crt", "rogue-ca.key", "rogue-ca.crt", "rogue.key", "rogue.csr",
          "rogue.crt")}

    def ssl(*args):
        r = subprocess.run(["openssl", *args], capture_output=True, text=True)
        check(r.returncode == 0, f"openssl {' '.join(args)}: {r.stderr}")
    for ca in ("ca", "rogue-ca"):
        ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", p[f"{ca}.key"], "-out",
            p[f"{ca}.crt"], "-days", "2", "-subj", f"/CN=granflow test {ca}")
    with open(p["ext.cnf"], "w") as f:
        f.write("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name, cn, ca in (("server", "localhost", "ca"), ("carol", "carol", "ca"),
                         ("rogue", "carol", "rogue-ca")):
        ssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", p[f"{name}.key"], "-out",
            p[f"{name}.csr"], "-subj", f"/CN={cn}")
        ext = ["-extfile", p["ext.cnf"]] if name == "server" else []
        ssl("x509", "-req", "-in", p[f"{name}.csr"], "-CA", p[f"{ca}.crt"], "-CAkey",
            p[f"{ca}.key"], "-CAcreateserial", "-out", p[f"{name}.crt"], "-days", "2", *ext)
    return p


def identity(t):
    """TLS, tokens and client certificates: a plaintext client against the TLS
    server fails; no token or a wrong one is UNAUTHENTICATED (exit 9); a user
    sees, watches, fetches and cancels only their own jobs (another's is
    NOT_FOUND), request ids are per user, an admin sees all; a client
    certificate names its account, one from another CA is refused; SIGHUP
    reloads the token file (the removed token refused, the new one taken);
    a non-loopback address without TLS is refused unless --insecure; the
    plaintext health port answers; the per-user queue quota."""
    certs = make_certificates(os.path.join(t.dir, "certs"))
    tokens = os.path.join(t.dir, "tokens")

    def token(user, role, name=None):
        r = subprocess.run([t.server_bin, "make-token", user, role, "--token-file", tokens],
                           capture_output=True, text=True)
        check(r.returncode == 0 and r.stdout.startswith("gft_"), f"make-token: {r.stderr}")
        path = os.path.join(t.dir, f"{name or user}.token")
        with open(path, "w") as f:
            f.write(r.stdout)
        return path
    alice, bob, root = token("alice", "user"), token("bob", "user"), token("root", "admin")
    with open(tokens) as f:
        text = f.read()
    check("gft_" not in text and text.count("token ") == 3, f"the token file holds tokens:\n{text}")
    with open(tokens, "a") as f:
        f.write("cert carol carol user   # by her certificate\n")
    s = Server(t, os.path.join(t.dir, "data"), "--tls-cert", certs["server.crt"], "--tls-key",
               certs["server.key"], "--tls-client-ca", certs["ca.crt"], "--token-file", tokens,
               "--health-listen", "127.0.0.1:0", "--max-queued-per-user", "1")
    tls = ["--tls-ca", certs["ca.crt"]]

    def as_(path, *args, expect=0):
        return t.client(s, *tls, "--token-file", path, *args, expect=expect)

    # Plaintext against TLS: no connection (UNAVAILABLE, exit 3).
    _, err = t.client(s, "--timeout", "3", "list", expect=3)
    _, err = t.client(s, *tls, "list", expect=9)
    check("UNAUTHENTICATED" in err, f"no token: {err}")
    wrong = os.path.join(t.dir, "wrong.token")
    with open(wrong, "w") as f:
        f.write("gft_" + "0" * 64 + "\n")
    _, err = as_(wrong, "list", expect=9)
    check("matches no account" in err, f"wrong token: {err}")
    out, _ = t.client(s, *tls, "health")
    check(out.strip() == "SERVING", f"health over TLS: {out}")

    quick = t.scene_file("quick.json", QUICK)
    job = as_(alice, "submit", quick, "--request-id", "mine")[0].strip()
    as_(alice, "watch", job, "--events")
    j = json.loads(as_(alice, "get", job, "--json")[0])
    check(j.get("owner") == "alice", f"owner: {j.get('owner')}")
    check(job in as_(alice, "list")[0], "alice's list lacks her job")
    check(job not in as_(bob, "list")[0], "bob's list shows alice's job")
    for args in (("get", job), ("watch", job), ("cancel", job),
                 ("fetch", job, "-o", os.path.join(t.dir, "stolen.h5"))):
        _, err = as_(bob, *args, expect=4)
        check("NOT_FOUND" in err, f"bob {args[0]}: {err}")
    check(not os.path.exists(os.path.join(t.dir, "stolen.h5")), "bob fetched alice's result")
    # Request ids are per user: bob's "mine" is a job of his own.
    bobs = as_(bob, "submit", quick, "--request-id", "mine")[0].strip()
    check(bobs != job, "bob's request id returned alice's job")
    as_(bob, "watch", bobs, "--events")
    listed = as_(root, "list")[0]
    check(job in listed and bobs in listed, f"the admin's list: {listed}")
    as_(root, "get", job)
    as_(alice, "fetch", job, "-o", os.path.join(t.dir, "alice.h5"))

    # A client certificate names its account; one from another CA is refused.
    carol = ["--tls-cert", certs["carol.crt"], "--tls-key", certs["carol.key"]]
    cj = t.client(s, *tls, *carol, "submit", quick)[0].strip()
    check(json.loads(t.client(s, *tls, *carol, "get", cj, "--json")[0]).get("owner") == "carol",
          "carol's certificate did not name her account")
    rogue = ["--tls-cert", certs["rogue.crt"], "--tls-key", certs["rogue.key"]]
    t.client(s, *tls, *rogue, "--timeout", "3", "list", expect=3)

    # The token in the environment works as the file does.
    env_token = open(alice).read().strip()
    r = subprocess.run([t.client_bin, "--server", s.address, *tls, "get", job],
                       capture_output=True, text=True, env=dict(os.environ, GRANFLOW_TOKEN=env_token))
    check(r.returncode == 0, f"GRANFLOW_TOKEN: {r.stderr}")

    # Rotation: alice's line replaced by a new token's, SIGHUP. Her watch
    # open with the old token is closed by it, UNAUTHENTICATED (exit 9).
    alices_long = as_(alice, "submit", t.scene_file("alice-long.json", long_scene(1000.0)))[0].strip()
    watcher = subprocess.Popen([t.client_bin, "--server", s.address, *tls, "--token-file", alice,
                                "watch", alices_long, "--no-reconnect"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while json.loads(as_(alice, "get", alices_long, "--json")[0]).get("state") != "RUNNING":
        check(time.time() < deadline, "alice's long job did not start")
        time.sleep(0.1)
    time.sleep(0.5)
    check(watcher.poll() is None, "alice's watch ended before the revocation")
    with open(tokens) as f:
        lines = [line for line in f if f" alice " not in line]
    with open(tokens, "w") as f:
        f.writelines(lines)
    new_alice = token("alice", "user", "alice-2")
    s.proc.send_signal(signal.SIGHUP)
    deadline = time.time() + 10
    while "SIGHUP: " not in s.log_text():
        check(time.time() < deadline, "no SIGHUP line in the log")
        time.sleep(0.05)
    try:
        _, err = watcher.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        watcher.kill()
        raise Failure("the revoked token's watch went on after SIGHUP")
    check(watcher.returncode == 9 and "revoked" in err, f"the revoked watch: {watcher.returncode} {err}")
    check("1 open streams of revoked credentials closed" in s.log_text(), "the SIGHUP line does not count it")
    _, err = as_(alice, "get", job, expect=9)
    as_(new_alice, "get", job)
    as_(new_alice, "cancel", alices_long)
    as_(bob, "get", bobs)
    # make-token takes only the user names the server takes.
    r = subprocess.run([t.server_bin, "make-token", "u" * 200, "user", "--token-file", tokens],
                       capture_output=True, text=True)
    check(r.returncode == 2 and "at most 64" in r.stderr, f"make-token of a 200-byte user: {r.stderr}")
    with open(tokens) as f:
        check("u" * 200 not in f.read(), "make-token wrote the 200-byte user")
    # A token file others may change or read is refused at the start (and at a SIGHUP).
    loose = os.path.join(t.dir, "loose-tokens")
    shutil.copy(tokens, loose)
    for mode in (0o666, 0o604, 0o620):
        os.chmod(loose, mode)
        r = subprocess.run([t.server_bin, "--listen", "127.0.0.1:0", "--data-dir",
                            os.path.join(t.dir, "loose"), "--token-file", loose],
                           capture_output=True, text=True, timeout=30)
        said = r.stdout + r.stderr
        check(r.returncode != 0 and f"has mode {mode:04o}" in said and "chmod 600" in said,
              f"a token file of mode {mode:o}: exit {r.returncode}: {said}")

    # The per-user queue quota: one waiting job each.
    t.client(s, *tls, *carol, "watch", cj)
    long_path = t.scene_file("long.json", long_scene(1000.0))
    first = as_(bob, "submit", long_path)[0].strip()
    deadline = time.time() + 60
    while json.loads(as_(bob, "get", first, "--json")[0]).get("state") != "RUNNING":
        check(time.time() < deadline, "bob's first long job did not start")
        time.sleep(0.1)
    second = as_(bob, "submit", long_path)[0].strip()
    _, err = as_(bob, "submit", long_path, expect=6)
    check("--max-queued-per-user" in err, f"quota: {err}")
    for job_id in (first, second):
        as_(bob, "cancel", job_id)

    # The plaintext health port (its port in the log), without TLS or a token.
    ports = [line.rsplit("port ", 1)[1].rstrip(")") for line in s.log_text().splitlines()
             if "health only (plaintext) on" in line]
    check(len(ports) == 1, "no health-only port in the log")
    r = subprocess.run([t.client_bin, "--server", "127.0.0.1:" + ports[0], "health"],
                       capture_output=True, text=True, timeout=30)
    check(r.returncode == 0 and r.stdout.strip() == "SERVING", f"plaintext health: {r.stdout}{r.stderr}")
    r = subprocess.run([t.client_bin, "--server", "127.0.0.1:" + ports[0], "list"],
                       capture_output=True, text=True, timeout=30)
    check(r.returncode != 0, "the health-only port served ListJobs")
    s.stop()

    # Listening beyond loopback: refused without TLS and auth, unless --insecure.
    r = subprocess.run([t.server_bin, "--listen", "0.0.0.0:0", "--data-dir",
                        os.path.join(t.dir, "open")], capture_output=True, text=True, timeout=30)
    check(r.returncode == 2 and "--insecure" in r.stderr, f"0.0.0.0 without TLS: {r.stderr}")
    # The policy reads the addresses a name resolves to, not the name: one that
    # looks like 127.x but does not resolve there, and this machine's own
    # non-loopback addresses, are refused in plaintext too.
    names = ["127.probe.invalid:0", "127.0.0.1.invalid:0", "[::]:0"]
    try:
        names += [f"{a}:0" for a in socket.gethostbyname_ex(socket.gethostname())[2]
                  if not a.startswith("127.")]
    except OSError:
        pass
    for listen in names:
        r = subprocess.run([t.server_bin, "--listen", listen, "--data-dir", os.path.join(t.dir, "open")],
                           capture_output=True, text=True, timeout=30)
        check(r.returncode == 2 and "reaches other machines" in r.stderr,
              f"--listen {listen} without TLS: exit {r.returncode}: {r.stderr}")
    open_server = Server(t, os.path.join(t.dir, "open"), "--listen", "0.0.0.0:0", "--insecure")
    check("--insecure: serving" in open_server.log_text(), "no warning for --insecure")
    open_server.stop()
    print("identity: TLS, tokens (hashed at rest, per-user jobs, rotation on SIGHUP), client "
          "certificates, the admin, the queue quota and the listen policy")


def health_port(t):
    """TLS and tokens on the main port and --health-listen on another, as the
    container runs (deploy/Containerfile): the health-only port answers
    grpc.health.v1 in plaintext to a probe run in the server's own
    environment (its GRANFLOW_TLS_CERT, GRANFLOW_TLS_KEY and GRANFLOW_TOKEN_FILE
    set, as the image's HEALTHCHECK is), with the main server's status:
    SERVING, NOT_SERVING while the journal cannot be written (as the main port
    says), SERVING again; the main port refuses plaintext; each server has one
    health service (no duplicate registration) and the health-only port
    serves nothing else."""
    certs = make_certificates(os.path.join(t.dir, "certs"))
    tokens = os.path.join(t.dir, "tokens")
    r = subprocess.run([t.server_bin, "make-token", "ops", "admin", "--token-file", tokens],
                       capture_output=True, text=True)
    check(r.returncode == 0, f"make-token: {r.stderr}")
    token = os.path.join(t.dir, "ops.token")
    with open(token, "w") as f:
        f.write(r.stdout)
    flag = os.path.join(t.dir, "disk-full")
    server_env = {"GRANFLOW_TLS_CERT": certs["server.crt"], "GRANFLOW_TLS_KEY": certs["server.key"],
                  "GRANFLOW_TOKEN_FILE": tokens, "GRANFLOW_HEALTH_LISTEN": "127.0.0.1:0"}
    s = Server(t, os.path.join(t.dir, "data"),
               env={**server_env, "LD_PRELOAD": t.fault_inject, "GRANFLOW_FAULT_FLAG": flag,
                    "GRANFLOW_FAULT_MATCH": "journal.sqlite"})
    ports = [line.rsplit("port ", 1)[1].rstrip(")") for line in s.log_text().splitlines()
             if "health only (plaintext) on" in line]
    check(len(ports) == 1, f"no health-only port in the log:\n{s.log_text()}")
    probe_at = "127.0.0.1:" + ports[0]

    def probe(*extra, server=probe_at):
        # The probe as the image runs it: the server's environment, no flags.
        r = subprocess.run([t.client_bin, "--timeout", "3", "health", "--server", server, *extra],
                           capture_output=True, text=True, timeout=30,
                           env=dict(os.environ, **server_env))
        return r.returncode, r.stdout.strip(), r.stderr.strip()

    def main_port():
        r = subprocess.run([t.client_bin, "--timeout", "3", "--tls-ca", certs["ca.crt"],
                            "--token-file", token, "health", "--server", s.address],
                           capture_output=True, text=True, timeout=30)
        return r.stdout.strip()

    def both(want):
        deadline = time.time() + 30
        while (probe()[1], main_port()) != (want, want):
            check(time.time() < deadline, f"health did not become {want} on both ports: "
                  f"probe {probe()}, main port {main_port()}")
            time.sleep(0.2)

    rc, out, err = probe()
    check(rc == 0 and out == "SERVING", f"the probe in the server's environment: {rc} {out} {err}")
    rc, out, _ = probe("--service", "granflow.v1.Granflow")
    check(rc == 0 and out == "SERVING", f"the probe of granflow.v1.Granflow: {rc} {out}")
    rc, _, err = probe("--service", "nothing.Else")
    check(rc == 4 and "NOT_FOUND" in err, f"an unknown service: {rc} {err}")
    check(main_port() == "SERVING", "the main port over TLS")
    rc, _, err = probe(server=s.address)
    check(rc == 3, f"the main port answered plaintext: {rc} {err}")
    r = subprocess.run([t.client_bin, "--timeout", "3", "list", "--server", probe_at],
                       capture_output=True, text=True, timeout=30)
    check(r.returncode != 0 and "UNIMPLEMENTED" in r.stderr, f"the health-only port served ListJobs: {r.stderr}")
    check("duplicate registration" not in s.log_text(), f"a service registered twice:\n{s.log_text()}")

    open(flag, "w").close()  # the journal's disk is full
    t.client(s, "--tls-ca", certs["ca.crt"], "--token-file", token, "submit",
             t.scene_file("quick.json", QUICK), expect=3)
    both("NOT_SERVING")
    os.remove(flag)
    both("SERVING")
    s.stop()
    print(f"health_port: plaintext probe in the server's environment on {probe_at} follows the "
          f"main TLS port: SERVING, NOT_SERVING (journal full), SERVING")


def server_cpu_seconds(server):
    """User + system CPU seconds the server process has used."""
    with open(f"/proc/{server.proc.pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bounded(t, server, bound, *args, expect=0):
    """A client call that must answer within `bound` seconds (the watchdog of
    the disk-full tests): a hang fails the test instead of the suite's timeout."""
    t0 = time.time()
    try:
        out = t.client(server, "--timeout", str(bound), *args, expect=expect, timeout=bound + 5)
    except subprocess.TimeoutExpired:
        raise Failure(f"granflow {' '.join(args)} did not answer within {bound + 5} s")
    took = time.time() - t0
    check(took < bound + 1, f"granflow {' '.join(args)} took {took:.1f} s (bound {bound} s)")
    return out


def disk_full_queued(t):
    """The whole data directory full (fault_inject.so on every file under it,
    the engine's output and checkpoint included) with a job running and one
    queued: every call answers within its bound (get, list, fetch of a
    finished job, cancel; submit and delete refused as UNAVAILABLE), the
    server idles (no thread spins), health says NOT_SERVING, the running
    job's engine fails its write with a message (no signal) and the job waits
    (not failed), SIGTERM stops the server within its deadline; a restart on
    the full disk with the jobs in its journal does the same; when space
    returns both jobs run to the end, the first from its checkpoint."""
    flag = os.path.join(t.dir, "disk-full")
    data = os.path.join(t.dir, "data")
    env = {"LD_PRELOAD": t.fault_inject, "GRANFLOW_FAULT_FLAG": flag,
           "GRANFLOW_FAULT_MATCH": data + os.sep}
    extra = ("--checkpoint-interval", "2", "--max-concurrent", "1", "--shutdown-deadline", "10")
    s = Server(t, data, *extra, env=env)
    quick = t.scene_file("quick.json", QUICK)
    done = t.submit(s, quick)
    t.wait_state(s, done, {"SUCCEEDED"})
    running = t.submit(s, t.scene_file("long.json", long_scene(30.0)))
    queued = t.submit(s, quick)
    ckpt = os.path.join(data, "jobs", running, "checkpoint.bin")
    t.wait_state(s, running, {"RUNNING"}, also=lambda j: os.path.exists(ckpt)
                 and j.get("progress", {}).get("phase") == "flow")
    open(flag, "w").close()  # the disk is full

    def health(server):
        r = subprocess.run([t.client_bin, "--server", server.address, "--timeout", "3", "health"],
                           capture_output=True, text=True, timeout=10)
        return r.stdout.strip()

    def reads_answer(server, what):
        for job in (done, running, queued):
            bounded(t, server, 3, "get", job)
        bounded(t, server, 3, "list", "--all")
        bounded(t, server, 10, "fetch", done, "-o", os.path.join(t.dir, f"{what}.h5"))
        _, err = bounded(t, server, 3, "submit", quick, expect=3)
        check("cannot be written" in err, f"{what}: submit on a full disk: {err}")
        check(health(server) == "NOT_SERVING", f"{what}: health is {health(server)}")
        # No thread spins: a second of wall time costs the idle server little CPU.
        c0 = server_cpu_seconds(server)
        time.sleep(3)
        used = server_cpu_seconds(server) - c0
        check(used < 0.5, f"{what}: the server used {used:.2f} CPU s in 3 s on a full disk")

    deadline = time.time() + 60
    while health(s) != "NOT_SERVING":
        check(time.time() < deadline, "health did not become NOT_SERVING on a full disk")
        time.sleep(0.2)
    # The running engine cannot write: it ends with its message, and its job waits.
    deadline = time.time() + 120
    while "could not write" not in s.log_text():
        check(time.time() < deadline, f"the engine's failed write was not seen:\n{s.log_text()[-2000:]}")
        time.sleep(0.5)
    log = open(os.path.join(data, "jobs", running, "engine.log")).read()
    check("No space left on device" in log and "Segmentation" not in log,
          f"the engine's end on a full disk:\n{log[-1500:]}")
    reads_answer(s, "full")
    for job in (running, queued):
        state = t.job(s, job).get("state")
        check(state in ("RUNNING", "QUEUED"), f"job {job} is {state} on a full disk")
    t0 = time.time()
    s.stop(timeout=30)
    check(time.time() - t0 < 15, f"SIGTERM on a full disk took {time.time() - t0:.1f} s (deadline 10)")

    s = Server(t, data, *extra, env=env)  # a restart on the full disk
    reads_answer(s, "restart")
    t0 = time.time()
    s.stop(timeout=30)
    check(time.time() - t0 < 15, f"SIGTERM after the restart took {time.time() - t0:.1f} s")

    os.remove(flag)  # space returns
    s = Server(t, data, *extra, env=env)
    for job in (running, queued):
        j = t.wait_state(s, job, {"SUCCEEDED"}, timeout=300)
        check(j.get("state") == "SUCCEEDED", f"job {job} after space returned: {j}")
    log = open(os.path.join(data, "jobs", running, "engine.log")).read()
    check("resuming from checkpoint.bin" in log, "the running job did not resume from its checkpoint")
    s.stop()
    print("disk_full_queued: reads answered, submits refused, server idle and stopped in time on "
          "a full disk, at a restart too; both jobs finished once space returned")


def read_only_jobs_dir(t):
    """The jobs directory read-only at a restart (fault_inject.so, EROFS),
    with a job that was running (its checkpoint there) and two queued: no job
    fails for it, health says NOT_SERVING, a submit is UNAVAILABLE and records
    nothing (three retries leave no ghost job), a queued job can be cancelled;
    once the directory is writable the running job resumes from its
    checkpoint and the queued one runs, both to the end, and a restart after
    runs nothing more."""
    flag = os.path.join(t.dir, "read-only")
    data = os.path.join(t.dir, "data")
    jobs_dir = os.path.join(data, "jobs")
    env = {"LD_PRELOAD": t.fault_inject, "GRANFLOW_FAULT_FLAG": flag,
           "GRANFLOW_FAULT_MATCH": jobs_dir + os.sep, "GRANFLOW_FAULT_ERRNO": "EROFS"}
    extra = ("--checkpoint-interval", "2", "--max-concurrent", "1")
    s = Server(t, data, *extra, env=env)
    quick = t.scene_file("quick.json", QUICK)
    running = t.submit(s, t.scene_file("long.json", long_scene(20.0)))
    queued, doomed = t.submit(s, quick), t.submit(s, quick)
    ckpt = os.path.join(jobs_dir, running, "checkpoint.bin")
    t.wait_state(s, running, {"RUNNING"}, also=lambda j: os.path.exists(ckpt)
                 and j.get("progress", {}).get("phase") == "flow")
    s.stop(signal.SIGKILL)
    open(flag, "w").close()  # the jobs directory is read-only now

    s = Server(t, data, *extra, env=env)
    deadline = time.time() + 30
    while True:
        r = subprocess.run([t.client_bin, "--server", s.address, "--timeout", "3", "health"],
                           capture_output=True, text=True, timeout=10)
        if r.stdout.strip() == "NOT_SERVING":
            break
        check(time.time() < deadline, f"health on a read-only jobs directory: {r.stdout}{r.stderr}")
        time.sleep(0.2)
    for _ in range(3):
        _, err = bounded(t, s, 5, "submit", quick, expect=3)
        check("cannot be written" in err, f"submit on a read-only jobs directory: {err}")
    listed = bounded(t, s, 5, "list", "--all")[0]
    check(len(listed.splitlines()) == 4, f"the refused submits left jobs:\n{listed}")
    for job in (running, queued):
        state = t.job(s, job).get("state")
        check(state in ("RUNNING", "QUEUED"), f"job {job} is {state} on a read-only jobs directory")
    bounded(t, s, 5, "cancel", doomed)
    check(t.job(s, doomed).get("state") == "CANCELLED", "a queued job could not be cancelled")

    os.remove(flag)  # writable again, without a restart
    for job in (running, queued):
        j = t.wait_state(s, job, {"SUCCEEDED"}, timeout=300)
        check(j.get("state") == "SUCCEEDED", f"job {job} once writable: {j}")
    log = open(os.path.join(jobs_dir, running, "engine.log")).read()
    check("resuming from checkpoint.bin" in log, "the running job did not resume from its checkpoint")
    s.stop()
    s = Server(t, data, *extra)
    time.sleep(2)
    listed = t.client(s, "list", "--all")[0]
    check(len(listed.splitlines()) == 4 and "RUNNING" not in listed and "QUEUED" not in listed,
          f"after a restart:\n{listed}")
    s.stop()
    print("read_only_jobs_dir: no job failed or made up while the jobs directory was read-only; "
          "both ran to the end once it was writable")


def journal_full(t):
    """The journal's disk full (fault_inject.so: writes to journal.sqlite*
    fail with ENOSPC while a flag file exists), running, then at a restart:
    the server never dies; health says NOT_SERVING; submits are UNAVAILABLE,
    reads are served; a job whose end cannot be journaled fails with the
    reason; when space returns the server serves again without a restart and
    the failure is journaled."""
    flag = os.path.join(t.dir, "disk-full")
    env = {"LD_PRELOAD": t.fault_inject, "GRANFLOW_FAULT_FLAG": flag,
           "GRANFLOW_FAULT_MATCH": "journal.sqlite"}
    data = os.path.join(t.dir, "data")
    s = Server(t, data, env=env)
    quick = t.scene_file("quick.json", QUICK)
    ok = t.submit(s, quick)
    t.watch_events(s, ok)

    def health(server):
        return subprocess.run([t.client_bin, "--server", server.address, "health"],
                              capture_output=True, text=True).stdout.strip()

    def wait_health(server, want):
        deadline = time.time() + 30
        while health(server) != want:
            check(time.time() < deadline, f"health did not become {want}")
            time.sleep(0.2)

    job = t.submit(s, t.scene_file("long.json", long_scene(8.0)))
    t.wait_state(s, job, {"RUNNING"}, also=lambda j: "progress" in j)
    open(flag, "w").close()  # the disk is full
    wait_health(s, "NOT_SERVING")
    _, err = t.client(s, "submit", quick, expect=3)
    check("the journal cannot be written" in err, f"submit on a full disk: {err}")
    check(ok in t.client(s, "list")[0], "list failed on a full disk")
    j = t.wait_state(s, job, {"FAILED"}, timeout=120)
    check("the journal could not record the job succeeded" in j.get("error", ""),
          f"the job's error: {j.get('error')}")
    t.client(s, "fetch", ok, "-o", os.path.join(t.dir, "ok.h5"))
    check(s.proc.poll() is None, "the server died on a full disk")

    os.remove(flag)  # space returns
    wait_health(s, "SERVING")
    again = t.submit(s, quick)
    t.watch_events(s, again)
    s.stop()
    # The failure was journaled: the restarted server knows it.
    s = Server(t, data)
    j = t.job(s, job)
    check(j.get("state") == "FAILED" and "journal could not record" in j.get("error", ""),
          f"after the restart: {j.get('state')} {j.get('error')}")
    s.stop()

    # A restart on a full disk serves reads, and recovers without another.
    open(flag, "w").close()
    s = Server(t, data, env=env)
    check(ok in t.client(s, "list")[0] and health(s) == "NOT_SERVING", "restart on a full disk")
    t.client(s, "get", ok)
    t.client(s, "submit", quick, expect=3)
    os.remove(flag)
    wait_health(s, "SERVING")
    t.submit(s, quick)
    s.stop()
    print("journal_full: a full disk while running and at a restart: NOT_SERVING, reads served, "
          "submits UNAVAILABLE, the unjournaled job failed with the reason, recovered without a "
          "restart")


def stalled_engine(t):
    """An engine that stops reporting (SIGSTOP) is killed after --stall-timeout
    and its job resumed from its checkpoint; stalled again, the job fails
    saying so."""
    s = Server(t, os.path.join(t.dir, "data"), "--stall-timeout", "2", "--checkpoint-interval", "2")
    job = t.submit(s, t.scene_file("long.json", long_scene(1000.0)))
    ckpt = os.path.join(t.dir, "data", "jobs", job, "checkpoint.bin")
    t.wait_state(s, job, {"RUNNING"}, timeout=60,
                 also=lambda j: os.path.exists(ckpt) and j.get("progress", {}).get("phase") == "flow")
    first = s.children()
    check(len(first) == 1, f"engines: {first}")
    os.kill(first[0], signal.SIGSTOP)
    deadline = time.time() + 60
    while int(t.job(s, job).get("attempts", 0)) < 2:
        check(time.time() < deadline, "the stalled engine was not replaced")
        time.sleep(0.1)
    check(not os.path.exists(f"/proc/{first[0]}") or
          open(f"/proc/{first[0]}/stat").read().split()[2] == "Z", "the stalled engine lives on")
    check("no report from its engine" in s.log_text(), "no log line for the stall")
    t.wait_state(s, job, {"RUNNING"}, also=lambda j: len(s.children()) == 1)
    os.kill(s.children()[0], signal.SIGSTOP)
    j = t.wait_state(s, job, {"FAILED"}, timeout=60)
    check(j.get("error", "").startswith("the engine stalled: no report for 2 s"), f"error: {j.get('error')}")
    check(not s.children(), "an engine is left behind")
    s.stop()
    print(f"stalled_engine: job {job} stalled twice: killed, resumed from its checkpoint, then failed")


def delete_and_retention(t):
    """DeleteJob removes a finished job's files and keeps its record (fetch then
    FAILED_PRECONDITION; a running job cannot be deleted); --retention-days
    removes them by itself once a job is that old."""
    s = Server(t, os.path.join(t.dir, "data"), "--retention-days", "0.00003")  # 2.6 s
    quick = t.scene_file("quick.json", QUICK)
    long_job = t.submit(s, t.scene_file("long.json", long_scene(1000.0)))
    t.wait_state(s, long_job, {"RUNNING"})
    _, err = t.client(s, "delete", long_job, expect=7)
    check("cancel it first" in err, f"delete while running: {err}")
    t.client(s, "cancel", long_job)
    t.wait_state(s, long_job, {"CANCELLED"})
    job = t.submit(s, quick)
    t.watch_events(s, job)
    t.client(s, "delete", job)
    j = t.job(s, job)
    check(float(j.get("files_removed", 0)) > 0 and j.get("state") == "SUCCEEDED", f"after delete: {j}")
    check(not os.path.exists(os.path.join(t.dir, "data", "jobs", job)), "the job's directory stays")
    _, err = t.client(s, "fetch", job, "-o", os.path.join(t.dir, "gone.h5"), expect=7)
    check("were removed" in err, f"fetch after delete: {err}")
    check(job in t.client(s, "list")[0], "a deleted job is no longer listed")
    # Retention: the cancelled job's files go by themselves.
    deadline = time.time() + 30
    while os.path.exists(os.path.join(t.dir, "data", "jobs", long_job)):
        check(time.time() < deadline, "retention did not remove the old job's files")
        time.sleep(0.2)
    check(float(t.job(s, long_job).get("files_removed", 0)) > 0, "retention left files_removed 0")
    s.stop()
    print("delete_and_retention: DeleteJob and --retention-days remove files, keep records")


def damaged_journal(t):
    """A journal whose WAL is damaged (or lost) while the server is stopped:
    the server refuses to start, naming the job directories it does not know,
    instead of serving an empty list."""
    data = os.path.join(t.dir, "data")
    s = Server(t, data)
    quick = t.scene_file("quick.json", QUICK)
    jobs = [t.submit(s, quick) for _ in range(3)]
    for j in jobs:
        t.watch_events(s, j)
    s.stop(signal.SIGKILL)  # the last transactions are in the WAL only
    wal = os.path.join(data, "journal.sqlite-wal")
    check(os.path.getsize(wal) > 0, "no WAL after kill -9")
    with open(wal, "r+b") as f:  # damage a frame early in the log
        f.seek(32 + 24 + 100)
        f.write(os.urandom(64))
    r = subprocess.run([t.server_bin, "--listen", "127.0.0.1:0", "--data-dir", data],
                       capture_output=True, text=True, timeout=60)
    check(r.returncode != 0, f"the server started on a damaged journal:\n{r.stdout}{r.stderr}")
    text = r.stdout + r.stderr
    check("has no record of" in text or "is damaged" in text, f"no diagnosis: {text}")
    check(any(j in text for j in jobs) or "is damaged" in text, f"the job directories are not named: {text}")
    print(f"damaged_journal: refused to start: {text.strip().splitlines()[-1][:160]}...")


def hostile(t):
    """Issue 19's hostile requests through the real server (hostile_client, the
    raw stub): each refused with its field, nothing queued, the server alive."""
    s = Server(t, os.path.join(t.dir, "data"))
    r = subprocess.run([t.hostile_client, s.address], capture_output=True, text=True, timeout=300)
    print(r.stdout)
    check(r.returncode == 0, f"hostile_client:\n{r.stdout}{r.stderr}")
    check(s.proc.poll() is None, "the server died")
    log = s.log_text()
    check("\n[info] job j0 succeeded" not in log, "a label forged a log line")
    check(len(log) < 100000, f"the server logged {len(log)} bytes for refused requests")
    s.stop()


def storage_quota(t):
    """--max-storage-per-user: a user's results and unfinished jobs' estimates
    count against it; a submit over it is RESOURCE_EXHAUSTED until the user
    deletes results. (Tokens on loopback: no TLS needed there.)"""
    tokens = os.path.join(t.dir, "tokens")
    r = subprocess.run([t.server_bin, "make-token", "dana", "user", "--token-file", tokens],
                       capture_output=True, text=True)
    check(r.returncode == 0, f"make-token: {r.stderr}")
    dana = os.path.join(t.dir, "dana.token")
    with open(dana, "w") as f:
        f.write(r.stdout)
    # The quick channel's result is ~8 MB: room for one.
    s = Server(t, os.path.join(t.dir, "data"), "--token-file", tokens,
               "--max-storage-per-user", str(12 << 20))
    quick = t.scene_file("quick.json", QUICK)
    first = t.client(s, "--token-file", dana, "submit", quick)[0].strip()
    t.client(s, "--token-file", dana, "watch", first)
    _, err = t.client(s, "--token-file", dana, "submit", quick, expect=6)
    check("--max-storage-per-user" in err, f"over the quota: {err}")
    t.client(s, "--token-file", dana, "delete", first)
    second = t.client(s, "--token-file", dana, "submit", quick)[0].strip()
    t.client(s, "--token-file", dana, "watch", second)
    t.client(s, "--token-file", dana, "delete", second)
    s.stop()

    # Submitting and cancelling a big scene: cancelled jobs count too (their
    # requests in the journal, their directories), and each scene is kept once.
    s = Server(t, os.path.join(t.dir, "data2"), "--token-file", tokens,
               "--max-storage-per-user", str(40 << 20), "--max-concurrent", "1")
    big = json.loads(json.dumps(QUICK))
    big["name"] = "big-" + "x" * 100
    big["channel"].pop("counts")
    del big["channel"]  # a scene of explicit grains: 3 MB of JSON
    big["box"] = {"lo": {"x": 0, "y": 0, "z": 0}, "hi": {"x": 40, "y": 40, "z": 40}}
    big["grains"] = [{"position": {"x": 0.5 + (i % 39), "y": 0.5 + (i // 39) % 39, "z": 0.5 + i // 1521}}
                     for i in range(30000)]
    big["run"].update({"duration": 1000.0, "output_interval": 500.0})
    big_path = t.scene_file("big.json", big)
    journal = os.path.join(t.dir, "data2", "journal.sqlite")
    submitted = 0
    for _ in range(40):
        out, err = t.client(s, "--token-file", dana, "submit", big_path, expect=None)
        if "--max-storage-per-user" in err:
            break
        check(out.strip(), f"submit: {err}")
        t.client(s, "--token-file", dana, "cancel", out.strip())
        submitted += 1
    check(0 < submitted < 40, f"{submitted} big submits and cancels were taken under a 40 MiB quota")
    journal_bytes = sum(os.path.getsize(journal + x) for x in ("", "-wal") if os.path.exists(journal + x))
    check(journal_bytes < submitted * 1.5 * os.path.getsize(big_path) + (4 << 20),
          f"the journal holds {journal_bytes} bytes for {submitted} scenes of {os.path.getsize(big_path)}")
    s.stop()
    print(f"storage_quota: refused over --max-storage-per-user, accepted after a delete; "
          f"{submitted} cancelled big scenes filled the quota, the journal {journal_bytes >> 20} MiB")


def server_threads(server):
    with open(f"/proc/{server.proc.pid}/status") as f:
        return int(next(line for line in f if line.startswith("Threads:")).split()[1])


def cheap_calls(t):
    """Calls that are cheap to make cost the server little: FetchResult
    streams nobody reads hold no thread each (the callback API), and past
    --max-fetches-per-user one more is RESOURCE_EXHAUSTED; a job whose
    snapshots would make a large event log keeps its log within the bound
    (EventLog::kCompactBytes), and watchers coming back to it from sequence 1
    share one load of it (their CPU cost stays small)."""
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(t.client_bin))),
                                    "python"))
    import grpc
    from granflow.v1 import service_pb2, service_pb2_grpc
    s = Server(t, os.path.join(t.dir, "data"), "--max-fetches-per-user", "8")
    # Every field as a snapshot, on bins of 0.05 d: about 3 MB a frame, 41 frames.
    fields = "fraction_large,solids_fraction,ux,uy,speed,T,count_large,count_small"
    scene = json.loads(json.dumps(QUICK))
    scene["run"].update({"duration": 2.0, "output_interval": 0.05})
    job = t.submit(s, t.scene_file("snap.json", scene), "--snapshot-fields", fields, "--bin-size", "0.05")
    t.wait_state(s, job, {"SUCCEEDED"}, timeout=300)
    events = os.path.join(t.dir, "data", "jobs", job, "events.bin")
    bound = 2 * (16 << 20) + (1 << 20)
    check(os.path.getsize(events) <= bound, f"events.bin is {os.path.getsize(events)} bytes, over {bound}")
    check("compacted" in s.log_text(), "the event log was never compacted: the test did not test it")

    channel = grpc.insecure_channel(s.address)
    stub = service_pb2_grpc.GranflowStub(channel)
    # Watchers coming back from sequence 1: one load of the log, shared.
    c0 = server_cpu_seconds(s)
    for _ in range(32):
        for _ in stub.WatchJob(service_pb2.WatchJobRequest(id=job, from_sequence=1), timeout=30):
            pass
    used = server_cpu_seconds(s) - c0
    check(used < 3.0, f"32 watches from sequence 1 of a finished job took {used:.2f} CPU s")
    # Fetches nobody reads: no thread each, and a bound per user.
    idle = server_threads(s)
    calls = [stub.FetchResult(service_pb2.FetchResultRequest(id=job), timeout=60) for _ in range(8)]
    for c in calls:
        next(c)  # the first chunk is sent; then nobody reads
    time.sleep(1)
    held = server_threads(s)
    check(held <= idle + 4, f"8 unread fetches took the server from {idle} to {held} threads")
    try:
        next(stub.FetchResult(service_pb2.FetchResultRequest(id=job), timeout=30))
        raise Failure("a ninth fetch was served past --max-fetches-per-user 8")
    except grpc.RpcError as e:
        check(e.code() == grpc.StatusCode.RESOURCE_EXHAUSTED and "--max-fetches-per-user" in e.details(),
              f"the ninth fetch: {e.code()} {e.details()}")
    r = subprocess.run([t.client_bin, "--server", s.address, "--timeout", "3", "health"],
                       capture_output=True, text=True, timeout=10)
    check(r.stdout.strip() == "SERVING", f"health with the fetches open: {r.stdout}{r.stderr}")
    for c in calls:
        c.cancel()
    time.sleep(1)
    # Their slots are free again once they ended.
    out = os.path.join(t.dir, "again.h5")
    t.client(s, "fetch", job, "-o", out)
    channel.close()
    s.stop()
    print(f"cheap_calls: events.bin {os.path.getsize(events)} bytes, 32 replays {used:.2f} CPU s, "
          f"8 unread fetches {held - idle} more threads, the ninth refused")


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


def thousand_watchers(t):
    """1,000 watchers of one running job: each gets the job to its end (the
    same last event), and the server's threads stay bounded (a reactor per
    stream, not a thread: the blocking server held 313 threads for 300)."""
    s = Server(t, os.path.join(t.dir, "data"))
    job = t.submit(s, t.scene_file("long.json", long_scene(40.0)))
    t.wait_state(s, job, {"RUNNING"}, also=lambda j: "progress" in j)
    idle = server_threads(s)
    swarm = subprocess.Popen([t.watch_swarm, s.address, job, "1000"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    peak = idle
    while swarm.poll() is None:
        peak = max(peak, server_threads(s))
        time.sleep(0.1)
    out, err = swarm.communicate()
    check(swarm.returncode == 0, f"watch_swarm: {out}{err}")
    check(t.job(s, job).get("state") == "SUCCEEDED", "the watched job did not succeed")
    check(peak <= idle + 24, f"the server's threads went from {idle} to {peak} with 1,000 watchers")
    s.stop()
    print(f"thousand_watchers: {out.strip()}; server threads {idle} before, {peak} at most")


SCENARIOS = {f.__name__: f for f in (submit_watch_fetch, big_snapshot, watchers, cancel, errors, kill_restart,
                                      engine_crash, run_gone_bad, sigterm_resume, suggest_dt, study,
                                      identity, journal_full, stalled_engine,
                                      delete_and_retention, damaged_journal, hostile,
                                      storage_quota, thousand_watchers, partial_summary,
                                      parameter_study, health_port, disk_full_queued,
                                      read_only_jobs_dir, cheap_calls, bed_cache)}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("scenario", choices=sorted(SCENARIOS))
    p.add_argument("--server", required=True)
    p.add_argument("--client", required=True)
    p.add_argument("--workdir", required=True)
    p.add_argument("--fault-inject", help="fault_inject.so, for journal_full")
    p.add_argument("--hostile-client", help="hostile_client, for hostile")
    p.add_argument("--watch-swarm", help="watch_swarm, for thousand_watchers")
    args = p.parse_args()
    return run_scenario(SCENARIOS[args.scenario], Test(args))


def run_scenario(scenario, t):
    """Runs scenario(t): exit status 0, or 1 with the failure on stderr. A
    failed scenario leaves no server (nor, by PR_SET_PDEATHSIG, engine)
    behind. (tests/slurm/slurm_test.py runs its scenarios through it too.)"""
    try:
        scenario(t)
    except Failure as e:
        print(f"{t.scenario}: FAILED: {e}", file=sys.stderr)
        return 1
    finally:
        for server in t.servers:
            if server.proc.poll() is None:
                server.proc.kill()
                server.proc.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
