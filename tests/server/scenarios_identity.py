"""Who may do what: TLS and accounts, the health-only port, hostile requests, and the
bounded cost of cheap calls."""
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
    long_scene,
    make_certificates,
    server_cpu_seconds,
    server_threads)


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


SCENARIOS = (identity, health_port, hostile, cheap_calls)
