#!/usr/bin/python3
"""granflow-engine summary against the result it summarises.

    summary_check.py ENGINE RESULT.h5 WORKDIR

Makes the summary twice and checks that the two are the same bytes (no
modification times), that the summary holds every object of the result but
/particles with the same attributes, shapes, types and values, that it holds
no /particles, and that it is smaller than the result. Then the same of a
summary with --frame-fields count_large,count_small: of /fields only those two
groups, everything else as before, named in the root's summary_of; and that a
field the result lacks, or an empty name, is refused (exit 2) naming it. A
summary made from the full summary is the same bytes as one made from the
result.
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


def summary(engine, result, path, *flags):
    return subprocess.run([engine, "summary", result, "-o", path, *flags], capture_output=True,
                          text=True)


def check(engine, result, work, frame_fields=None):
    """The summary of `result` keeping the per-frame fields `frame_fields`
    (None: every one) against the result."""
    flags = ["--frame-fields", ",".join(frame_fields)] if frame_fields else []
    tag = "-".join(frame_fields) if frame_fields else "all"
    paths = [os.path.join(work, f"summary-{tag}-{i}.h5") for i in (1, 2)]
    for p in paths:
        r = summary(engine, result, p, *flags)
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
    if frame_fields:
        per_frame = [k for k in src["fields"] if isinstance(src["fields"][k], h5py.Group)]
        if not set(frame_fields) < set(per_frame):
            fail(f"{result}: per-frame fields {per_frame} do not hold {frame_fields} and more")
        dropped = [f"fields/{k}" for k in per_frame if k not in frame_fields]
        expected = [n for n in expected
                    if not any(n == d or n.startswith(d + "/") for d in dropped)]
        note = dst.attrs["summary_of"]
        note = note.decode() if isinstance(note, bytes) else str(note)
        if not note.endswith("only " + ", ".join(sorted(frame_fields))):
            fail(f"summary_of does not name the fields kept: {note!r}")
        if "fields_average" in src and sorted(src["fields_average"]) != sorted(dst["fields_average"]):
            fail("a summary of some per-frame fields lost window averages")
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
    print(f"summary_check: frame fields {tag}: {len(expected)} objects as in the result; "
          f"{os.path.getsize(paths[0])} of {os.path.getsize(result)} bytes")
    return os.path.getsize(paths[0])


def main():
    engine, result, work = sys.argv[1:4]
    os.makedirs(work, exist_ok=True)
    full = check(engine, result, work)
    some = check(engine, result, work, ["count_large", "count_small"])
    if not some < full:
        fail(f"the summary of two per-frame fields ({some} bytes) is not smaller than the "
             f"full one ({full})")
    # A summary of the full summary is the summary of the result, byte for byte.
    again = os.path.join(work, "summary-of-summary.h5")
    r = summary(engine, os.path.join(work, "summary-all-1.h5"), again, "--frame-fields",
                "count_large,count_small")
    if r.returncode != 0:
        fail(f"summary of a summary exited {r.returncode}: {r.stderr}")
    with open(again, "rb") as a, open(os.path.join(work, "summary-count_large-count_small-1.h5"),
                                      "rb") as b:
        if a.read() != b.read():
            fail("the summary of the summary differs from the summary of the result")
    refused = os.path.join(work, "summary-refused.h5")
    for flag, says in (("count_large,no_such_field", "no per-frame field 'no_such_field'"),
                       ("count_large,,count_small", "an empty name")):
        r = summary(engine, result, refused, "--frame-fields", flag)
        if r.returncode != 2 or says not in r.stderr or os.path.exists(refused):
            fail(f"--frame-fields {flag}: exit {r.returncode}, stderr {r.stderr!r}, "
                 f"file made: {os.path.exists(refused)}; expected exit 2 saying {says!r}")


main()
