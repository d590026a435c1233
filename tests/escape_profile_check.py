#!/usr/bin/python3
"""Checks scripts/escape_profile.py on a made-up result file of known answer.

Two frames (t = 130, 135), the left surface fitted at height 10 at the stream's edge
x = 20 with theta = 10 deg. At x = 10 the line stands at 10 - tan(10 deg) * 10; there,
in the surface layer, two large grains move outward at 0.5 and 1.0 (flux faster than
0.71: 1.0 / 1.5 = 0.667 of it) and one small grain at 0.6 (faster than 0.5: all of it).
Around them: a large grain 4 d_p above the line (outside the layer), one moving
inward, and one at x = 10.7 (another column) at 3.0; none may count. An earlier frame
(t = 100, before --from) has a large grain at 3.0 in the layer, which may not count either.
Exit status 0 when the printed shares and counts are these, 1 naming the first that is not.

  escape_profile_check.py SCRIPT WORKDIR
"""
import math
import os
import subprocess
import sys

import h5py
import numpy as np

script, work = sys.argv[1:3]
os.makedirs(work, exist_ok=True)
path = os.path.join(work, "made-up.h5")
edge, level, theta = 20.0, 10.0, 10.0
line = level - math.tan(math.radians(theta)) * (edge - 10.0)
#           x,    height above the line, u_x, species
grains = [(10.0, 0.5, -0.5, 0), (10.0, 1.0, -1.0, 0), (10.0, 0.2, -0.6, 1),
          (10.0, 4.0, -2.0, 0), (10.0, 0.5, +2.0, 0), (10.7, 0.5, -3.0, 0)]
early = [(10.0, 0.5, -3.0, 0)] + grains[1:]
times = [100.0, 130.0, 135.0]
with h5py.File(path, "w") as f:
    pos = np.zeros((3, len(grains), 3))
    vel = np.zeros((3, len(grains), 3))
    for fi, rows in enumerate([early, grains, grains]):
        for i, (x, h, u, _) in enumerate(rows):
            pos[fi, i] = (x, line + h, 1.0)
            vel[fi, i] = (u, 0.0, 0.0)
    p = f.create_group("particles/all")
    p["position/value"], p["position/time"] = pos, np.array(times)
    p["velocity/value"], p["velocity/time"] = vel, np.array(times)
    p["species"] = np.array([g[3] for g in grains], dtype=np.int32)
    ob = f.create_group("observables")
    for name, value in (("surface_left", level), ("theta_left_deg", theta)):
        ob[name + "/time"] = np.array(times)
        ob[name + "/value"] = np.full(3, value)
    e = f.create_group("escapes")
    e.attrs["left_edge"] = edge
    e.attrs["species_names"] = np.array([b"large", b"small"])
    e.attrs["critical_speeds"] = np.array([math.sqrt(0.5), 0.5])

out = subprocess.run(["/usr/bin/python3", script, path, "--from", "125", "--x", "10"],
                     capture_output=True, text=True)
print(out.stdout, out.stderr)
checks = [
    (out.returncode == 0, f"exit {out.returncode}"),
    ("2 frames from t = 125" in out.stdout, "the two frames from t = 125 used"),
    ("large:     4 grain-frames, flux faster than 0.71: 0.667, median outward 0.75" in out.stdout,
     "large at x = 10: 4 grain-frames, 0.667 of the flux faster, median 0.75"),
    ("small:     2 grain-frames, flux faster than 0.50: 1.000, median outward 0.60" in out.stdout,
     "small at x = 10: 2 grain-frames, all of the flux faster, median 0.60"),
]
for ok, what in checks:
    if not ok:
        print("FAIL " + what)
        sys.exit(1)
print("all passed")
