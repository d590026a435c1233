#!/usr/bin/python3
"""The committed study report regenerates from the committed files.

  study_regenerates.py STUDY_DIR [study.py options...]

Runs scripts/study.py STUDY_DIR -o TMP (with the options, e.g. --reference
results/paper-B5) and checks that table.md and metrics.json are the bytes
committed in STUDY_DIR and that every figure committed there is drawn again.
Exit status 0 when they are, 1 naming the first that is not.
"""
import os
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
study = os.path.join(here, "..", "scripts", "study.py")


def fail(what):
    print(f"study_regenerates: FAILED: {what}", file=sys.stderr)
    sys.exit(1)


def main():
    src, options = sys.argv[1], sys.argv[2:]
    with tempfile.TemporaryDirectory() as out:
        r = subprocess.run([sys.executable, study, src, "-o", out, *options], capture_output=True,
                           text=True, env=dict(os.environ, MPLBACKEND="Agg"))
        if r.returncode != 0:
            fail(f"study.py exited {r.returncode}: {r.stderr[-3000:]}")
        for name in ("table.md", "metrics.json"):
            with open(os.path.join(src, name), "rb") as a, open(os.path.join(out, name), "rb") as b:
                if a.read() != b.read():
                    fail(f"{name} regenerated from {src} differs from the committed one "
                         f"(diff {os.path.join(src, name)} against a fresh scripts/study.py run)")
        committed = sorted(os.listdir(os.path.join(src, "figures")))
        drawn = set(os.listdir(os.path.join(out, "figures")))
        missing = [f for f in committed if f not in drawn]
        if missing:
            fail(f"figures committed in {src} but not drawn again: {missing}")
    print(f"study_regenerates: {src}: table.md and metrics.json the same bytes, "
          f"{len(committed)} figures drawn again")


if __name__ == "__main__":
    main()
