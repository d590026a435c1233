#!/usr/bin/python3
"""The committed study report regenerates from the committed files.

  study_regenerates.py STUDY_DIR [study.py options...]

Runs scripts/study.py STUDY_DIR -o TMP (with the options, e.g. --reference
results/paper-B5) and checks that table.md is the bytes committed in
STUDY_DIR, metrics.json the same values (its numbers to 1e-9 of their size:
same()), and that every figure committed there is drawn again.
Exit status 0 when they are, 1 naming the first that is not.
"""
import json
import math
import os
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
study = os.path.join(here, "..", "scripts", "study.py")


def fail(what):
    print(f"study_regenerates: FAILED: {what}", file=sys.stderr)
    sys.exit(1)


def same(committed, fresh, where):
    """Where `fresh` differs from `committed` (None: nowhere): the same keys, lists and
    strings, and the same numbers to 1e-9 of their size. The last bits of a float differ
    with the BLAS numpy finds (a fresh Debian 12 machine whose set-up pulls in OpenBLAS
    against one with the reference BLAS: 16.047503230810733 against ...737); the table's
    rounded figures do not, and it stays compared byte for byte."""
    if isinstance(committed, dict) and isinstance(fresh, dict):
        if committed.keys() != fresh.keys():
            return f"{where}: keys {sorted(set(committed) ^ set(fresh))}"
        for k in committed:
            w = same(committed[k], fresh[k], f"{where}[{k!r}]")
            if w:
                return w
        return None
    if isinstance(committed, list) and isinstance(fresh, list):
        if len(committed) != len(fresh):
            return f"{where}: {len(committed)} entries against {len(fresh)}"
        for i, (c, f) in enumerate(zip(committed, fresh)):
            w = same(c, f, f"{where}[{i}]")
            if w:
                return w
        return None
    numbers = (int, float)
    if (isinstance(committed, numbers) and isinstance(fresh, numbers)
            and not isinstance(committed, bool) and not isinstance(fresh, bool)):
        if math.isclose(committed, fresh, rel_tol=1e-9, abs_tol=1e-12) or (
                math.isnan(committed) and math.isnan(fresh)):
            return None
        return f"{where}: {committed!r} against {fresh!r}"
    return None if committed == fresh else f"{where}: {committed!r} against {fresh!r}"


def main():
    src, options = sys.argv[1], sys.argv[2:]
    with tempfile.TemporaryDirectory() as out:
        r = subprocess.run([sys.executable, study, src, "-o", out, *options], capture_output=True,
                           text=True, env=dict(os.environ, MPLBACKEND="Agg"))
        if r.returncode != 0:
            fail(f"study.py exited {r.returncode}: {r.stderr[-3000:]}")
        with open(os.path.join(src, "table.md"), "rb") as a, \
                open(os.path.join(out, "table.md"), "rb") as b:
            if a.read() != b.read():
                fail(f"table.md regenerated from {src} differs from the committed one "
                     f"(diff {os.path.join(src, 'table.md')} against a fresh scripts/study.py run)")
        with open(os.path.join(src, "metrics.json")) as a, \
                open(os.path.join(out, "metrics.json")) as b:
            where = same(json.load(a), json.load(b), "metrics.json")
        if where:
            fail(f"{where} regenerated from {src} differs from the committed one")
        committed = sorted(os.listdir(os.path.join(src, "figures")))
        drawn = set(os.listdir(os.path.join(out, "figures")))
        missing = [f for f in committed if f not in drawn]
        if missing:
            fail(f"figures committed in {src} but not drawn again: {missing}")
    print(f"study_regenerates: {src}: table.md the same bytes, metrics.json the same values, "
          f"{len(committed)} figures drawn again")


if __name__ == "__main__":
    main()
