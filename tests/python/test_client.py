"""granflow for Python against the real server on loopback: submit, wait,
snapshots, fetch, cancel, list, suggest_time_step and the errors; load()
against the same file read with h5py."""
import hashlib
import os
import subprocess
import time

import grpc
import h5py
import numpy as np
import pytest

import granflow
from conftest import Server, long_scene


def test_submit_snapshots_wait_fetch_load(server, quick, tmp_path):
    c = granflow.Client(server.address, timeout=10)
    job = c.submit(quick, snapshot_fields=["solids_fraction", "ux"], label="py e2e")
    assert job.id and job.info.label == "py e2e"
    snaps = list(job.snapshots())
    # Frames every 0.1 over 1 time unit: 11 snapshots, whole and in order.
    assert [s.frame for s in snaps] == list(range(11))
    assert np.allclose([s.time for s in snaps], np.arange(11) * 0.1)
    for s in snaps:
        assert set(s.fields) == {"solids_fraction", "ux"}
        assert s["solids_fraction"].shape == (6, 4)  # 12 x 8 d_p in bins of 2
        assert s.units["ux"] == "sqrt(g d_p)"
    assert job.wait(progress=True) == granflow.JobState.SUCCEEDED  # the bar over a replay
    assert job.state == granflow.JobState.SUCCEEDED

    path = job.fetch(tmp_path / "result.h5")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert digest == job.info.result_sha256
    # The snapshots are the file's fields at their frames, bit for bit.
    with h5py.File(path, "r") as f:
        for s in snaps:
            np.testing.assert_array_equal(s["solids_fraction"],
                                          f["fields/solids_fraction/value"][s.frame])
            np.testing.assert_array_equal(s["ux"], f["fields/ux/value"][s.frame])
        np.testing.assert_array_equal(snaps[0].x_edges, f["fields"].attrs["x_edges"])

    # load() gives what h5py reads, as xarray and pandas.
    r = granflow.load(path)
    with h5py.File(path, "r") as f:
        ds = r.fields
        assert ds["T"].dims == ("time", "y", "x")
        np.testing.assert_array_equal(ds["T"].values, f["fields/T/value"][()])
        np.testing.assert_array_equal(ds["time"].values, f["fields/T/time"][()])
        np.testing.assert_array_equal(ds["x"].values, [1, 3, 5, 7])
        assert ds["uy"].attrs["unit"] == "sqrt(g d_p)"
        a = r.averages
        np.testing.assert_array_equal(a["solids_fraction"].values,
                                      f["fields_average/solids_fraction/mean"][()])
        np.testing.assert_array_equal(a["solids_fraction_half_width"].values,
                                      f["fields_average/solids_fraction/half_width"][()])
        np.testing.assert_array_equal(a["t_first"].values, f["fields_average/ux/t_first"][()])
        obs = r.observables
        np.testing.assert_array_equal(obs["kinetic_energy"].values,
                                      f["observables/kinetic_energy/value"][()])
        np.testing.assert_array_equal(obs.index.values, f["observables/kinetic_energy/time"][()])
        assert obs.attrs["units"]["kinetic_energy"] == "reduced"
        assert "fit_b" in r.observable_attrs("exit_difference")
        e = r.series("exit_difference")  # on its own times, with the fit
        np.testing.assert_array_equal(e.values, f["observables/exit_difference/value"][()])
        np.testing.assert_array_equal(e.index.values, f["observables/exit_difference/time"][()])
        assert e.attrs["fit_b"] == f["observables/exit_difference"].attrs["fit_b"]
        assert r.series("no_such_observable") is None
        np.testing.assert_array_equal(a["x_edge"].values, f["fields_average"].attrs["x_edges"])
        # The scalars beside a window's mean, under their path.
        beside = "solids_fraction/free_surface/theta_left_deg"
        assert a[beside].dims == ("window",)
        np.testing.assert_array_equal(a[beside].values, f["fields_average/" + beside][()])
        p = r.particles
        assert p["position"].shape == f["particles/all/position/value"].shape
        np.testing.assert_array_equal(p["position"][3], f["particles/all/position/value"][3])
        np.testing.assert_array_equal(p["diameter"][()], f["particles/all/diameter"][()])
        assert r.scene["name"] == "quick-channel"
    r.close()

    # The summary: the same fields, no particles.
    summary = job.fetch(tmp_path / "summary.h5", file="summary")
    with granflow.load(summary) as s:
        assert s.particles.get("position") is None
        np.testing.assert_array_equal(s.fields["T"].values, ds["T"].values)
    # A summary of some per-frame fields: those only, every average.
    some = job.fetch(tmp_path / "some.h5", file="summary", frame_fields=["T", "ux"])
    with granflow.load(some) as s:
        assert sorted(s.fields.data_vars) == ["T", "ux"]
        np.testing.assert_array_equal(s.fields["ux"].values, ds["ux"].values)
        assert "solids_fraction" in s.averages.data_vars
    with pytest.raises(granflow.GranflowError) as refused:
        job.fetch(tmp_path / "no.h5", file="summary", frame_fields=["T", "nope"])
    assert refused.value.field == "frame_fields[1]" and not (tmp_path / "no.h5").exists()
    # partial of a succeeded job: its whole summary; of another file, refused.
    whole = job.fetch(tmp_path / "whole.h5", file="summary", partial=True)
    assert whole.read_bytes() == summary.read_bytes()
    with pytest.raises(granflow.GranflowError) as refused:
        job.fetch(tmp_path / "no.h5", partial=True)
    assert refused.value.field == "partial" and not (tmp_path / "no.h5").exists()

    scene = job.scene()  # the resolved scene, from GetJob with_scene
    assert scene["channel"]["width"] == 8 and scene["name"] == "quick-channel"
    assert not c.job(job.id).info.HasField("scene")
    assert job.id in [j.id for j in c.list_jobs()]
    assert [j.id for j in c.list_jobs(states=[granflow.JobState.QUEUED])] == []


def test_large_snapshots_come_in_parts_and_reassemble(server, quick):
    # Bins of 0.03 over 8 x 12: 267 x 400 bins, five fields 4.3 MB a frame,
    # more than one message may carry: parts with row ranges.
    quick["run"].update({"duration": 0.2, "output_interval": 0.1})
    fields = ["solids_fraction", "ux", "uy", "fraction_large", "T"]
    c = granflow.Client(server.address)
    job = c.submit(quick, snapshot_fields=fields, bin_size=0.03)
    parts = 0
    assembler = granflow.SnapshotAssembler()
    snaps = []
    for event in job.events():
        if event.WhichOneof("event") == "snapshot":
            parts += 1
            s = assembler.feed(event.snapshot)
            if s is not None:
                snaps.append(s)
    assert len(snaps) == 3 and parts >= 15, (len(snaps), parts)
    assert assembler.dropped == 0
    for s in snaps:
        assert s["T"].shape == (400, 267)
        assert not np.isnan(s["solids_fraction"]).any()


def test_errors_keep_the_code_and_the_field(server, quick, tmp_path):
    c = granflow.Client(server.address, timeout=10)
    bad = dict(quick, channel=dict(quick["channel"], depth=1.0))
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(bad)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.field == "scene.channel.depth", e.value.message
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(quick, snapshot_fields=["nope"])
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.field == "snapshot_fields[0]", e.value.message
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(quick, ranks=2)  # this server allows one process per job
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.field == "ranks" and "--max-ranks-per-job 1" in e.value.message, e.value.message
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(preset="no-insert", depth=-3)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT and "depth" in e.value.field
    with pytest.raises(granflow.GranflowError) as e:
        c.job("j000000000000")
    assert e.value.code == grpc.StatusCode.NOT_FOUND
    # Found before any call: a scene that is not a scene, a mixed request.
    with pytest.raises(granflow.GranflowError) as e:
        c.submit({"channel": {"widht": 3}})
    assert e.value.code is None and e.value.field == "scene" and "widht" in e.value.message
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(tmp_path / "broken.json")
    assert e.value.field == "scene"
    with pytest.raises(granflow.GranflowError):
        c.submit(quick, preset="no-insert")
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(preset="two-inserts-L15", inserts=[{"x": 10, "diameter": 5}, {"x": 30, "diameter": 7}])
    assert e.value.field == "inserts"
    # A dead server: a clear message, not a hang.
    with pytest.raises(granflow.GranflowError) as e:
        granflow.Client("127.0.0.1:1", timeout=1)
    assert e.value.code == grpc.StatusCode.UNAVAILABLE and "127.0.0.1:1" in e.value.message
    # Tokens never go in plaintext beyond loopback.
    for target in ("192.0.2.1:50051", "127.example.org:50051"):
        with pytest.raises(granflow.GranflowError) as e:
            granflow.Client(target, token="gft_x", timeout=1)
        assert e.value.field == "token", target


def test_request_id_cancel_and_states(server):
    c = granflow.Client(server.address)
    scene = long_scene(1000.0)
    first = c.submit(scene, request_id="py-req-1")
    again = c.submit(scene, request_id="py-req-1")
    assert again.id == first.id
    for _ in range(600):
        if first.state == granflow.JobState.RUNNING:
            break
        time.sleep(0.1)
    first.cancel()
    assert first.wait(check=False) == granflow.JobState.CANCELLED
    with pytest.raises(granflow.GranflowError) as e:
        first.wait()
    assert "CANCELLED" in str(e.value)
    assert [j.id for j in c.list_jobs(request_id_prefix="py-req-")] == [first.id]


def test_presets_with_inserts_and_suggest_time_step(server):
    c = granflow.Client(server.address)
    s = c.suggest_time_step("restitution", 1e-3, preset="no-insert", depth=3)
    assert 0 < s.time_step <= s.guard_time_step_max
    assert s.predicted_error <= 1e-3 * (1 + 1e-9) and s.stiffest_pair == "small-small"
    loose = c.suggest_time_step("restitution", 0.1, preset="no-insert", depth=3)
    assert loose.time_step >= s.time_step and loose.limited_by_guard
    with pytest.raises(granflow.GranflowError) as e:
        c.suggest_time_step("restitution", 0, preset="no-insert", depth=3)
    assert e.value.field == "accuracy"
    # A preset with two inserts of its own, at a depth small enough to queue cheaply.
    job = c.submit(preset="two-inserts-L15", depth=3, duration=1,
                   inserts=[{"x": 12.5, "height": 15, "diameter": 10},
                            {"x": 37.5, "height": 15, "diameter": 10}])
    job.cancel()
    assert job.wait(check=False) == granflow.JobState.CANCELLED


def test_settings_set_scene_fields_by_path(server):
    c = granflow.Client(server.address)
    law = "contacts.default_law.linear"
    # Uniform restitution with a contact time 3x the small pair's: a longer stable step.
    soft = c.suggest_time_step("restitution", 0.1, preset="no-insert", depth=3,
                               settings={f"{law}.restitution": 0.7, f"{law}.contact_time": 3.6e-3})
    stiff = c.suggest_time_step("restitution", 0.1, preset="no-insert", depth=3)
    assert soft.stability_time_scale > 2 * stiff.stability_time_scale
    job = c.submit(preset="no-insert", depth=3, duration=1,
                   settings={f"{law}.mu": 0.25, f"{law}.limit_force": True, "run.time_step": 1e-4})
    ran = c.job(job.id, with_scene=True).info.scene.contacts.default_law.linear
    assert ran.mu == 0.25 and ran.limit_force
    job.cancel()
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(preset="no-insert", depth=3, settings={f"{law}.nu": 0.3})
    assert e.value.field == "settings[0] (contacts.default_law.linear.nu)"
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(preset="no-insert", depth=3, settings={f"{law}.mu": -0.3})
    assert "scene.contacts.default_law.linear.mu" in e.value.field
    with pytest.raises(granflow.GranflowError) as e:
        c.submit(preset="no-insert", depth=3, settings={f"{law}.mu": [0.3]})
    assert e.value.field == "settings"


def test_wrong_token_is_unauthenticated(tmp_path):
    tokens = tmp_path / "tokens"
    out = subprocess.run([os.environ["GRANFLOW_SERVER_BIN"], "make-token", "alice", "user",
                          "--token-file", str(tokens)], capture_output=True, text=True, check=True)
    good = out.stdout.strip()
    s = Server(tmp_path / "data", "--token-file", str(tokens))
    try:
        with pytest.raises(granflow.GranflowError) as e:
            granflow.Client(s.address, token="gft_" + "0" * 64).list_jobs()
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
        with pytest.raises(granflow.GranflowError) as e:
            granflow.Client(s.address, token="").list_jobs()
        assert e.value.code == grpc.StatusCode.UNAUTHENTICATED
        (tmp_path / "alice.token").write_text(good + "\n")
        assert granflow.Client(s.address, token_file=str(tmp_path / "alice.token")).list_jobs() == []
    finally:
        s.stop()


def test_reading_needs_no_stubs():
    """The source tree's package (no generated stubs) reads results, as
    scripts/figures.py uses it, and says what is missing for the client."""
    here = os.path.dirname(os.path.abspath(__file__))
    source = os.path.join(here, "..", "..", "client", "python")
    code = ("import granflow\n"
            "assert callable(granflow.load) and granflow.Result\n"
            "try:\n"
            "    granflow.Client\n"
            "except ImportError as e:\n"
            "    assert 'stubs' in str(e) and '<build>/python' in str(e), e\n"
            "else:\n"
            "    raise SystemExit('Client imported without stubs')\n")
    env = dict(os.environ, PYTHONPATH=source)
    done = subprocess.run(["/usr/bin/python3", "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
