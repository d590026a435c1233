#!/usr/bin/env bash
# Do two granflow-engine binaries give the same results, bit for bit? For a
# refactoring that must not change any result (issue 21): runs small channel
# scenes (no insert, two inserts, the Hertz-Mindlin law; checkpoints every 3
# time units) on 1 and 2 threads with each engine and compares the result
# files' SHA-256 (the files are canonical: the same data are the same bytes).
#
#   scripts/compare_engines.sh OLD_ENGINE NEW_ENGINE [WORKDIR]
#
# Exit 0 when every pair is equal; prints one line per case. The hertz case
# differs against an engine from before the force was composed once in
# contact/law.hpp (Hertz-Mindlin's own force used Eigen's vector arithmetic,
# whose rounding differs in the last bits); the linear cases are equal to
# every engine since the redesign began (2ed0ddb) up to the static bodies'
# registry, whose move of the assembly code changed where GCC fuses a * b + c
# into FMAs in the contact loops (-ffp-contract=fast, GCC's default): the
# results differ from the first rounding on (4e-19 in one grain's velocity at
# t = 1.07), and engines before and after built with
# -DCMAKE_CXX_FLAGS=-ffp-contract=off give the same bytes in all six cases.
# To check a change that must not change results, compare two engines built
# that way.
set -euo pipefail
old="$1" new="$2"
work="${3:-$(mktemp -d /tmp/compare-engines.XXXXXX)}"
mkdir -p "$work"
here="$(cd "$(dirname "$0")/.." && pwd)"
/usr/bin/python3 - "$work" "$here/tests/server" <<'EOF'
import json, sys
sys.path.insert(0, sys.argv[2])
import harness as st
work = sys.argv[1]
s = st.long_scene(20.0)
json.dump(s, open(f"{work}/no-insert.json", "w"))
s = st.long_scene(20.0)
s["name"] = "two-inserts"
s["channel"]["inserts"] = [{"x": 4, "height": 6, "diameter": 3}, {"x": 12, "height": 6, "diameter": 3}]
json.dump(s, open(f"{work}/two-inserts.json", "w"))
s = st.long_scene(5.0)
s["name"] = "hertz"
s["contacts"] = {"default_law": {"hertz_mindlin": {"youngs_modulus": 1e5, "poisson_ratio": 0.3,
                                                    "restitution": 0.7, "mu": 0.5}}}
s["run"]["time_step"] = 0.0003
json.dump(s, open(f"{work}/hertz.json", "w"))
EOF
status=0
for scene in no-insert two-inserts hertz; do
  for threads in 1 2; do
    for which in old new; do
      engine=$old; [ "$which" = new ] && engine=$new
      rm -f "$work/$scene-$threads-$which".*
      "$engine" run "$work/$scene.json" -o "$work/$scene-$threads-$which.h5" --threads "$threads" \
        --checkpoint "$work/$scene-$threads-$which.ckpt" --checkpoint-interval 3 \
        > "$work/$scene-$threads-$which.log" 2>&1 || { echo "$scene, $threads threads: $which engine failed"; tail -3 "$work/$scene-$threads-$which.log"; status=1; }
    done
    a=$(sha256sum < "$work/$scene-$threads-old.h5" | cut -c1-16)
    b=$(sha256sum < "$work/$scene-$threads-new.h5" | cut -c1-16)
    if [ "$a" = "$b" ]; then echo "$scene, $threads threads: same ($a)"; else echo "$scene, $threads threads: DIFFERENT ($a, $b)"; status=1; fi
  done
done
exit $status
