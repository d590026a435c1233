"""granflow-view in a real browser (headless Chromium driven by Selenium)
against the real server running a small job: the job list shows it, its
progress advances, a heat map is drawn from a snapshot (the canvas's pixels,
with the walls and the inserts over it), a screenshot is saved; the server
going away is said in the page and the page recovers when it is back; a dead
server and a wrong token get a clear message in the page."""
import hashlib
import json
import os
import pathlib
import subprocess
import sys
import time
import urllib.request

import pytest
import granflow
from granflow.browser import headless_chromium
from conftest import QUICK, Server, long_scene


def server_test_quick():
    return json.loads(json.dumps(QUICK))

ARTIFACTS = pathlib.Path(os.environ.get("GRANFLOW_TEST_ARTIFACTS", "/tmp/granflow-artifacts"))


def start_view(tmp_path, server, *extra):
    port_file = tmp_path / f"view-port-{time.monotonic_ns()}"
    (tmp_path / "view-tmp").mkdir(exist_ok=True)  # its temporary files, for the test to see
    proc = subprocess.Popen([sys.executable, "-m", "granflow.view", "--server", server,
                             "--listen", "127.0.0.1:0", "--port-file", str(port_file),
                             "--timeout", "3", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=dict(os.environ, TMPDIR=str(tmp_path / "view-tmp")))
    deadline = time.time() + 20
    while not port_file.exists():
        assert proc.poll() is None, proc.stdout.read()
        assert time.time() < deadline, "granflow-view did not start"
        time.sleep(0.05)
    return proc, f"http://127.0.0.1:{port_file.read_text().strip()}/"


@pytest.fixture
def browser():
    driver = headless_chromium(1300, 1000)
    global PAGE
    PAGE = driver
    yield driver
    PAGE = None
    driver.quit()


PAGE = None  # the browser, for what a failed wait says of the page


def wait_for(what, fn, timeout=60.0, every=0.2):
    deadline = time.time() + timeout
    while True:
        value = fn()
        if value:
            return value
        if time.time() >= deadline:
            page = PAGE.execute_script(
                "return ['banner', 'job-status', 'progress-info', 'job-message', 'frame-info']"
                ".map(id => id + ': ' + document.getElementById(id).textContent).join('; ')"
                " + '; drawn ' + view.drawn;") if PAGE else ""
            raise AssertionError(f"waited {timeout:g} s for {what}; the page: {page}")
        time.sleep(every)


# The job list is drawn anew every 2 s: the page is read and clicked through
# scripts, never through element references that go stale.
def banner(driver):
    return driver.execute_script(
        "const b = document.getElementById('banner');"
        "return b.classList.contains('hidden') ? '' : b.textContent;")


def fraction(driver, job_id):
    f = driver.execute_script(
        f"const td = document.querySelector('tr[data-id=\"{job_id}\"] td[data-fraction]');"
        "return td ? td.dataset.fraction : null;")
    return float(f) if f is not None else None


def has_row(driver, job_id):
    return driver.execute_script(f"return !!document.querySelector('tr[data-id=\"{job_id}\"]');")


CANVAS_STATS = """
const c = document.getElementById('map'), ctx = c.getContext('2d');
const d = ctx.getImageData(0, 0, c.width, c.height).data;
const colours = new Set(); let painted = 0;
for (let k = 0; k < d.length; k += 4) {
  colours.add((d[k] << 16) | (d[k + 1] << 8) | d[k + 2]);
  if (d[k + 3] === 255 && !(d[k] > 250 && d[k + 1] > 250 && d[k + 2] > 250)) painted += 1;
}
const px = (x, y) => Array.from(ctx.getImageData(x, y, 1, 1).data);
return {w: c.width, h: c.height, painted: painted, colours: colours.size,
        drawn: view.drawn, wall: px(1, Math.floor(c.height / 2)),
        insert: px(Math.round(c.width * 0.25), Math.round(c.height * (1 - 6 / 24)))};
"""


def test_live_view(tmp_path, browser):
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    s = Server(tmp_path / "data", "--checkpoint-interval", "2")
    port = s.address.rsplit(":", 1)[1]
    view, url = start_view(tmp_path, s.address)
    try:
        c = granflow.Client(s.address)
        scene = long_scene(3000.0)  # runs for minutes: long enough for a server restart
        scene["channel"]["inserts"] = [{"x": 4, "height": 6, "diameter": 3}]
        scene["run"]["output_interval"] = 0.5
        label = "<img src=x onerror=\"document.title='pwned'\">view test"
        job = c.submit(scene, snapshot_fields=["solids_fraction", "fraction_large"], label=label)
        browser.get(url)
        wait_for("the job in the list", lambda: has_row(browser, job.id))
        first = wait_for("progress", lambda: (fraction(browser, job.id) or 0) > 0 and
                         fraction(browser, job.id))
        wait_for("progress advancing", lambda: fraction(browser, job.id) > first)
        browser.execute_script(f"document.querySelector('tr[data-id=\"{job.id}\"]').click();")
        stats = wait_for("a heat map", lambda: (lambda st: st if st["drawn"] >= 2 else None)(
            browser.execute_script(CANVAS_STATS)))
        # The map covers the canvas in many colours (the solids fraction
        # varies through the bed), with the dark side wall at its left edge
        # and the insert's grey disc where the scene puts it (x = 4 of 16,
        # y = 6 of 24).
        assert stats["painted"] > 0.9 * stats["w"] * stats["h"], stats
        assert stats["colours"] >= 8, stats
        assert max(stats["wall"][:3]) < 80, stats
        assert abs(stats["insert"][0] - stats["insert"][1]) < 20 and 60 < stats["insert"][0] < 140, stats
        options = browser.execute_script(
            "return Array.from(document.querySelectorAll('#field option'), o => o.value);")
        assert sorted(options) == ["fraction_large", "solids_fraction"]
        browser.execute_script("const f = document.getElementById('field');"
                               "f.value = 'fraction_large'; f.dispatchEvent(new Event('change'));")
        wait_for("the second field drawn", lambda: browser.execute_script(
            "return view.drawn") > stats["drawn"])
        wait_for("the health series", lambda: browser.execute_script(
            "return view.health.kinetic.length") >= 3)
        browser.save_screenshot(str(ARTIFACTS / "view-live.png"))
        # The label is text in the page, never markup.
        assert browser.title != "pwned" and browser.execute_script(
            "return document.querySelectorAll('#jobs img, #job-panel img').length") == 0
        assert label in browser.execute_script(
            "return document.querySelector('#jobs tbody').textContent")

        # The server goes away (SIGTERM: the job checkpoints) and comes back.
        before = fraction(browser, job.id)
        assert s.stop() == 0
        wait_for("the page saying the server is gone", lambda: any(
            w in banner(browser) for w in ("unreachable", "lost the server")), timeout=30)
        browser.save_screenshot(str(ARTIFACTS / "view-server-gone.png"))
        s = Server(tmp_path / "data", "--checkpoint-interval", "2", listen=f"127.0.0.1:{port}")
        wait_for("the page recovering", lambda: "back" in banner(browser) or not banner(browser),
                 timeout=60)
        wait_for("progress after the restart",
                 lambda: (fraction(browser, job.id) or 0) > before, timeout=90)
        drawn = browser.execute_script("return view.drawn")
        wait_for("snapshots after the restart",
                 lambda: browser.execute_script("return view.drawn") > drawn, timeout=90)
        browser.save_screenshot(str(ARTIFACTS / "view-recovered.png"))
        granflow.Client(s.address).cancel(job.id)
        wait_for("the cancelled state in the page", lambda: "CANCELLED" in browser.execute_script(
            "return document.getElementById('job-status').textContent;"), timeout=30)
        # A finished job's download link gives its result, SHA-256 as the server's.
        done = granflow.Client(s.address).submit(server_test_quick(), label="quick")
        done.wait()
        wait_for("the finished job's download link", lambda: browser.execute_script(
            f"const row = document.querySelector('tr[data-id=\"{done.id}\"]');"
            "if (!row) return null;"
            "if (view.selected !== row.dataset.id) row.click();"
            "const a = document.getElementById('download');"
            "return !a.classList.contains('hidden') && a.href;"))
        link = browser.execute_script("return document.getElementById('download').href;")
        body = urllib.request.urlopen(link, timeout=60).read()
        assert hashlib.sha256(body).hexdigest() == done.refresh().info.result_sha256
        # The download left nothing behind in the view's temporary directory.
        assert list((tmp_path / "view-tmp").iterdir()) == []
        # Another Host (DNS rebinding) or another site's page is refused.
        for headers in ({"Host": "evil.example:80"}, {"Origin": "http://evil.example"}):
            try:
                urllib.request.urlopen(urllib.request.Request(url + "api/jobs", headers=headers),
                                       timeout=10)
                raise AssertionError(f"{headers} answered 200")
            except urllib.error.HTTPError as e:
                assert e.code == 403, (headers, e.code)
        # Bad input to the view's own API: a clear JSON error, not a traceback.
        for path, status in (("api/jobs/j000000000000", 404), ("api/jobs/..%2Fetc", 400)):
            try:
                urllib.request.urlopen(url + path, timeout=10)
                raise AssertionError(f"{path} answered 200")
            except urllib.error.HTTPError as e:
                assert e.code == status, (path, e.code)
                assert "error" in json.loads(e.read()), path
    finally:
        view.terminate()
        view.wait(timeout=10)
        s.stop()


def test_dead_server_and_wrong_token_in_the_page(tmp_path, browser):
    view, url = start_view(tmp_path, "127.0.0.1:1")
    try:
        browser.get(url)
        text = wait_for("the dead server's message", lambda: banner(browser), timeout=30)
        assert "unreachable" in text and "127.0.0.1:1" in text, text
    finally:
        view.terminate()
        view.wait(timeout=10)
    # Not loopback: refused (the view has no login of its own).
    r = subprocess.run([sys.executable, "-m", "granflow.view", "--listen", "0.0.0.0:0"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "loopback only" in r.stderr, r.stderr
    tokens = tmp_path / "tokens"
    subprocess.run([os.environ["GRANFLOW_SERVER_BIN"], "make-token", "alice", "user",
                    "--token-file", str(tokens)], check=True, capture_output=True)
    s = Server(tmp_path / "data", "--token-file", str(tokens))
    wrong = tmp_path / "wrong.token"
    wrong.write_text("gft_" + "0" * 64 + "\n")
    view, url = start_view(tmp_path, s.address, "--token-file", str(wrong))
    try:
        browser.get(url)
        text = wait_for("the wrong token's message", lambda: banner(browser), timeout=30)
        assert "UNAUTHENTICATED" in text, text
        browser.save_screenshot(str(ARTIFACTS / "view-wrong-token.png"))
    finally:
        view.terminate()
        view.wait(timeout=10)
        s.stop()
