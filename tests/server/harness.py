"""What the server's end-to-end scenarios share: the scenes, the server and the
client as a test drives them, the checks, and run_scenario. tests/slurm/slurm_test.py
uses it too."""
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


def file_digests(server, t, job, stem):
    """SHA-256 of a job's result and its two sidecars, fetched as STEM.*"""
    out = {}
    for kind, suffix in (("h5", ".h5"), ("xdmf", ".xdmf"), ("average.xdmf", ".average.xdmf")):
        path = os.path.join(t.dir, stem + suffix)
        t.client(server, "fetch", job, "-o", path, "--file", kind)
        with open(path, "rb") as f:
            out[kind] = hashlib.sha256(f.read()).hexdigest()
    return out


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


def server_threads(server):
    with open(f"/proc/{server.proc.pid}/status") as f:
        return int(next(line for line in f if line.startswith("Threads:")).split()[1])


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
