"""Faults and limits: a full disk, a read-only jobs directory, a full journal, a stalled
engine, deletion and retention, a damaged journal, storage quotas, a thousand watchers."""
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

from harness import QUICK, Server, bounded, check, long_scene, server_cpu_seconds, server_threads  # noqa: F401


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


SCENARIOS = (disk_full_queued, read_only_jobs_dir, journal_full, stalled_engine,
             delete_and_retention, damaged_journal, storage_quota, thousand_watchers)
