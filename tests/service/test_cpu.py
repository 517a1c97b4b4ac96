"""The INT8-on-a-CPU-without-VNNI warning: the flags read from /proc/cpuinfo, and the engine's log."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from service import engine as engine_module
from service.cpu import cpu_flags, int8_is_slow_here
from service.engine import OnnxEngine
from tests.conftest import DEFAULT_INT8, DEFAULT_ONNX

AVX2_ONLY = "processor\t: 0\nvendor_id\t: AuthenticAMD\nflags\t\t: fpu sse4_2 avx avx2 fma f16c\n"
WITH_VNNI = "processor\t: 0\nflags\t\t: fpu avx2 avx512f avx512_vnni amx_tile\n"


@pytest.mark.parametrize(("text", "slow"), [(AVX2_ONLY, True), (WITH_VNNI, False), ("processor : 0\n", False)])
def test_int8_is_slow_only_on_an_x86_cpu_known_to_lack_vnni(tmp_path: Path, text: str, slow: bool) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(text)
    assert int8_is_slow_here(cpuinfo, machine="x86_64") is slow
    assert int8_is_slow_here(cpuinfo, machine="aarch64") is False  # Jetson: no guess from x86 flags
    assert int8_is_slow_here(tmp_path / "missing", machine="x86_64") is False


def test_this_machines_flags_are_read() -> None:
    cpuinfo = Path("/proc/cpuinfo")
    if not cpuinfo.exists() or "flags" not in cpuinfo.read_text():
        pytest.skip("no x86 /proc/cpuinfo flags here")
    assert {"sse2"} <= cpu_flags(cpuinfo.read_text())


@pytest.mark.parametrize(
    ("model", "slow", "warned"), [(DEFAULT_INT8, True, True), (DEFAULT_INT8, False, False), (DEFAULT_ONNX, True, False)]
)
def test_the_engine_warns_when_it_loads_int8_where_int8_is_slow(monkeypatch, caplog, model, slow, warned) -> None:
    if not model.exists():
        pytest.skip(f"needs {model}")
    monkeypatch.setattr(engine_module, "int8_is_slow_here", lambda: slow)
    with caplog.at_level(logging.WARNING, logger="service.engine"):
        OnnxEngine.from_path(model, providers=["cpu"])
    assert any("has no VNNI" in r.getMessage() for r in caplog.records) is warned
