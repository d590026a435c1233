#!/usr/bin/python3
"""granflow-server with --executor slurm against a real single-node Slurm
(slurm_cluster.py: munged, slurmctld and slurmd from Debian's packages,
started for each scenario in its own directory and stopped after it).

    slurm_test.py SCENARIO --server BIN --client BIN --watch-swarm BIN --workdir DIR

The job directories (--jobs-dir) are under DIR/SCENARIO/shared, playing the
filesystem a cluster's service node and compute nodes share. Each result is
compared with the local executor's for the same scene and threads: the same
SHA-256, whatever Slurm did to the run on the way. Scenarios:

  submit_fetch   submit, watch (QUEUED with its Slurm job id, RUNNING, progress,
                 snapshots, SUCCEEDED), fetch, GetJob's slurm_job_id, Slurm's
                 COMPLETED; --max-concurrent bounds the jobs handed to Slurm
  cancel         cancel while Slurm holds the job (PENDING) and while it runs:
                 Slurm says CANCELLED, no engine is left
  requeue        `scontrol requeue` mid-run: the job resumes from its checkpoint
  time_limit     --slurm-time 1 (minute), shorter than the run: the engine is
                 signalled ahead of the limit, checkpoints, requeues itself,
                 over several allocations
  server_kill    kill -9 of the server while Slurm runs its job, a restart: it
                 re-attaches, and a watcher that reconnects sees every event
                 once
  engine_crash   SIGSEGV in the engine on the node: the job fails saying so
  node_down      the node set DOWN mid-run and back: Slurm requeues the job, it
                 resumes
  ranks          a job over 2 MPI ranks (--ntasks=2, mpiexec in the allocation),
                 requeued mid-run: it resumes over 2 ranks; a rank killed fails
                 its job, and no rank is left
"""
import argparse
import hashlib
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "server"))
import harness as st  # noqa: E402  (Server, the client helpers, the scenes)
import slurm_cluster  # noqa: E402

check = st.check
TERMINAL = {"SUCCEEDED", "FAILED", "CANCELLED"}


class Harness:
    """A scenario's Slurm, its slurm-executor server, and local reference runs."""

    def __init__(self, t, *server_flags):
        self.t = t
        self.cluster = slurm_cluster.SlurmCluster(os.path.join(t.dir, "slurm"))
        self.cluster.start()
        self.shared = os.path.join(t.dir, "shared")
        self.flags = ["--executor", "slurm", "--slurm-poll", "0.5", "--jobs-dir", self.shared,
                      "--checkpoint-interval", "5", *server_flags]
        self.server = self.start_server()

    def start_server(self):
        return st.Server(self.t, os.path.join(self.t.dir, "data"), *self.flags, env=self.cluster.env)

    def stop(self):
        if self.server.proc.poll() is None:
            self.server.stop()
        self.cluster.stop()
        for pid in engines_under(self.t.dir):  # none should be left; a failed scenario may leave one
            os.kill(pid, signal.SIGKILL)

    def reference_sha(self, scene_path):
        """The local executor's result for the scene (one thread, as here)."""
        local = st.Server(self.t, os.path.join(self.t.dir, "local"), "--checkpoint-interval", "5")
        job = self.t.submit(local, scene_path)
        j = self.t.wait_state(local, job, TERMINAL, timeout=600)
        check(j["state"] == "SUCCEEDED", f"the local reference run ended {j['state']}: {j.get('error')}")
        local.stop()
        return j["result_sha256"]

    def slurm_id(self, job):
        return self.t.job(self.server, job).get("slurm_job_id", "")

    def job_dir(self, job):
        return os.path.join(self.shared, job)

    def wait_slurm(self, slurm_id, states, timeout=120):
        deadline = time.time() + timeout
        while True:
            s = self.cluster.job_state(slurm_id)
            if s in states:
                return s
            check(time.time() < deadline, f"Slurm job {slurm_id} is {s!r} after {timeout} s, not {states}")
            time.sleep(0.2)

    def wait_progress(self, job, at_least, timeout=300):
        """Waits until the job has run `at_least` time units of its flow."""
        return self.t.wait_state(self.server, job, {"RUNNING"}, timeout=timeout,
                                 also=lambda j: j.get("progress", {}).get("phase") == "flow"
                                 and j["progress"].get("time", 0) >= at_least)


def engines_under(root):
    """granflow-engine processes working in a directory under `root`."""
    pids = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/comm") as f:
                if f.read().strip() != "granflow-engine":
                    continue
            if os.readlink(f"/proc/{pid}/cwd").startswith(os.path.abspath(root)):
                pids.append(int(pid))
        except OSError:
            pass
    return pids


def wait_no_engine(dir, timeout=30):
    deadline = time.time() + timeout
    while engines_under(dir):
        check(time.time() < deadline, f"an engine still runs in {dir} {timeout} s later")
        time.sleep(0.2)


def events_of(t, server, job, *extra):
    """`granflow watch --events` to the end (reconnecting across restarts)."""
    return subprocess.Popen([t.client_bin, "--server", server.address, "watch", job, "--events", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def states_in(events):
    return [e.get("state", "").upper() for e in events if e["kind"] == "job"]


def check_sequences(events, what):
    seqs = [e["seq"] for e in events]
    check(seqs == list(range(seqs[0], seqs[0] + len(seqs))) if seqs else False,
          f"{what}: sequence numbers not contiguous and unique: {seqs[:10]}...{seqs[-10:]}")


def same_result(h, job, reference, what):
    j = h.t.wait_state(h.server, job, TERMINAL, timeout=900)
    check(j["state"] == "SUCCEEDED", f"{what}: the job ended {j['state']}: {j.get('error')}")
    check(j["result_sha256"] == reference,
          f"{what}: result sha256 {j['result_sha256'][:16]} differs from the local run's {reference[:16]}")
    return j


# ---------------------------------------------------------------------------

def submit_fetch(t):
    h = Harness(t, "--max-concurrent", "2")
    try:
        scene = t.scene_file("long.json", st.long_scene(30.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene, "--snapshot-fields", "solids_fraction")
        events = st.parse_events(events_of(t, h.server, job).communicate(timeout=600)[0])
        kinds = [e["kind"] for e in events]
        check("progress" in kinds and "snapshot" in kinds, f"events: {sorted(set(kinds))}")
        states = states_in(events)
        check(states[-1] == "SUCCEEDED" and "RUNNING" in states, f"states seen: {states}")
        check_sequences(events, "watch")
        j = same_result(h, job, reference, "submit_fetch")
        sid = j.get("slurm_job_id", "")
        check(sid.isdigit(), f"GetJob's slurm_job_id is {sid!r}")
        out, _ = t.client(h.server, "get", job)
        check(any(line.split() == ["slurm", "job", sid] for line in out.splitlines()),
              f"`granflow get` does not show the Slurm job:\n{out}")
        check(h.cluster.job_state(sid) == "COMPLETED", f"Slurm says {h.cluster.job_state(sid)}")
        path = os.path.join(t.dir, "result.h5")
        t.client(h.server, "fetch", job, "-o", path)
        check(hashlib.sha256(open(path, "rb").read()).hexdigest() == reference,
              "the fetched file's sha256 differs")
        # --max-concurrent 2: three jobs, at most two in Slurm at once.
        quick = t.scene_file("quick.json", st.QUICK)
        jobs = [t.submit(h.server, quick, "--label", f"q{i}") for i in range(3)]
        most = 0
        while not all(t.job(h.server, x)["state"] in TERMINAL for x in jobs):
            most = max(most, len(h.cluster.jobs()))
            time.sleep(0.1)
        check(all(t.job(h.server, x)["state"] == "SUCCEEDED" for x in jobs), "a quick job failed")
        check(1 <= most <= 2, f"{most} jobs in Slurm at once with --max-concurrent 2")
        print(f"submit_fetch: Slurm job {sid} COMPLETED, sha256 {reference[:16]} as the local "
              f"executor's; {len(events)} events; at most {most} jobs in Slurm with --max-concurrent 2")
    finally:
        h.stop()


def cancel(t):
    h = Harness(t)
    try:
        # Both CPUs taken by another user's job: ours pends.
        blocker = h.cluster.run("sbatch", "--parsable", "--cpus-per-task=2", "--output=/dev/null",
                                "--wrap", "sleep 600").stdout.strip()
        h.wait_slurm(blocker, {"RUNNING"})
        job = t.submit(h.server, t.scene_file("long.json", st.long_scene(2000.0)))
        j = t.wait_state(h.server, job, {"QUEUED"}, also=lambda j: j.get("slurm_job_id"))
        pending = j["slurm_job_id"]
        check(h.cluster.job_state(pending) == "PENDING", f"Slurm says {h.cluster.job_state(pending)}")
        t.client(h.server, "cancel", job)
        j = t.wait_state(h.server, job, {"CANCELLED"}, timeout=30)
        h.wait_slurm(pending, {"CANCELLED"}, timeout=30)
        check(not os.path.exists(os.path.join(h.job_dir(job), "reports.bin")), "the pending job's engine ran")
        check("before it started" in j.get("error", ""), f"error: {j.get('error')}")
        h.cluster.run("scancel", blocker)
        # And while it runs.
        job = t.submit(h.server, t.scene_file("long.json", st.long_scene(2000.0)))
        h.wait_progress(job, 1.0)
        running = h.slurm_id(job)
        check(h.cluster.job_state(running) == "RUNNING", f"Slurm says {h.cluster.job_state(running)}")
        t.client(h.server, "cancel", job)
        j = t.wait_state(h.server, job, {"CANCELLED"}, timeout=60)
        h.wait_slurm(running, {"CANCELLED"}, timeout=30)
        wait_no_engine(h.job_dir(job))
        print(f"cancel: pending Slurm job {pending} and running Slurm job {running} CANCELLED, "
              "no engine left")
    finally:
        h.stop()


def requeue(t):
    h = Harness(t)
    try:
        scene = t.scene_file("long.json", st.long_scene(250.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        watch = events_of(t, h.server, job)
        h.wait_progress(job, 60.0)
        sid = h.slurm_id(job)
        h.cluster.scontrol("requeue", sid)
        j = same_result(h, job, reference, "requeue")
        events = st.parse_events(watch.communicate(timeout=60)[0])
        states = states_in(events)
        check(j["attempts"] >= 2, f"attempts {j['attempts']} after a requeue")
        check("QUEUED" in states[states.index("RUNNING"):], f"the requeue was not seen: states {states}")
        check_sequences(events, "watch")
        restarts = h.cluster.job_fields(sid).get("Restarts")
        print(f"requeue: Slurm job {sid} requeued mid-run (Restarts={restarts}), resumed, "
              f"{j['attempts']} starts, sha256 as the local run's; states {states}")
    finally:
        h.stop()


def time_limit(t):
    # Slurm signals 45 s before the 1-minute limit (up to a minute early, by
    # its timer's resolution; here 5 to 15 s into each allocation).
    h = Harness(t, "--slurm-time", "1", "--slurm-signal-lead", "45")
    try:
        scene = t.scene_file("long.json", st.long_scene(600.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        j = same_result(h, job, reference, "time_limit")
        sid = j["slurm_job_id"]
        restarts = int(h.cluster.job_fields(sid).get("Restarts", "0"))
        check(restarts >= 1, f"Slurm job {sid} ran in one allocation (Restarts={restarts}): "
                             "the run was not longer than the time limit")
        log = open(os.path.join(h.job_dir(job), "engine.log")).read()
        check(log.count("interrupted") + log.count("checkpoint") > 0, "engine.log shows no checkpoint stop")
        print(f"time_limit: a 1-minute limit, Slurm job {sid} in {restarts + 1} allocations, "
              f"{j['attempts']} engine starts, sha256 as the uninterrupted local run's")
    finally:
        h.stop()


def server_kill(t):
    h = Harness(t)
    try:
        scene = t.scene_file("long.json", st.long_scene(300.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        # A watcher across the kill: it watches again when the server is back
        # (same address) and must see every event once.
        watch = events_of(t, h.server, job)
        h.wait_progress(job, 50.0)
        sid = h.slurm_id(job)
        address = h.server.address
        h.server.stop(signal.SIGKILL)
        time.sleep(2)
        check(h.cluster.job_state(sid) == "RUNNING",
              f"Slurm job {sid} is {h.cluster.job_state(sid)} after the server was killed")
        check(engines_under(h.job_dir(job)), "no engine runs after the server was killed")
        h.flags += ["--listen", address]
        h.server = h.start_server()
        out, err = watch.communicate(timeout=900)
        check(watch.returncode == 0, f"the watcher across the kill exited {watch.returncode}: {err}\n"
                                     f"its last events: {out[-1500:]}")
        check("watching again from event" in err, f"the watcher did not reconnect: {err}")
        events = st.parse_events(out)
        check_sequences(events, "the watcher across the kill")
        check(states_in(events)[-1] == "SUCCEEDED", f"the watcher's last event: {events[-1]['line']}")
        j = same_result(h, job, reference, "server_kill")
        check(j["attempts"] == 1, f"attempts {j['attempts']}: the run was started again, not re-attached")
        check("re-attached" in h.server.log_text(), "the server log does not say it re-attached")
        print(f"server_kill: the server killed mid-run, Slurm job {sid} ran on; restarted, it "
              f"re-attached; the watcher saw {len(events)} events, each once; sha256 as the local run's")
    finally:
        h.stop()


def engine_crash(t):
    h = Harness(t)
    try:
        job = t.submit(h.server, t.scene_file("long.json", st.long_scene(2000.0)))
        h.wait_progress(job, 1.0)
        sid = h.slurm_id(job)
        engines = engines_under(h.job_dir(job))
        check(len(engines) == 1, f"engines: {engines}")
        os.kill(engines[0], signal.SIGSEGV)
        j = t.wait_state(h.server, job, TERMINAL, timeout=60)
        check(j["state"] == "FAILED" and "signal 11" in j.get("error", ""),
              f"{j['state']}: {j.get('error')}")
        slurm_state = h.wait_slurm(sid, {"FAILED", "COMPLETED"})
        print(f"engine_crash: SIGSEGV on the node failed the job ({j['error'].splitlines()[0]}); "
              f"Slurm says {slurm_state}")
    finally:
        h.stop()


def node_down(t):
    h = Harness(t)
    try:
        scene = t.scene_file("long.json", st.long_scene(250.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        h.wait_progress(job, 60.0)
        sid = h.slurm_id(job)
        node = h.cluster.node
        h.cluster.scontrol("update", f"nodename={node}", "state=down", "reason=granflow-test")
        t.wait_state(h.server, job, {"QUEUED"}, timeout=60)
        check(h.cluster.job_state(sid) == "PENDING", f"Slurm job {sid} is {h.cluster.job_state(sid)}")
        time.sleep(2)
        h.cluster.scontrol("update", f"nodename={node}", "state=resume")
        j = same_result(h, job, reference, "node_down")
        check(j["attempts"] >= 2, f"attempts {j['attempts']}")
        print(f"node_down: node DOWN mid-run: Slurm job {sid} requeued (QUEUED), node back, resumed, "
              f"{j['attempts']} starts, sha256 as the local run's")
    finally:
        h.stop()


def sbatch_fails(t):
    """sbatch failing (the controller away when a job is handed over): the job
    waits and is handed over again, and runs to the end; hostile text in its
    label never reaches sbatch or the batch script."""
    count = os.path.join(t.dir, "sbatch-calls")
    # Fails the first three calls as sbatch does with its controller down.
    wrapper = slurm_tools(t, sbatch_body=f"""n=$(cat {count} 2>/dev/null || echo 0); echo $((n + 1)) > {count}
if [ "$n" -lt 3 ]; then
  echo "sbatch: error: Batch job submission failed: Unable to contact slurm controller (connect failure)" >&2
  exit 1
fi
""")
    h = Harness(t, "--slurm-bin-dir", wrapper)
    try:
        scene = t.scene_file("quick.json", st.QUICK)
        reference = h.reference_sha(scene)
        label = "$(touch /tmp/granflow-pwned) `id` \"; rm -rf x #"
        job = t.submit(h.server, scene, "--label", label)
        j = same_result(h, job, reference, "sbatch_fails")
        check(int(open(count).read()) == 4, f"sbatch was called {open(count).read().strip()} times")
        log = h.server.log_text()
        check(log.count("could not take it") == 3, f"the retries in the log:\n{log[-2000:]}")
        script = open(os.path.join(h.job_dir(job), "engine.sbatch")).read()
        check("pwned" not in script and "rm -rf" not in script, "the label reached the batch script")
        check(not os.path.exists("/tmp/granflow-pwned"), "the label was run by a shell")
        print(f"sbatch_fails: 3 failed hand-overs waited out, the 4th ran; sha256 as the local "
              f"run's; the label stayed out of sbatch")
    finally:
        h.stop()


def slurm_tools(t, sbatch_body=None, scontrol_down_flag=None):
    """A --slurm-bin-dir of Slurm's own tools, sbatch or scontrol wrapped: a
    script to run before sbatch, or scontrol failing as it does while the
    controller is down, for as long as `scontrol_down_flag` exists."""
    wrapper = os.path.join(t.dir, "bin")
    os.makedirs(wrapper, exist_ok=True)
    real = {tool: subprocess.run(["which", tool], capture_output=True, text=True).stdout.strip()
            for tool in ("sbatch", "scancel", "scontrol")}
    bodies = {}
    if sbatch_body:
        bodies["sbatch"] = sbatch_body + f'exec {real["sbatch"]} "$@"\n'
    if scontrol_down_flag:
        bodies["scontrol"] = (f'if [ -e {scontrol_down_flag} ]; then\n'
                              '  echo "slurm_load_jobs error: Unable to contact slurm controller '
                              '(connect failure)" >&2; exit 1\nfi\n'
                              f'exec {real["scontrol"]} "$@"\n')
    for tool, path in real.items():
        target = os.path.join(wrapper, tool)
        if tool in bodies:
            with open(target, "w") as f:
                f.write("#!/bin/bash\n" + bodies[tool])
            os.chmod(target, 0o755)
        else:
            os.symlink(path, target)
    return wrapper


def controller_down(t):
    """slurmctld down for a while as the job runs (stopped for real, and
    scontrol failing as it does then): the server does not take the failed
    queries for the job's end; the job runs on and its result is the
    uninterrupted local run's."""
    down = os.path.join(t.dir, "controller-down")
    h = Harness(t, "--slurm-bin-dir", slurm_tools(t, scontrol_down_flag=down))
    try:
        scene = t.scene_file("long.json", st.long_scene(250.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        h.wait_progress(job, 40.0)
        engines = engines_under(h.job_dir(job))
        check(len(engines) == 1, f"engines: {engines}")
        # The engine held still too, so that the server, hearing no report,
        # asks Slurm (which cannot answer) rather than only reading reports.
        os.kill(engines[0], signal.SIGSTOP)
        # The flag first, so that no query started while slurmctld stops
        # waits on it for Slurm's message timeout (and sees no outage); it
        # goes when slurmctld answers again, for the same reason.
        open(down, "w").close()
        h.cluster.stop_controller()
        # Down until the server has met the outage (a query every 0.5 s; on a
        # loaded machine its first may come late), and 6 s at least.
        start = time.monotonic()
        while time.monotonic() - start < 60.0:
            if time.monotonic() - start >= 6.0 and "Slurm cannot be asked" in h.server.log_text():
                break
            time.sleep(0.5)
        outage = time.monotonic() - start
        log = h.server.log_text()
        check("Slurm cannot be asked" in log,
              f"the outage was not seen in {outage:.0f} s:\n{log[-2000:]}")
        check(t.job(h.server, job).get("state") == "RUNNING",
              f"with slurmctld down the job is {t.job(h.server, job).get('state')}")
        os.kill(engines[0], signal.SIGCONT)
        h.cluster.start_controller()
        os.remove(down)
        j = same_result(h, job, reference, "controller_down")
        print(f"controller_down: slurmctld down {outage:.0f} s mid-run; the job ran on (attempts "
              f"{j['attempts']}), sha256 as the local run's")
    finally:
        h.stop()


def damaged_reports(t):
    """The report file damaged on the shared filesystem while the job runs
    (garbage appended where the next report goes): the run is stopped and
    the job resumes from its checkpoint with a new report file, the damaged
    one kept; its result is the uninterrupted local run's."""
    h = Harness(t)
    try:
        scene = t.scene_file("long.json", st.long_scene(250.0))
        reference = h.reference_sha(scene)
        job = t.submit(h.server, scene)
        h.wait_progress(job, 40.0)
        with open(os.path.join(h.job_dir(job), "reports.bin"), "ab") as f:
            f.write(b"\xff" * 12)  # a length no report has
        j = same_result(h, job, reference, "damaged_reports")
        check(os.path.exists(os.path.join(h.job_dir(job), "reports.bin.damaged-1")),
              "the damaged report file was not kept")
        check(j["attempts"] >= 2, f"attempts {j['attempts']}: the job did not resume")
        print(f"damaged_reports: the report file damaged mid-run; resumed from its checkpoint "
              f"({j['attempts']} starts), sha256 as the local run's")
    finally:
        h.stop()


def ranks(t):
    """A job over 2 MPI ranks: sbatch --ntasks=2, mpiexec in the allocation;
    requeued mid-run, it resumes over 2 ranks and succeeds with every frame."""
    h = Harness(t, "--max-ranks-per-job", "2")
    try:
        job = t.submit(h.server, t.scene_file("long.json", st.long_scene(60.0)), "--ranks", "2")
        h.wait_progress(job, 10.0)
        sid = h.slurm_id(job)
        fields = h.cluster.job_fields(sid)
        check(fields.get("NumTasks") == "2", f"Slurm job {sid}: NumTasks {fields.get('NumTasks')}")
        h.cluster.scontrol("requeue", sid)
        j = t.wait_state(h.server, job, TERMINAL, timeout=600)
        check(j["state"] == "SUCCEEDED", f"{j['state']}: {j.get('error')}")
        check(j["attempts"] >= 2, f"attempts {j['attempts']} after a requeue")
        log = open(os.path.join(h.job_dir(job), "engine.log")).read()
        check(log.count("flow split over 2 ranks") >= 2, "engine.log: not split over 2 ranks twice")
        path = os.path.join(t.dir, "ranks.h5")
        t.client(h.server, "fetch", job, "-o", path)
        import h5py
        with h5py.File(path, "r") as f:
            frames = f["particles/all/position/value"].shape[0]
        check(frames == 61, f"{frames} frames, not 61")
        # A rank killed: mpiexec ends the other, the job fails as an engine crash.
        crash = t.submit(h.server, t.scene_file("long2.json", st.long_scene(2000.0)), "--ranks", "2")
        h.wait_progress(crash, 1.0)
        engines = engines_under(h.job_dir(crash))
        check(len(engines) == 2, f"ranks on the node: {engines}")
        os.kill(engines[1], signal.SIGKILL)
        k = t.wait_state(h.server, crash, TERMINAL, timeout=120)
        check(k["state"] == "FAILED", f"{k['state']} after a rank was killed: {k.get('error')}")
        wait_no_engine(h.job_dir(crash))
        print(f"ranks: Slurm job {sid} with 2 tasks, requeued mid-run, resumed over 2 ranks, "
              f"{j['attempts']} starts, {frames} frames; a rank killed failed job {crash} "
              f"({k.get('error', '').splitlines()[0]}) and left no rank")
    finally:
        h.stop()


SCENARIOS = {f.__name__: f for f in (ranks, submit_fetch, cancel, requeue, time_limit, server_kill,
                                      engine_crash, node_down, sbatch_fails, controller_down,
                                      damaged_reports)}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("scenario", choices=sorted(SCENARIOS))
    p.add_argument("--server", required=True)
    p.add_argument("--client", required=True)
    p.add_argument("--workdir", required=True)
    args = p.parse_args()
    why = slurm_cluster.available()
    if why:
        print(f"{args.scenario}: cannot start a Slurm here: {why}", file=sys.stderr)
        return 1
    t = st.Test(argparse.Namespace(server=args.server, client=args.client, workdir=args.workdir,
                                   scenario=args.scenario, fault_inject=None, hostile_client=None,
                                   watch_swarm=None))
    return st.run_scenario(SCENARIOS[args.scenario], t)


if __name__ == "__main__":
    sys.exit(main())
