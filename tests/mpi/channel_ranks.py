#!/usr/bin/python3
"""The channel's whole protocol over MPI ranks (granflow-engine-mpi, run/ranks.hpp).

A small channel (600 grains, B = 3) is run to t = 12:
  - in one process (granflow-engine) from eight fill seeds, the first four also
    with checkpoints: the spread (at every frame, the 99.5% prediction interval
    of one more run from those twelve, at least +- 10%);
  - on 1 rank of granflow-engine-mpi: the very file of one process, byte for byte;
  - on 2 and 3 ranks (the settling and the flow split over them): the discharge
    at every frame within the seeds' spread, the grains all there once each in
    every frame;
  - on 2 ranks from the bed the first 2-rank run stored in a bed cache, rank 1
    working where it cannot see the cache: that run's file, byte for byte;
  - on 3 ranks killed (SIGKILL to every rank) after a checkpoint of the flow,
    then resumed from copies of that checkpoint: on 3 ranks (ranks 1 and 2
    working where they cannot see it) the file of the 3-rank run never
    stopped, byte for byte; on 2 ranks and in one process
    without MPI: both end with every frame, the discharge within the spread;
  - on 2 ranks with a step above the integrator's limit: the health check's
    exit code and diagnostic on every rank alike, no MPI_Abort;
  - on 2 ranks with a settling that runs out of time: every rank fails, with
    channel.settle_max_time named.

usage: channel_ranks.py ENGINE ENGINE_MPI MPIEXEC WORKDIR
"""
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import time

import h5py

ENGINE, ENGINE_MPI, MPIEXEC, WORK = sys.argv[1:5]
DURATION, EVERY = 12.0, 2.0
FRAMES = int(DURATION / EVERY) + 1
GRAINS = 600
failures = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what, flush=True)
    if not ok:
        failures.append(what)


def scene(seed):
    text = subprocess.run([ENGINE, "preset", "no-insert", "--depth", "3"], check=True,
                          capture_output=True, text=True).stdout
    s = json.loads(text)
    s["name"] = "channel-ranks"
    s["channel"].update(width=16, height=20, slot_width=4, seed=seed)
    s["channel"]["counts"] = [{"species": "large", "count": GRAINS // 2},
                              {"species": "small", "count": GRAINS // 2}]
    s["run"].update(duration=DURATION, output_interval=EVERY)
    path = os.path.join(WORK, f"seed{seed}.json")
    with open(path, "w") as f:
        json.dump(s, f)
    return path


def mpi(ranks, *args):
    return [MPIEXEC, "-n", str(ranks), "--oversubscribe", "--bind-to", "none", ENGINE_MPI, *args]


def mpi_apart(ranks, lead_dir, other_dir, *args):
    """`ranks` ranks, rank 0 working in lead_dir and the others in other_dir: with
    relative paths for the files, the others see none of rank 0's (no shared file
    system but the scene's)."""
    return [MPIEXEC, "--oversubscribe", "--bind-to", "none",
            "-n", "1", "-wdir", lead_dir, ENGINE_MPI, *args, ":",
            "-n", str(ranks - 1), "-wdir", other_dir, ENGINE_MPI, *args]


def run(cmd, cwd, log):
    with open(os.path.join(cwd, log), "w") as out:
        rc = subprocess.run(cmd, cwd=cwd, stdout=out, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        with open(os.path.join(cwd, log)) as f:
            print(f.read()[-3000:])
    return rc


def discharge(path):
    with h5py.File(path, "r") as f:
        return list(f["observables/discharged_grains/value"][:])


def every_grain_once(path):
    """The file's grains are its ids 0..N-1, each with a finite position in every frame."""
    with h5py.File(path, "r") as f:
        ids = list(f["particles/all/id"][:])
        x = f["particles/all/position/value"][:]
    return ids == list(range(GRAINS)) and x.shape == (FRAMES, GRAINS, 3) and bool((abs(x) < 1e3).all())


def main():
    shutil.rmtree(WORK, ignore_errors=True)
    os.makedirs(WORK)
    # The spread: eight fill seeds, the first four also with checkpoints
    # every 2 (a checkpoint's rebuild moves a run's last bits, and this small
    # channel is chaotic enough that its early discharge then differs by 20%).
    # The runs over ranks settle their own beds (another sum order, so
    # another bed): each is one more draw of what the seeds give, so the band
    # is the prediction interval of one more run, mean +- t s sqrt(1 + 1/n)
    # (t: Student's 99.75% quantile at n - 1 = 11 degrees of freedom).
    one = []
    flags = ["--threads", "1", "--checkpoint", "ck", "--checkpoint-interval", "2"]
    for seed in range(1, 9):
        for checkpoints in (False, True) if seed <= 4 else (False,):
            d = os.path.join(WORK, f"one-seed{seed}" + ("-checkpoints" if checkpoints else ""))
            os.makedirs(d)
            cmd = [ENGINE, "run", scene(seed), "-o", "out.h5"]
            rc = run(cmd + (flags if checkpoints else ["--threads", "1"]), d, "log")
            check(rc == 0, f"one process, seed {seed}{', checkpoints' if checkpoints else ''}: "
                           f"exit {rc}")
            one.append(discharge(os.path.join(d, "out.h5")))
    check(all(len(s) == FRAMES for s in one), f"one process: {FRAMES} frames each")
    band = []
    n, t = len(one), 3.497
    assert n == 12, n
    for k in range(FRAMES):
        values = [s[k] for s in one]
        mean = statistics.mean(values)
        half = max(t * statistics.stdev(values) * (1.0 + 1.0 / n) ** 0.5, 0.1 * mean, 5.0)
        band.append((mean - half, mean + half))
    print("discharge of the seeds by frame:", [[int(v) for v in s] for s in one])

    def within_spread(path, what):
        got = discharge(path)
        check(len(got) == FRAMES, f"{what}: {FRAMES} frames (got {len(got)})")
        outside = [(k, got[k], band[k]) for k in range(min(len(got), FRAMES))
                   if not band[k][0] <= got[k] <= band[k][1]]
        check(not outside, f"{what}: discharge {[int(v) for v in got]} within the seeds' "
                           f"spread at every frame (outside: {outside})")
        check(every_grain_once(path), f"{what}: every grain once in every frame")

    seed1 = scene(1)
    d = os.path.join(WORK, "mpi-1")
    os.makedirs(d)
    rc = run(mpi(1, "run", seed1, "-o", "out.h5", "--threads", "1"), d, "log")
    check(rc == 0, f"1 rank: exit {rc}")
    with open(os.path.join(d, "out.h5"), "rb") as a, \
            open(os.path.join(WORK, "one-seed1", "out.h5"), "rb") as b:
        check(a.read() == b.read(), "1 rank: the file of one process, byte for byte")

    # The 2-rank run settles its bed into a cache (over ranks each snapshot
    # joins and splits the run again, so its trajectory is not that of a run
    # without the cache); a second 2-rank run reuses that bed and writes the
    # same file, byte for byte.
    beds = os.path.join(WORK, "beds")
    for ranks in (2, 3):
        d = os.path.join(WORK, f"mpi-{ranks}")
        os.makedirs(d)
        cache = ["--bed-cache", beds] if ranks == 2 else []
        rc = run(mpi(ranks, "run", seed1, "-o", "out.h5", "--threads", "1", *cache), d, "log")
        check(rc == 0, f"{ranks} ranks: exit {rc}")
        with open(os.path.join(d, "log")) as f:
            log = f.read()
        check(f"settling split over {ranks} ranks" in log, f"{ranks} ranks: the settling split")
        check(f"flow split over {ranks} ranks" in log, f"{ranks} ranks: the flow split")
        if cache:
            check("bed cache: stored bed" in log, f"{ranks} ranks: the bed stored in the cache")
        within_spread(os.path.join(d, "out.h5"), f"{ranks} ranks")
    # Rank 1 works where it sees no bed (the cache path is relative): rank 0
    # takes the bed and sends it what it needs.
    d = os.path.join(WORK, "mpi-2-bed")
    os.makedirs(d)
    elsewhere = os.path.join(WORK, "elsewhere", "empty")
    os.makedirs(elsewhere)
    rc = run(mpi_apart(2, d, elsewhere, "run", seed1, "-o", "out.h5", "--threads", "1",
                       "--bed-cache", os.path.join("..", "beds")), d, "log")
    with open(os.path.join(d, "log")) as f:
        log = f.read()
    check(rc == 0 and "bed cache: reusing bed" in log, f"2 ranks again: the bed reused (exit {rc})")
    with open(os.path.join(d, "out.h5"), "rb") as a, \
            open(os.path.join(WORK, "mpi-2", "out.h5"), "rb") as b:
        check(a.read() == b.read(), "2 ranks from the cached bed: the file of the run that "
                                    "settled it, byte for byte")

    # Killed after a checkpoint of the flow, every rank at once; resumed on
    # 3 ranks it writes the file of the 3-rank run never stopped, byte for
    # byte (at every checkpoint the run joins and splits again from the state
    # the checkpoint holds, as the resumed run splits it; without that this
    # one differed, while a 2-rank one happened to agree), and on 2 ranks and
    # in one process a file within the spread.
    straight = os.path.join(WORK, "mpi-3-checkpoints")
    os.makedirs(straight)
    rc = run(mpi(3, "run", seed1, "-o", "out.h5", *flags), straight, "log")
    check(rc == 0, f"3 ranks with checkpoints: exit {rc}")
    d = os.path.join(WORK, "killed")
    os.makedirs(d)
    with open(os.path.join(d, "log"), "w") as out:
        p = subprocess.Popen(mpi(3, "run", seed1, "-o", "out.h5", *flags), cwd=d, stdout=out,
                             stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.time() + 600
    while time.time() < deadline and p.poll() is None:
        with open(os.path.join(d, "log")) as f:
            if "(flow t " in f.read():
                break
        time.sleep(0.2)
    check(p.poll() is None, "3 ranks: still running after a checkpoint of the flow")
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait()
    for name, cmd in (("3 ranks", mpi(3, "run", seed1, "-o", "out.h5", *flags, "--resume")),
                      ("2 ranks", mpi(2, "run", seed1, "-o", "out.h5", *flags, "--resume")),
                      ("one process", [ENGINE, "run", seed1, "-o", "out.h5", *flags,
                                       "--resume"])):
        r = os.path.join(WORK, "resumed-" + name.replace(" ", "-"))
        os.makedirs(r)
        for f in ("out.h5", "ck"):
            shutil.copy(os.path.join(d, f), r)
        if name == "3 ranks":
            # Ranks 1 and 2 work where there is no checkpoint: rank 0 reads it,
            # and sends them what they need of it.
            cmd = mpi_apart(3, r, elsewhere, *cmd[cmd.index(ENGINE_MPI) + 1:])
        rc = run(cmd, r, "log")
        check(rc == 0, f"3-rank checkpoint resumed on {name}: exit {rc}")
        with open(os.path.join(r, "log")) as f:
            check("resuming from ck" in f.read(), f"3-rank checkpoint resumed on {name}: resumed")
        within_spread(os.path.join(r, "out.h5"), f"3-rank checkpoint resumed on {name}")
        if name == "3 ranks":
            with open(os.path.join(r, "out.h5"), "rb") as a, \
                    open(os.path.join(straight, "out.h5"), "rb") as b:
                check(a.read() == b.read(), "3-rank checkpoint resumed on 3 ranks: the file of "
                                            "the 3-rank run never stopped, byte for byte")

    # Gone bad on 2 ranks: a step above the integrator's limit (the guard let
    # through with run.time_step_fraction 1) fails the health check on every
    # rank at the same check, so the run ends with the check's exit code and
    # rank 0's diagnostic, not an MPI_Abort.
    with open(seed1) as f:
        s = json.load(f)
    s["run"].update(time_step=1e-3, time_step_fraction=1.0)
    bad = os.path.join(WORK, "unstable.json")
    with open(bad, "w") as f:
        json.dump(s, f)
    d = os.path.join(WORK, "unstable")
    os.makedirs(d)
    rc = run(mpi(2, "run", bad, "-o", "out.h5", "--threads", "1"), d, "log")
    with open(os.path.join(d, "log")) as f:
        log = f.read()
    check(rc == 3, f"2 ranks, unstable step: the health check's exit code 3 (got {rc})")
    check("the run went bad at step" in log and "MPI_ABORT" not in log,
          "2 ranks, unstable step: the diagnostic, and no MPI_Abort")

    # A settling that runs out of time: rank 0 finds it at a check of the
    # joined set, and the other ranks, which hold no grain, take the time-out
    # from its report and fail alike; a rank left out would wait for ever in
    # the split that follows.
    s["run"].update(time_step=1e-4, time_step_fraction=0.1)
    s["channel"]["settle_max_time"] = 0.6
    late = os.path.join(WORK, "late.json")
    with open(late, "w") as f:
        json.dump(s, f)
    d = os.path.join(WORK, "late")
    os.makedirs(d)
    began = time.time()
    with open(os.path.join(d, "log"), "w") as out:
        try:
            rc = subprocess.run(mpi(2, "run", late, "-o", "out.h5", "--threads", "1"), cwd=d,
                                stdout=out, stderr=subprocess.STDOUT, timeout=300).returncode
        except subprocess.TimeoutExpired:
            rc = None
    with open(os.path.join(d, "log")) as f:
        log = f.read()
    check(rc not in (None, 0), f"2 ranks, settling out of time: a failure (exit {rc}, "
          f"{time.time() - began:.0f} s; None: still running after 300 s)")
    check("channel.settle_max_time" in log, "2 ranks, settling out of time: the error named")

    if failures:
        print(f"{len(failures)} failed")
        return 1
    print("all passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
