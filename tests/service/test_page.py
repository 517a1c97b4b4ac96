"""The operator's page (GET /): its security headers, the history endpoints, and a real browser.

The browser test drives Debian's headless Chromium with selenium against a real `grasp serve` on
loopback and the shipped model, uploads a real Cornell pair and checks the page shows what
/detect answers for the same frame.
"""

from __future__ import annotations

import base64
import json
import math
import os
import re
import shutil
import time
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest

from tests.conftest import CORNELL, require
from tests.service.conftest import post_frame, run_server

pytestmark = [pytest.mark.slow]

KEY = "page-test-key"
RECENT = 2
SCENE = "01/pcd0125"
INTRINSICS = {"fx": "525", "fy": "525", "cx": "319.5", "cy": "239.5"}
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1500,1150",
)


@pytest.fixture(scope="module")
def page_server(served_model, tmp_path_factory):
    """A server with an API key and recent frames on: the page's full set-up."""
    tmp = tmp_path_factory.mktemp("page")
    with run_server(served_model, tmp, GRASP_API_KEY=KEY, GRASP_RECENT_FRAMES=str(RECENT)) as s:
        yield s


@pytest.fixture()
def keyed(page_server):
    with httpx.Client(base_url=page_server.url, timeout=30, headers={"X-API-Key": KEY}) as c:
        yield c


def test_page_is_open_with_a_strict_csp_and_no_inline_script(page_server):
    r = httpx.get(page_server.url + "/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "unsafe-eval" not in csp
    html = r.text
    scripts = re.findall(r"<script([^>]*)>(.*?)</script>", html, re.S)
    assert scripts and all('src="/static/' in attrs and not body.strip() for attrs, body in scripts)
    assert not re.search(r"\son\w+=", html), "no inline event handlers"
    assert not re.search(r"(src|href)=\"(https?:)?//", html), "nothing loaded from another origin"
    for contract in ('type="file" name="rgb"', 'type="file" name="depth"', 'id="detect"', 'id="overlay"'):
        assert contract in html
    assert '<table id="grasps">' in html
    for name, ctype in (("page.js", "text/javascript"), ("page.css", "text/css")):
        asset = httpx.get(f"{page_server.url}/static/{name}")
        assert asset.status_code == 200 and asset.headers["content-type"].startswith(ctype)
    assert httpx.get(page_server.url + "/static/..%2Fsettings.py").status_code == 404
    assert httpx.get(page_server.url + "/static/index.py").status_code == 404


def test_history_endpoints_need_the_key(page_server):
    for path in ("/stats/latency", "/recent"):
        assert httpx.get(page_server.url + path).status_code == 401


def test_latency_stats_and_recent_frames_are_bounded(keyed, frame):
    for _ in range(RECENT + 1):
        assert post_frame(keyed, frame, top_k=2).status_code == 200
    stats = keyed.get("/stats/latency").json()
    assert stats["count"] >= RECENT + 1 and stats["count"] <= stats["window"]
    assert 0 < stats["p50_ms"] <= stats["p99_ms"] <= stats["max_ms"]
    assert stats["budget_ms"] == 109.0 and 0 <= stats["misses"] <= stats["count"]
    recent = keyed.get("/recent").json()
    assert recent["capacity"] == RECENT and len(recent["frames"]) == RECENT
    ids = [f["id"] for f in recent["frames"]]
    assert ids == sorted(ids, reverse=True)
    newest = recent["frames"][0]
    assert newest["frame"] == {"width": 640, "height": 480} and 1 <= len(newest["grasps"]) <= 2
    prefix = "data:image/jpeg;base64,"
    assert newest["thumbnail"].startswith(prefix)
    jpeg = base64.b64decode(newest["thumbnail"][len(prefix) :])
    assert len(jpeg) < 30_000, "a thumbnail, not the frame"
    assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (180, 240, 3)


def test_recent_frames_are_off_by_default(client):
    assert client.get("/recent").json() == {"capacity": 0, "frames": []}


def _browser(tmp_path: Path):
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (the dev extra)")
    from selenium.webdriver.chrome.service import Service

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if chromium is None or driver_path is None:
        pytest.skip("no Chromium installed (apt-get install chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'chromium-profile'}"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(options=options, service=Service(executable_path=driver_path))


def _rows(driver) -> list[list[str]]:
    from selenium.webdriver.common.by import By

    rows = driver.find_elements(By.CSS_SELECTOR, "table#grasps tbody tr")
    return [[td.text for td in row.find_elements(By.TAG_NAME, "td")] for row in rows]


def _check_rows(rows: list[list[str]], grasps: list[dict]) -> None:
    """The table shows /detect's numbers, rounded the way the page rounds them."""
    assert len(rows) == len(grasps) >= 1
    for row, g in zip(rows, grasps, strict=True):
        _, obj, quality, centre, angle, width, position, width_m, outcome = row
        assert outcome in ("workedmissed", "worked", "missed"), outcome  # the two buttons, or what was reported
        assert obj == str(g["object"]) if "object" in g else obj == "\u2013"
        assert float(quality) == pytest.approx(g["quality"], abs=5e-4)
        assert [float(v) for v in centre.split(",")] == pytest.approx(g["center"], abs=0.05)
        assert float(angle) == pytest.approx(math.degrees(g["angle"]), abs=0.05)
        assert float(width) == pytest.approx(g["width"], abs=0.05)
        assert [float(v) for v in position.split(",")] == pytest.approx(g["position_m"], abs=5e-4)
        assert float(width_m) == pytest.approx(g["width_m"], abs=5e-4)


def test_operator_page_in_a_real_browser(page_server, keyed, tmp_path):
    rgb_path = require(CORNELL / f"{SCENE}r.png")
    depth_path = require(CORNELL / f"{SCENE}d.tiff")  # float32 metres, which /detect takes as is
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    driver = _browser(tmp_path)
    try:
        driver.get(page_server.url + "/")
        wait = WebDriverWait(driver, 60)
        wait.until(lambda d: "API key" in d.find_element(By.ID, "status").text)  # asks for the key
        driver.find_element(By.ID, "api-key").send_keys(KEY)
        driver.find_element(By.ID, "refresh").click()
        wait.until(lambda d: d.find_element(By.ID, "model-provider").text == "CPUExecutionProvider")
        driver.find_element(By.CSS_SELECTOR, "input[type=file][name=rgb]").send_keys(str(rgb_path))
        driver.find_element(By.CSS_SELECTOR, "input[type=file][name=depth]").send_keys(str(depth_path))
        for name, value in INTRINSICS.items():
            driver.find_element(By.NAME, name).send_keys(value)
        detections = keyed.get("/stats/latency").json()["count"]
        driver.find_element(By.ID, "detect").click()
        wait.until(lambda d: d.execute_script("return document.querySelector('img#overlay').naturalWidth") == 640)
        wait.until(lambda d: _rows(d))
        wait.until(lambda d: d.find_elements(By.CSS_SELECTOR, "#recent button"))
        assert keyed.get("/stats/latency").json()["count"] == detections + 1  # one press, one run
        shown = _rows(driver)
        files = {"rgb": rgb_path.read_bytes(), "depth": ("d.tiff", depth_path.read_bytes(), "image/tiff")}
        answer = keyed.post("/detect", files=files, data={"top_k": "5", **INTRINSICS}).json()
        _check_rows(shown, answer["grasps"])
        timings = driver.find_elements(By.CSS_SELECTOR, "table#timings tbody tr")
        assert [t.find_element(By.TAG_NAME, "td").text for t in timings][-1] == "total"
        assert "109 ms" in driver.find_element(By.ID, "verdict").text
        assert "of the last" in driver.find_element(By.ID, "lat-misses").text

        # The robot's outcome, reported by hand: the first grasp missed; a retry leaves it out.
        driver.find_element(By.CSS_SELECTOR, "table#grasps tbody td button[data-outcome=missed]").click()
        wait.until(lambda d: "of 1 grasps worked" in d.find_element(By.ID, "outcomes-served").text)
        reported = keyed.get("/feedback").json()["recent"][0]
        assert reported["grasp"] == 0 and reported["success"] is False
        driver.find_element(By.ID, "retry").click()
        redrawn = WebDriverWait(driver, 60, ignored_exceptions=[StaleElementReferenceException])
        redrawn.until(lambda d: _rows(d) and _rows(d)[0][3] != shown[0][3])
        tried = json.dumps([{"center": answer["grasps"][0]["center"], "angle": answer["grasps"][0]["angle"]}])
        retried = keyed.post("/detect", files=files, data={"top_k": "5", **INTRINSICS, "exclude": tried}).json()
        _check_rows(_rows(driver), retried["grasps"])
        driver.save_screenshot(str(tmp_path / "operator_page.png"))

        driver.find_element(By.CSS_SELECTOR, "#recent button").click()  # the newest frame: the retry's
        wait.until(lambda d: "recent frame" in d.find_element(By.ID, "source").text)
        _check_rows(_rows(driver), retried["grasps"])

        assert KEY not in driver.current_url and KEY not in page_server.output()
        csp_errors = [e["message"] for e in driver.get_log("browser") if "Content Security Policy" in e["message"]]
        assert not csp_errors, csp_errors
    finally:
        driver.quit()
    if target := os.environ.get("GRASP_PAGE_SCREENSHOT"):
        shutil.copyfile(tmp_path / "operator_page.png", target)


@pytest.fixture(scope="module")
def labelling_server(served_model, tmp_path_factory):
    """A server that keeps a dataset: the page can label uploaded and recent frames."""
    tmp = tmp_path_factory.mktemp("labelling")
    with run_server(
        served_model, tmp, GRASP_API_KEY=KEY, GRASP_RECENT_FRAMES=str(RECENT), GRASP_DATASET_DIR=str(tmp / "dataset")
    ) as s:
        yield s, tmp / "dataset"


def _click_at(driver, canvas, x: float, y: float, action: str = "click") -> None:
    """Mouse at frame pixel (x, y) of the canvas (Selenium offsets are from the element's centre)."""
    from selenium.webdriver.common.action_chains import ActionChains

    width, height, border, inner = driver.execute_script(
        "const c = arguments[0]; c.scrollIntoView({block: 'center'}); const r = c.getBoundingClientRect();"
        "return [r.width, r.height, c.clientLeft, c.clientWidth];",
        canvas,
    )
    scale = inner / 640
    dx, dy = (round(v * scale + border - side / 2) for v, side in ((x, width), (y, height)))
    chain = ActionChains(driver).move_to_element_with_offset(canvas, dx, dy)
    {"click": chain.click, "press": chain.click_and_hold, "release": chain.release, "move": lambda: chain}[action]()
    chain.perform()


def test_a_rectangle_drawn_by_mouse_and_a_grasp_marked_bad_are_saved_as_cornell_labels(labelling_server, tmp_path):
    server, dataset = labelling_server
    rgb_path = require(CORNELL / f"{SCENE}r.png")
    depth_path = require(CORNELL / f"{SCENE}d.tiff")
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    driver = _browser(tmp_path)
    try:
        driver.get(server.url + "/")
        wait = WebDriverWait(driver, 60)
        driver.find_element(By.ID, "api-key").send_keys(KEY)
        driver.find_element(By.ID, "refresh").click()
        wait.until(lambda d: "0 scene(s)" in d.find_element(By.ID, "dataset-note").text)
        driver.find_element(By.CSS_SELECTOR, "input[type=file][name=rgb]").send_keys(str(rgb_path))
        driver.find_element(By.CSS_SELECTOR, "input[type=file][name=depth]").send_keys(str(depth_path))
        driver.find_element(By.NAME, "top_k").clear()
        driver.find_element(By.NAME, "top_k").send_keys("1")
        driver.find_element(By.ID, "detect").click()
        wait.until(lambda d: len(d.find_elements(By.CSS_SELECTOR, "#labels tbody tr")) == 1)  # the model's grasp
        with httpx.Client(base_url=server.url, headers={"X-API-Key": KEY}, timeout=30) as c:
            files = {"rgb": rgb_path.read_bytes(), "depth": ("d.tiff", depth_path.read_bytes(), "image/tiff")}
            model_grasp = c.post("/detect", files=files, data={"top_k": "1"}).json()["grasps"][0]
        canvas = driver.find_element(By.ID, "label-canvas")
        cx, cy = model_grasp["center"]
        _click_at(driver, canvas, cx, cy)  # unmarked -> good
        _click_at(driver, canvas, cx, cy)  # good -> bad: a negative
        _click_at(driver, canvas, 200, 100, "press")  # one end of the opening...
        _click_at(driver, canvas, 260, 100, "move")
        _click_at(driver, canvas, 260, 100, "release")  # ...the other end
        _click_at(driver, canvas, 230, 115, "move")  # the jaw: 15 px off the opening's line on each side
        _click_at(driver, canvas, 230, 115)
        wait.until(lambda d: "1 good (positives), 1 bad (negatives)" in d.find_element(By.ID, "label-counts").text)
        if target := os.environ.get("GRASP_LABEL_SCREENSHOT"):
            driver.find_element(By.ID, "label-panel").screenshot(target)
        driver.find_element(By.ID, "label-save").click()
        wait.until(lambda d: "saved pcd0001" in d.find_element(By.ID, "status").text)
        wait.until(lambda d: "1 scene(s)" in d.find_element(By.ID, "dataset-note").text)
        csp_errors = [e["message"] for e in driver.get_log("browser") if "Content Security Policy" in e["message"]]
        assert not csp_errors, csp_errors
    finally:
        driver.quit()
    saved = dataset / "pcd0001"
    positives = np.loadtxt(saved / "pcd0001cpos.txt").reshape(-1, 4, 2)
    negatives = np.loadtxt(saved / "pcd0001cneg.txt").reshape(-1, 4, 2)
    drawn = [[200, 85], [260, 85], [260, 115], [200, 115]]  # corner 0 -> 1 along the opening, then the jaw
    assert positives.shape == (1, 4, 2) and np.abs(positives[0] - drawn).max() < 2.0, positives
    assert negatives.shape == (1, 4, 2) and np.abs(negatives[0] - model_grasp["corners"]).max() < 0.02
    assert cv2.imread(str(saved / "pcd0001r.png")).shape == (480, 640, 3)
    assert (
        np.nanmax(
            np.abs(
                cv2.imread(str(saved / "pcd0001d.tiff"), cv2.IMREAD_UNCHANGED)
                - cv2.imread(str(depth_path), cv2.IMREAD_UNCHANGED)
            )
        )
        < 1e-6
    )  # the depth file as sent, in metres


def _newest_after_a_post(c: httpx.Client, frame, timeout_s: float = 10.0) -> int:
    """The id of the recent frame a post of ``frame`` adds. The record is drawn after the answer went
    out (off the robot's clock), so it is waited for: a list read at once may not hold it yet."""
    before = [f["id"] for f in c.get("/recent").json()["frames"]]
    assert post_frame(c, frame).status_code == 200
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ids = [f["id"] for f in c.get("/recent").json()["frames"]]
        if ids and ids[0] not in before:
            return ids[0]
        time.sleep(0.05)
    raise AssertionError(f"no new recent frame within {timeout_s:g} s (ids before: {before})")


def test_a_recent_frame_is_held_whole_for_labelling_only_with_a_dataset(labelling_server, page_server, frame):
    server, _ = labelling_server
    for srv, whole in ((server, True), (page_server, False)):
        with httpx.Client(base_url=srv.url, headers={"X-API-Key": KEY}, timeout=30) as c:
            newest = _newest_after_a_post(c, frame)
            rgb, depth = c.get(f"/recent/{newest}/rgb.png"), c.get(f"/recent/{newest}/depth.tiff")
            if whole:
                assert rgb.status_code == depth.status_code == 200
                image = cv2.imdecode(np.frombuffer(depth.content, np.uint8), cv2.IMREAD_UNCHANGED)
                assert image.dtype == np.float32 and image.shape == (480, 640)
            else:
                assert rgb.status_code == 404 and "GRASP_DATASET_DIR" in rgb.json()["detail"]
