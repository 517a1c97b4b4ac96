"""SIGTERM on a real `grasp serve` under load: readiness drops at once, no request is cut off, exit 0."""

from __future__ import annotations

import re
import signal
import threading
import time

import httpx
import pytest

from service.launcher import running_server
from service.settings import Settings
from tests.frames import Thing, frame_files, tabletop

pytestmark = pytest.mark.slow

IN_FLIGHT = 12
# One slot (the default), and room for all of them to queue behind it without a 503.
QUEUED = {"GRASP_MAX_QUEUE": "32", "GRASP_QUEUE_TIMEOUT_S": "60"}


def wait_all_arrived(url: str, n: int, timeout_s: float = 30) -> None:
    """Until the server holds or has answered all ``n`` /detect requests (this probe counts itself)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        text = httpx.get(url + "/metrics", timeout=5).text
        in_flight = float(re.search(r"^grasp_http_in_flight (\S+)$", text, re.M).group(1)) - 1
        done = re.search(r'^grasp_http_requests_total\{path="/detect",status="200"\} (\S+)$', text, re.M)
        if in_flight + (float(done.group(1)) if done else 0) >= n:
            return
        time.sleep(0.02)
    raise AssertionError(f"{n} requests did not all arrive in {timeout_s:g} s")


def test_shutdown_timeout_is_validated():
    assert Settings(shutdown_timeout_s=2.5).shutdown_timeout_s == 2.5
    for bad in (0, -1, 301):
        with pytest.raises(ValueError, match="shutdown_timeout_s"):
            Settings(shutdown_timeout_s=bad)


def test_sigterm_drains_in_flight_requests_then_exits_0(served_model, tmp_path):
    files = frame_files(tabletop([Thing((330, 260), (70, 36))]))
    with running_server(served_model, tmp_path / "server.log", GRASP_SHUTDOWN_TIMEOUT_S="60", **QUEUED) as server:
        results: list[tuple[int, float]] = []
        errors: list[BaseException] = []

        def detect() -> None:
            try:
                r = httpx.post(server.url + "/detect", files=files, timeout=120)
                results.append((r.status_code, time.monotonic()))
            except BaseException as exc:  # recorded: a cut-off request must fail the test, not the thread
                errors.append(exc)

        threads = [threading.Thread(target=detect) for _ in range(IN_FLIGHT)]
        for t in threads:
            t.start()
        wait_all_arrived(server.url, IN_FLIGHT)  # one arriving after SIGTERM would rightly get 503
        sent = time.monotonic()
        server.proc.send_signal(signal.SIGTERM)
        time.sleep(0.3)  # the next uvicorn tick (0.1 s) has seen it

        # While requests are in flight the listener stays open: readiness 503, new frames 503 + Retry-After.
        ready = httpx.get(server.url + "/readyz", timeout=5)
        late = httpx.post(server.url + "/detect", files=files, timeout=5)
        assert ready.status_code == 503 and ready.json()["detail"] == "shutting down"
        assert late.status_code == 503 and late.headers["retry-after"] == "5", late.text

        for t in threads:
            t.join(120)
        rc = server.proc.wait(30)
        exited = time.monotonic()
        log = server.output()
        assert not errors, f"{errors[:3]}\n{log}"
        assert sorted(s for s, _ in results) == [200] * IN_FLIGHT, log
        assert any(done > sent for _, done in results), "no request was still in flight at SIGTERM"
        assert rc == 0, log
        assert "Cancel" not in log, log  # uvicorn's line when it cuts tasks off
        assert exited - max(done for _, done in results) < 5, "exit should follow the last answer promptly"
        with pytest.raises(httpx.ConnectError):
            httpx.get(server.url + "/healthz", timeout=2)


def test_second_sigterm_closes_the_listener_and_still_lets_requests_finish(served_model, tmp_path):
    files = frame_files(tabletop([Thing((330, 260), (70, 36))]))
    with running_server(served_model, tmp_path / "server.log", GRASP_SHUTDOWN_TIMEOUT_S="60", **QUEUED) as server:
        statuses: list[int | str] = []
        answered: list[float] = []

        def detect() -> None:
            try:
                statuses.append(httpx.post(server.url + "/detect", files=files, timeout=120).status_code)
                answered.append(time.monotonic())
            except httpx.HTTPError as exc:
                statuses.append(repr(exc))

        threads = [threading.Thread(target=detect) for _ in range(IN_FLIGHT)]
        for t in threads:
            t.start()
        wait_all_arrived(server.url, IN_FLIGHT)
        sent = time.monotonic()
        server.proc.send_signal(signal.SIGTERM)
        time.sleep(0.05)
        server.proc.send_signal(signal.SIGTERM)
        time.sleep(0.3)
        with pytest.raises(httpx.ConnectError):
            httpx.get(server.url + "/healthz", timeout=2)
        for t in threads:
            t.join(120)
        assert server.proc.wait(30) == 0, server.output()
        assert statuses == [200] * IN_FLIGHT, server.output()
        assert any(done > sent + 0.05 for done in answered), "none was in flight after the second signal"


def test_sigterm_exits_0_within_the_bound_when_idle(served_model, tmp_path):
    with running_server(served_model, tmp_path / "server.log", GRASP_SHUTDOWN_TIMEOUT_S="2") as server:
        start = time.monotonic()
        server.proc.send_signal(signal.SIGTERM)
        rc = server.proc.wait(10)
        assert rc == 0, server.output()
        assert time.monotonic() - start < 2 + 1.5
