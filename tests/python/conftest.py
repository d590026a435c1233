"""Fixtures for the Python package's tests: a real granflow-server on
loopback (any free port, its own data directory), as tests/server does.

Environment (tests/python/CMakeLists.txt sets it): PYTHONPATH holds
<build>/python (the package and its stubs), GRANFLOW_SERVER_BIN the server.
"""
import json
import os
import pathlib
import subprocess
import sys
import time

import pytest

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "server"))
import harness  # noqa: E402  (the quick channel scenes)

QUICK = harness.QUICK
long_scene = harness.long_scene


class Server:
    """granflow-server on 127.0.0.1, any free port (or `listen`)."""

    def __init__(self, data_dir: pathlib.Path, *extra: str, listen: str = "127.0.0.1:0"):
        self.data_dir = data_dir
        data_dir.mkdir(parents=True, exist_ok=True)
        port_file = data_dir / "port"
        port_file.unlink(missing_ok=True)
        self.log = open(data_dir / "server.log", "a")
        self.proc = subprocess.Popen(
            [os.environ["GRANFLOW_SERVER_BIN"], "--listen", listen, "--data-dir",
             str(data_dir), "--port-file", str(port_file), "--threads-per-job", "1", *extra],
            stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.time() + 30
        while not port_file.exists():
            assert self.proc.poll() is None, (data_dir / "server.log").read_text()
            assert time.time() < deadline, "the server did not start within 30 s"
            time.sleep(0.05)
        self.address = "127.0.0.1:" + port_file.read_text().strip()

    def stop(self, timeout: float = 60) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=timeout)
        self.log.close()
        return self.proc.returncode


@pytest.fixture
def server(tmp_path):
    s = Server(tmp_path / "data")
    yield s
    s.stop()


@pytest.fixture
def quick():
    return json.loads(json.dumps(QUICK))
