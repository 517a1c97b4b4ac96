"""The `cpu` image, built and run with podman or docker (`make image-test`); skips without an engine."""

from __future__ import annotations

import pytest

from tests.image.smoke import default_base, find_engine, run

pytestmark = [pytest.mark.image, pytest.mark.slow]


def test_cpu_image_builds_serves_and_stops_cleanly():
    engine = find_engine()
    if engine is None:
        pytest.skip("no container engine: neither docker nor podman is on PATH")
    log = run(engine, default_base(engine))
    assert any("exited 0" in line for line in log)
