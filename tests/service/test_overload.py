"""More clients than slots: fast 503s with Retry-After, bounded latency for the accepted, recovery after."""

import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from tests.service.conftest import post_frame, run_server

pytestmark = pytest.mark.slow

CLIENTS = 12


def _timed_post(url: str, frame) -> tuple[int, float, str | None]:
    with httpx.Client(base_url=url, timeout=60) as c:
        t0 = time.perf_counter()
        r = post_frame(c, frame)
        return r.status_code, time.perf_counter() - t0, r.headers.get("retry-after")


def test_overload_sheds_and_recovers(served_model, frame, tmp_path):
    env = {"GRASP_MAX_CONCURRENCY": "1", "GRASP_MAX_QUEUE": "1", "GRASP_QUEUE_TIMEOUT_S": "5"}
    with run_server(served_model, tmp_path, **env) as server, httpx.Client(base_url=server.url, timeout=60) as c:
        baseline = statistics.median(_timed_post(server.url, frame)[1] for _ in range(5))
        for _ in range(3):  # several waves, so a lucky schedule cannot hide a missing limit
            with ThreadPoolExecutor(CLIENTS) as pool:
                results = list(pool.map(lambda _: _timed_post(server.url, frame), range(CLIENTS)))
            ok = [t for s, t, _ in results if s == 200]
            busy = [(t, ra) for s, t, ra in results if s == 503]
            assert {s for s, _, _ in results} <= {200, 503}
            assert busy, "more clients than slots + queue, yet nothing was turned away"
            assert all(ra is not None and int(ra) >= 1 for _, ra in busy)
            assert max(t for t, _ in busy) < max(1.0, 5 * baseline), "a 503 must come at once, not after queueing"
            # Accepted requests waited for at most (1 running + 1 queued): bounded, not CLIENTS x baseline.
            assert max(ok) < 4 * baseline + 1.0
        time.sleep(0.5)
        after = statistics.median(_timed_post(server.url, frame)[1] for _ in range(5))
        # Shared CI machines are noisy (CPU steal was seen at 30-50 %): generous, but a service that
        # kept a backlog after the load would be many times slower here.
        assert after < 2.5 * baseline + 0.1, f"latency {after:.3f}s after the load vs {baseline:.3f}s before"
        text = c.get("/metrics").text
        assert "grasp_busy_rejections_total" in text
        assert 'grasp_http_requests_total{path="/detect",status="503"}' in text
