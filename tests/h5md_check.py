#!/usr/bin/python3
"""Checks that a granflow H5MD file has the layout h5md_writer.hpp documents,
read the way analysis scripts read it (h5py). Usage: h5md_check.py FILE.h5

Exit status 0 when the layout holds, 1 with a message naming the first item
that does not. Checks shapes, types and attributes, and that every
time-dependent element has as many steps and times as frames; not values.
"""
import json
import sys

import h5py
import numpy as np


def fail(message):
    print(f"h5md_check: {message}", file=sys.stderr)
    sys.exit(1)


def expect(condition, message):
    if not condition:
        fail(message)


def text(value):
    return value.decode() if isinstance(value, bytes) else str(value)


def check_element(f, path, per_grain, n):
    expect(path in f and isinstance(f[path], h5py.Group), f"{path}: missing group")
    step, time, value = (f[f"{path}/{name}"] for name in ("step", "time", "value"))
    frames = step.shape[0]
    expect(step.dtype == np.int64 and step.ndim == 1, f"{path}/step: not int64[F]")
    expect(time.dtype == np.float64 and time.shape == (frames,), f"{path}/time: not float64[F]")
    shape = (frames, n, 3) if per_grain else (frames,)
    expect(value.dtype == np.float64 and value.shape == shape,
           f"{path}/value: shape {value.shape}, expected {shape}")
    expect(value.maxshape[0] is None, f"{path}/value: not extendible along frames")
    expect(value.chunks is not None, f"{path}/value: not chunked")
    expect("unit" in value.attrs and "unit" in time.attrs, f"{path}: value or time lacks a unit")
    expect(np.all(np.diff(step[()]) > 0), f"{path}/step: not increasing")
    return frames


def main(argv):
    if len(argv) != 2:
        fail("usage: h5md_check.py FILE.h5")
    with h5py.File(argv[1], "r") as f:
        expect(list(f["h5md"].attrs["version"]) == [1, 1], "/h5md@version is not [1, 1]")
        expect(text(f["h5md/author"].attrs["name"]) == "granflow", "/h5md/author@name")
        creator = f["h5md/creator"].attrs
        expect(text(creator["name"]) == "granflow" and text(creator["version"]),
               "/h5md/creator@name or @version")

        box = f["particles/all/box"]
        expect(int(box.attrs["dimension"]) == 3, "box@dimension is not 3")
        boundary = [text(b) for b in box.attrs["boundary"]]
        expect(len(boundary) == 3 and set(boundary) <= {"periodic", "none"},
               f"box@boundary is {boundary}")
        expect(box["edges"].shape == (3,) and np.all(box["edges"][()] > 0), "box/edges")
        expect(box.attrs["lo"].shape == (3,), "box@lo")

        scene = f["parameters/scene"].asstr()[()]
        if scene:
            try:
                json.loads(scene)
            except ValueError as e:
                fail(f"/parameters/scene is not JSON: {e}")

        all_ = f["particles/all"]
        if "position" not in all_:
            return 0  # no frame written yet
        n = all_["id"].shape[0]
        expect(all_["id"].dtype == np.int64, "id: not int64")
        expect(np.array_equal(all_["id"][()], np.arange(n)), "id: not 0..N-1")
        expect(all_["species"].dtype == np.int32 and all_["species"].shape == (n,), "species")
        for name in ("diameter", "mass"):
            expect(all_[name].dtype == np.float64 and all_[name].shape == (n,), name)
        frames = {check_element(f, f"particles/all/{name}", True, n)
                  for name in ("position", "velocity", "angular_velocity")}
        if "observables" in f:
            frames |= {check_element(f, f"observables/{name}", False, n)
                       for name in f["observables"]}
        expect(len(frames) == 1, f"elements disagree on the frame count: {sorted(frames)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
