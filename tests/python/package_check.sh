#!/usr/bin/env bash
# The Python package as its users install it: a virtual environment on
# Debian's Python packages (--system-site-packages), `pip install
# ./client/python` with no index (nothing may be downloaded), then the
# package's client tests (test_client.py, test_snapshots.py) run against the
# installed copy, not the build tree's, and its console script answers.
#   package_check.sh SOURCE_DIR WORK_DIR SERVER_BIN
set -euo pipefail
src=$1 work=$2 server=$3
rm -rf "$work"
mkdir -p "$work"
/usr/bin/python3 -m venv --system-site-packages "$work/venv"
"$work/venv/bin/pip" install --no-index --no-cache-dir --quiet "$src/client/python"
# Imported from the venv's site-packages, with its generated stubs.
(cd "$work" && "$work/venv/bin/python" - <<'PY'
import granflow, granflow.client, sys
from granflow.v1 import service_pb2, service_pb2_grpc  # noqa: F401
assert "/venv/" in granflow.__file__, granflow.__file__
print("package_check: granflow", granflow.__file__)
PY
)
"$work/venv/bin/granflow-view" --help > /dev/null
cd "$work"
GRANFLOW_SERVER_BIN=$server OMP_NUM_THREADS=1 PYTHONPATH= "$work/venv/bin/python" -m pytest -q \
  -p no:cacheprovider "$src/tests/python/test_client.py" "$src/tests/python/test_snapshots.py" \
  --basetemp="$work/pytest"
echo "package_check: pip install ./client/python works offline; the client's tests pass on it"
