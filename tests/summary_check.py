#!/usr/bin/python3
"""granflow-engine summary against the result it summarises.

    summary_check.py ENGINE RESULT.h5 WORKDIR

Makes the summary twice and checks that the two are the same bytes (no
modification times), that the summary holds every object of the result but
/particles with the same attributes, shapes, types and values, that it holds
no /particles, and that it is smaller than the result.
"""
import os
import subprocess
import sys

import h5py
import numpy as np


def fail(what):
    print("summary_check: " + what, file=sys.stderr)
    sys.exit(1)


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind in "fc":
        return np.array_equal(a, b, equal_nan=True)
    return np.array_equal(a, b)


def main():
    engine, result, work = sys.argv[1:4]
    os.makedirs(work, exist_ok=True)
    paths = [os.path.join(work, f"summary-{i}.h5") for i in (1, 2)]
    for p in paths:
        r = subprocess.run([engine, "summary", result, "-o", p], capture_output=True, text=True)
        if r.returncode != 0:
            fail(f"granflow-engine summary exited {r.returncode}: {r.stderr}")
        if os.path.exists(p + ".tmp"):
            fail(p + ".tmp left behind")
    with open(paths[0], "rb") as a, open(paths[1], "rb") as b:
        if a.read() != b.read():
            fail("two summaries of one file differ")
    if not os.path.getsize(paths[0]) < os.path.getsize(result):
        fail("the summary is not smaller than the result")

    src, dst = h5py.File(result, "r"), h5py.File(paths[0], "r")
    expected, got = [], []
    src.visit(expected.append)
    dst.visit(got.append)
    if "particles/all/position/value" not in expected:
        fail(result + " has no particle frames: not a result file")
    # Of /particles only the groups down to the box stay.
    kept = ("particles", "particles/all", "particles/all/box")
    expected = sorted(n for n in expected if not n.startswith("particles")
                      or n in kept or n.startswith("particles/all/box/"))
    if "particles/all/box/edges" not in expected:
        fail(result + " has no /particles/all/box/edges")
    if sorted(got) != expected:
        fail(f"objects differ: missing {sorted(set(expected) - set(got))}, "
             f"extra {sorted(set(got) - set(expected))}")
    if "fields" not in got or "observables" not in got or "parameters/scene" not in got:
        fail("the summary lacks fields, observables or the scene")
    for name in [None] + expected:
        a, b = (src, dst) if name is None else (src[name], dst[name])
        keys = set(a.attrs)
        if set(b.attrs) - {"summary_of"} != keys or (name is not None and set(b.attrs) != keys):
            fail(f"/{name or ''}: attributes {sorted(b.attrs)} against {sorted(keys)}")
        for k in keys:
            if not same(a.attrs[k], b.attrs[k]):
                fail(f"/{name or ''}@{k} differs")
        if isinstance(a, h5py.Dataset):
            if a.maxshape != b.maxshape:
                fail(f"/{name}: maxshape {b.maxshape} against {a.maxshape}")
            if not same(a[()], b[()]):
                fail(f"/{name}: values differ")
            if a.chunks is not None and b.compression != "gzip":
                fail(f"/{name}: chunked but not deflated")
    print(f"summary_check: {len(expected)} objects as in the result; "
          f"{os.path.getsize(paths[0])} of {os.path.getsize(result)} bytes")


main()
