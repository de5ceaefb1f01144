"""``stride view``: the page's data and self-containment, and the page in a real browser (headless
Chromium from Debian's ``chromium`` and ``chromium-driver``, driven with selenium): it loads with
no console error, the animation advances when played, and a screenshot is taken (written to
docs/viewer.png when STRIDE_UPDATE_SCREENSHOT=1)."""
from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from stride.features import load_clip
from stride.prediction.core import predict, save_trajectory
from stride.viewer import load_prediction, page_data, render_html, view

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1400,800"]


def _on_ci() -> bool:
    return os.environ.get("CI", "").lower() not in ("", "0", "false")


@pytest.fixture(scope="module")
def walk_page(samples, tmp_path_factory):
    """The bundled walk, with a u-net prediction (from its CSV) and a foot-locking one (from JSON)."""
    folder = tmp_path_factory.mktemp("view")
    clip = load_clip(samples["bandai_walk"])
    csv = save_trajectory(predict(clip, method="unet"), folder / "walk_unet.csv")
    js = save_trajectory(predict(clip, method="foot-locking"), folder / "walk_lock.json")
    page = view(samples["bandai_walk"], [csv, js], folder / "walk.html")
    return page, clip, [csv, js]


def test_page_data_is_the_clip_and_its_predictions(walk_page):
    page, clip, (csv, js) = walk_page
    pred = load_prediction(csv, clip)
    data = page_data(clip, [pred])
    assert data["frames"] == clip.n_frames and data["fps"] == 100.0
    joints = np.array(data["joints"]).reshape(clip.n_frames, 20, 3) / 10.0
    assert np.abs(joints - clip.joints).max() <= 0.05  # mm integers
    err = np.linalg.norm((pred["cm"] - clip.com)[:, [0, 2]], axis=1)
    np.testing.assert_allclose(data["predictions"][0]["error_cm"], err, atol=0.051)
    assert data["predictions"][0]["error_cm"][0] == 0.0  # predictions start on the reference
    assert data["predictions"][0]["uncertainty"] is not None
    contacts = np.array(data["contact"]).reshape(-1, 2)
    assert 0.3 < contacts.mean() < 0.9 and contacts.any(axis=1).mean() > 0.95  # a walk: a foot is always down
    assert load_prediction(js, clip)["label"] == "walk_lock (foot-locking)"


def test_page_is_self_contained(walk_page):
    html = walk_page[0].read_text()
    assert "STRIDE_THREE" in html and "data:text/javascript;base64," in html
    outside_three = re.sub(r'window\.STRIDE_THREE = "[A-Za-z0-9+/=]+"', "", html)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", outside_three)
    assert "connect-src 'none'" in html
    data = json.loads(re.search(r'<script type="application/json" id="stride-data">(.*?)</script>', html, re.S)[1])
    assert [p["label"] for p in data["predictions"]] == ["walk_unet", "walk_lock (foot-locking)"]
    report_page = render_html(data, assets="stride-viewer.js")
    assert '<script src="stride-viewer.js"></script>' in report_page and "STRIDE_THREE = " not in report_page
    assert "requestAnimationFrame" in html and "requestAnimationFrame" not in report_page  # the app: shared
    assert "grid-template-columns" in html and "grid-template-columns" not in report_page  # its style too


def _browser():
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    try:
        from selenium import webdriver  # noqa: F401
    except ImportError:
        chromium = None
    if not (chromium and driver):
        message = ("headless Chromium is not installed (apt-get install -y chromium chromium-driver, and "
                   "pip install selenium): the viewer's browser test needs it")
        if _on_ci():
            pytest.fail(message)
        pytest.skip(message)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in CHROMIUM_FLAGS + [f"--user-data-dir={tempfile.mkdtemp(prefix='stride-chromium-')}"]:
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(driver), options=opts)


def until(browser, condition: str, limit_s: float = 120.0) -> None:
    """Wait for a JavaScript condition; the limit only keeps a broken page from hanging the suite."""
    deadline = time.monotonic() + limit_s
    while not browser.execute_script(f"return {condition}"):
        assert time.monotonic() < deadline, f"the viewer never reached: {condition}"
        time.sleep(0.05)


def test_viewer_plays_in_headless_chromium(walk_page, tmp_path):
    page = walk_page[0]
    browser = _browser()
    try:
        browser.get(page.as_uri())
        until(browser, "!!(window.strideViewer && window.strideViewer.ready)")
        assert browser.execute_script("return window.strideViewer.frame") == 0
        renders = browser.execute_script("return window.strideViewer.renders")
        browser.find_element("id", "play").click()
        # the animation advances and is drawn (how fast depends on the machine: not asserted)
        until(browser, f"window.strideViewer.frame >= 20 && window.strideViewer.renders > {renders + 10}")
        browser.execute_script("window.strideViewer.pause(); window.strideViewer.setFrame(250);")
        until(browser, "window.strideViewer.frame == 250")
        assert browser.find_element("id", "scrub").get_attribute("value") == "250"
        assert "frame 251 / " in browser.find_element("id", "clock").text
        rows = browser.find_elements("css selector", "#info tr")
        assert len(rows) == 4  # header, reference, two predictions
        shot = tmp_path / "viewer.png"
        assert browser.save_screenshot(str(shot)) and shot.stat().st_size > 20_000
        if os.environ.get("STRIDE_UPDATE_SCREENSHOT") == "1":
            shutil.copy(shot, ROOT / "docs" / "viewer.png")
        errors = browser.execute_script("return window.strideViewer.errors")
        logs = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == [] and logs == [], (errors, logs)
    finally:
        browser.quit()


def test_report_pages_share_the_viewer_and_play(walk_page, tmp_path):
    """A report page holds only its data; three.js, the application and its style come from the one
    shared script beside it (``stride evaluate --report``), and the page plays as the inline one."""
    from stride.viewer import ASSETS_FILE, assets_script, write_page

    html = walk_page[0].read_text()
    data = json.loads(re.search(r'<script type="application/json" id="stride-data">(.*?)</script>', html, re.S)[1])
    (tmp_path / ASSETS_FILE).write_text(assets_script(), encoding="utf-8")
    page = write_page(tmp_path / "walk.html", data, assets=ASSETS_FILE)
    assert page.stat().st_size < 0.5 * walk_page[0].stat().st_size
    lonely = write_page(tmp_path / "alone" / "walk.html", data, assets=ASSETS_FILE)  # no shared script beside it
    browser = _browser()
    try:
        browser.get(page.as_uri())
        until(browser, "!!(window.strideViewer && window.strideViewer.ready)")
        browser.execute_script("window.strideViewer.setFrame(250);")
        until(browser, "window.strideViewer.frame == 250")
        assert len(browser.find_elements("css selector", "#info tr")) == 4
        assert browser.execute_script("return getComputedStyle(document.body).backgroundColor") == "rgb(21, 23, 28)"
        assert browser.execute_script("return window.strideViewer.errors") == []
        browser.get(lonely.as_uri())
        until(browser, "document.body.textContent.includes('did not load')")
        assert ASSETS_FILE in browser.find_element("tag name", "body").text
    finally:
        browser.quit()
