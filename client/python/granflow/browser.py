"""Headless Chromium for pictures and tests of granflow-view: Debian's
chromium and chromium-driver driven by Selenium (python3-selenium), as
scripts/view_screenshot.py and tests/python/test_view.py use it."""

from __future__ import annotations


def headless_chromium(width: int, height: int):
    """A Selenium Chrome driver for /usr/bin/chromium, headless, with a window
    of width x height pixels. The caller quits it."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = "/usr/bin/chromium"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              f"--window-size={width},{height}"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=opts)
