"""A real single-node Slurm for the tests, from Debian's packages (slurm-wlm,
munge), in a temporary directory: its own munge key and munged socket, a
generated slurm.conf for this host on free ports, slurmctld and slurmd in the
foreground as this test's children, stopped by stop() (or at exit).

    with SlurmCluster(dir) as c:
        c.env          # SLURM_CONF for sbatch, squeue, scontrol, the server
        c.scontrol("show", "job", "-o", "12")
        c.job_state("12")

Needs root (slurmd runs jobs as their user) and nothing installed by hand:
scripts/setup.sh installs the packages; no system service is used.
"""
import atexit
import os
import shutil
import signal
import socket
import subprocess
import time

SBIN = "/usr/sbin"


def free_ports(n):
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def available():
    """Why a Slurm cannot be started here ("" when it can)."""
    for tool in ("munged", "slurmctld", "slurmd"):
        if not os.path.exists(os.path.join(SBIN, tool)):
            return f"{SBIN}/{tool} is missing (scripts/setup.sh installs munge, slurmctld, slurmd)"
    if not shutil.which("sbatch"):
        return "sbatch is missing (scripts/setup.sh installs slurm-client)"
    if os.geteuid() != 0:
        return "slurmd must run as root"
    return ""


class SlurmCluster:
    def __init__(self, root, cpus=2, cred_expire=10):
        self.root = os.path.abspath(root)
        self.node = "granflow-node"
        self.cpus = cpus
        self.procs = []
        shutil.rmtree(self.root, ignore_errors=True)
        for d in ("munge", "state", "spool", "log"):
            os.makedirs(os.path.join(self.root, d))
        os.chmod(os.path.join(self.root, "munge"), 0o700)
        self.socket = os.path.join(self.root, "munge", "munge.socket")
        self.conf = os.path.join(self.root, "slurm.conf")
        self.env = dict(os.environ, SLURM_CONF=self.conf)
        ctl_port, node_port = free_ports(2)
        # A requeued job may start again after cred_expire + 1 s (Slurm's
        # default 120 s is for real clusters).
        conf = f"""# granflow tests: one node, this host, temporary paths.
ClusterName=granflowtest
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={ctl_port}
SlurmdPort={node_port}
AuthType=auth/munge
AuthInfo=socket={self.socket},cred_expire={cred_expire}
CredType=cred/munge
SlurmUser=root
SlurmdUser=root
StateSaveLocation={self.root}/state
SlurmdSpoolDir={self.root}/spool
SlurmctldPidFile={self.root}/slurmctld.pid
SlurmdPidFile={self.root}/slurmd.pid
SlurmctldLogFile={self.root}/log/slurmctld.log
SlurmdLogFile={self.root}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=1
JobRequeue=1
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=600
KillWait=5
Waittime=0
SchedulerParameters=sched_interval=1
NodeName={self.node} NodeHostname={socket.gethostname()} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=4000 State=UNKNOWN
PartitionName=test Nodes={self.node} Default=YES MaxTime=INFINITE State=UP
"""
        with open(self.conf, "w") as f:
            f.write(conf)

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()

    def _daemon(self, argv, name):
        log = open(os.path.join(self.root, "log", name + ".out"), "w")
        p = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def start(self, timeout=60):
        atexit.register(self.stop)
        key = os.path.join(self.root, "munge", "munge.key")
        with open(key, "wb") as f:
            f.write(os.urandom(1024))
        os.chmod(key, 0o400)
        self._daemon([f"{SBIN}/munged", "-F", "-f", f"--socket={self.socket}", f"--key-file={key}",
                      f"--pid-file={self.root}/munge/munged.pid",
                      f"--log-file={self.root}/log/munged.log",
                      f"--seed-file={self.root}/munge/munged.seed"], "munged")
        self._wait(lambda: os.path.exists(self.socket), timeout, "munged did not open its socket")
        self.start_controller(timeout)
        self._daemon([f"{SBIN}/slurmd", "-D", "-f", self.conf, "-N", self.node], "slurmd")
        self._wait(lambda: self.node_state() == "idle", timeout, "the node did not become idle")

    def start_controller(self, timeout=60):
        """slurmctld (again, after stop_controller: it takes its state up from
        StateSaveLocation, the jobs that ran on meanwhile included)."""
        self.ctld = self._daemon([f"{SBIN}/slurmctld", "-D", "-i", "-f", self.conf], "slurmctld")
        self._wait(lambda: self.run("scontrol", "ping").returncode == 0, timeout,
                   "slurmctld does not answer")

    def stop_controller(self):
        """The controller down (SIGTERM: it saves its state); the node and its jobs run on."""
        os.killpg(self.ctld.pid, signal.SIGTERM)
        self.ctld.wait(timeout=30)
        self.procs.remove(self.ctld)

    def _wait(self, cond, timeout, what):
        deadline = time.time() + timeout
        while not cond():
            for p in self.procs:
                if p.poll() is not None:
                    raise RuntimeError(f"{what}: {p.args[0]} exited with {p.returncode}\n" + self.logs())
            if time.time() > deadline:
                raise RuntimeError(f"{what} within {timeout} s\n" + self.logs())
            time.sleep(0.2)

    def logs(self, lines=30):
        out = []
        for name in ("slurmctld.log", "slurmd.log", "slurmctld.out", "slurmd.out", "munged.log"):
            path = os.path.join(self.root, "log", name)
            if os.path.exists(path):
                with open(path, errors="replace") as f:
                    out.append(f"--- {name}\n" + "".join(f.readlines()[-lines:]))
        return "\n".join(out)

    def run(self, tool, *args, check=False):
        return subprocess.run([tool, *args], capture_output=True, text=True, env=self.env, check=check,
                              timeout=60)

    def scontrol(self, *args):
        r = self.run("scontrol", *args)
        if r.returncode != 0:
            raise RuntimeError(f"scontrol {' '.join(args)}: {r.stdout}{r.stderr}")
        return r.stdout

    def job_fields(self, job_id):
        r = self.run("scontrol", "show", "job", "-o", str(job_id))
        if r.returncode != 0:
            return {}
        return dict(w.split("=", 1) for w in r.stdout.split() if "=" in w)

    def job_state(self, job_id):
        return self.job_fields(job_id).get("JobState", "")

    def node_state(self):
        r = self.run("sinfo", "-h", "-n", self.node, "-o", "%T")
        return r.stdout.strip().rstrip("*~#") if r.returncode == 0 else ""

    def jobs(self):
        """Slurm job ids it holds that have not ended (squeue)."""
        r = self.run("squeue", "-h", "-o", "%i %T")
        return dict(line.split() for line in r.stdout.splitlines() if line.strip())

    def stop(self):
        """Stops the daemons and any job step they left (their sessions)."""
        if self.procs:
            self.run("scancel", "--full", "--user=root")
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
        self.procs = []
