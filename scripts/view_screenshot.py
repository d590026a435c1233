#!/usr/bin/python3
"""The README's screenshot of granflow-view on the main job.

    OUT_DIR=out bash scripts/main.sh &     # the main job, its server in out/server
    /usr/bin/python3 scripts/view_screenshot.py --data out/server -o docs/view.png

Waits for the main job's server (its port file), starts build/python/granflow-view
against it, opens the page in headless Chromium, picks the running job once its
flow has streamed a few snapshots and saves the page as a PNG.
"""
import argparse
import os
import pathlib
import subprocess
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "client",
                                "python"))
from granflow.browser import headless_chromium  # noqa: E402


def wait(what, fn, timeout):
    deadline = time.time() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.time() > deadline:
            sys.exit(f"view_screenshot: waited {timeout} s for {what}")
        time.sleep(0.5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="out/server", help="the main job's server directory")
    ap.add_argument("--build", default="build", help="the build tree (its python/granflow-view)")
    ap.add_argument("--flow-time", type=float, default=2.0,
                    help="take the picture once the flow has reached this time")
    ap.add_argument("-o", "--output", default="docs/view.png")
    args = ap.parse_args()
    port_file = pathlib.Path(args.data) / "port"
    port = wait("the main job's server", lambda: port_file.exists() and port_file.read_text().strip(),
                1800)
    view_port = pathlib.Path(args.data) / "view-port"
    view_port.unlink(missing_ok=True)
    view = subprocess.Popen([str(pathlib.Path(args.build) / "python" / "granflow-view"),
                             "--server", f"127.0.0.1:{port}", "--listen", "127.0.0.1:0",
                             "--port-file", str(view_port)])
    driver = None
    try:
        driver = headless_chromium(1100, 1000)
        url = f"http://127.0.0.1:{wait('granflow-view', lambda: view_port.exists() and view_port.read_text(), 30)}/"
        driver.get(url)
        job = wait("the main job in the list", lambda: driver.execute_script(
            "const r = document.querySelector('#jobs tbody tr'); return r && r.dataset.id;"), 600)
        driver.execute_script(f"document.querySelector('tr[data-id=\"{job}\"]').click();")
        wait(f"the flow at t = {args.flow_time}", lambda: driver.execute_script(
            "return view.snapshot && view.snapshot.time >= arguments[0] && view.drawn > 0;",
            args.flow_time), 3600)
        pathlib.Path(args.output).parent.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(args.output)
        print(f"view_screenshot: {os.path.realpath(args.output)} (job {job})")
    finally:
        if driver is not None:
            driver.quit()
        view.terminate()
        view.wait(timeout=10)


if __name__ == "__main__":
    main()
