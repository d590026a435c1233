#!/usr/bin/python3
"""Runs scripts/figures.py on sample output files and checks what it drew.

  figures_check.py FIGURES.py OUTDIR RUN.h5 [RUN.h5 ...] [--stair PATH] [--escapes]

Every PNG the script must draw for these files exists, is listed on its
stdout, decodes, and is not blank (its pixels vary, and it is larger than a
near-empty figure); and the panels it cannot draw from these files (the
escape-velocity CDFs) are named in a note on stderr, not silently left out.
Then a copy of the first file with an /escapes group (vx, species, edge of
made-up escapes, the layout figures.py reads) gets its CDF panel drawn.
With --escapes the files are channel runs of granflow-engine that hold
escapes and free-surface angles: the escape-velocity CDFs and the
free-surface angle plot must be drawn from them, with no note about either.
Exit status 0 when all hold, 1 naming the first that does not.
"""
import os
import shutil
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import h5py  # noqa: E402
import numpy as np  # noqa: E402

MIN_BYTES = 8000  # an empty 5 x 4 inch axes at 110 dpi is about 5 KB


def fail(message):
    print(f"figures_check: {message}", file=sys.stderr)
    sys.exit(1)


def check_png(path, listed):
    if not os.path.isfile(path):
        fail(f"{path} was not written")
    if path not in listed:
        fail(f"{path} is not in the script's output")
    size = os.path.getsize(path)
    if size < MIN_BYTES:
        fail(f"{path}: {size} bytes, a blank figure?")
    image = mpimg.imread(path)
    if image.ndim != 3 or image.shape[0] < 200 or image.shape[1] < 200:
        fail(f"{path}: image of shape {image.shape}")
    if float(np.std(image[..., :3])) < 0.02:
        fail(f"{path}: nearly uniform pixels")


def run_figures(script, out_dir, files, extra=()):
    """Runs figures.py; returns (paths it printed, its stderr)."""
    command = [sys.executable, script, "-o", out_dir, *files, *extra]
    result = subprocess.run(command, capture_output=True, text=True)
    sys.stderr.write(result.stderr)
    if result.returncode != 0:
        fail(f"{' '.join(command)} exited {result.returncode}")
    return set(result.stdout.split()), result.stderr


def check_escapes(script, out_dir, source):
    """The escape panel, from a copy of `source` with made-up escapes."""
    copy = os.path.join(out_dir, "with_escapes.h5")
    shutil.copy(source, copy)
    rng = np.random.default_rng(1)
    with h5py.File(copy, "a") as f:
        g = f.create_group("escapes")
        g["vx"] = rng.normal(-0.4, 0.3, 400)
        g["species"] = rng.integers(0, 2, 400).astype(np.int32)
        g["edge"] = rng.integers(0, 2, 400).astype(np.int8)
    escapes_dir = os.path.join(out_dir, "escapes")
    listed, _ = run_figures(script, escapes_dir, [copy])
    check_png(os.path.join(escapes_dir, "escape_velocity_cdf.png"), listed)


def main(argv):
    if len(argv) < 4:
        fail("usage: figures_check.py FIGURES.py OUTDIR RUN.h5 [RUN.h5 ...] [--stair PATH]")
    script, out_dir, rest = argv[1], argv[2], argv[3:]
    stair = None
    escapes = "--escapes" in rest
    if escapes:
        rest.remove("--escapes")
    if "--stair" in rest:
        k = rest.index("--stair")
        stair = rest[k + 1]
        rest = rest[:k] + rest[k + 2:]
    files = rest
    shutil.rmtree(out_dir, ignore_errors=True)
    listed, notes = run_figures(script, out_dir, files, ["--stair", stair] if stair else [])
    stems = [os.path.splitext(os.path.basename(f))[0] for f in files]
    expected = [f"{s}_{panel}.png" for s in stems
                for panel in ("fraction_large", "streamlines", "shear_temperature",
                              "temperature_midplane")]
    expected += ["uy_profiles.png", "exit_difference.png"]
    if stair:
        expected.append("stair_delta_u.png")
    if escapes:
        expected += ["escape_velocity_cdf.png", "free_surface_angle.png"]
    for name in expected:
        check_png(os.path.join(out_dir, name), listed)
    if escapes:
        # The notes figures.py gives when it skips or thins these panels.
        for skipped in ("no escape-velocity CDFs", "hold no finite velocities",
                        "no free-surface angle plot", "NaN in every frame"):
            if skipped in notes:
                fail(f"a note '{skipped}' although the files hold the data")
        print(f"figures_check: {len(expected)} PNGs drawn and non-trivial in {out_dir}")
        return
    if "escape" not in notes:
        fail("no note that the escape-velocity panel was skipped")
    check_escapes(script, out_dir, files[0])
    print(f"figures_check: {len(expected) + 1} PNGs drawn and non-trivial in {out_dir}")


if __name__ == "__main__":
    main(sys.argv)
