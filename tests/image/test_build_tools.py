"""The helpers the image build runs: the debug-info stripper and the HEALTHCHECK's probe URL."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from requirements.strip_debug import strip_debug
from service.healthcheck import probe_url


def test_stripped_uvloop_still_runs_a_loop(tmp_path):
    uvloop = pytest.importorskip("uvloop")
    package = Path(uvloop.__file__).parent
    copy = tmp_path / "uvloop"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    saved = sum(strip_debug(so) for so in copy.rglob("*.so"))
    assert saved > 0, "the wheel's uvloop carries DWARF; nothing was stripped"
    assert strip_debug(next(copy.glob("loop*.so"))) == 0, "a second pass finds nothing more"
    code = "import asyncio, uvloop; assert uvloop.__file__.startswith(%r); print(uvloop.run(asyncio.sleep(0, 7)))"
    r = subprocess.run([sys.executable, "-c", code % str(copy)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == "7", r.stderr


def test_strip_debug_leaves_other_files_alone(tmp_path):
    text = tmp_path / "not-elf.so"
    text.write_bytes(b"not an ELF file")
    assert strip_debug(text) == 0 and text.read_bytes() == b"not an ELF file"


@pytest.mark.parametrize(
    ("env", "url"),
    [
        ({}, "http://127.0.0.1:8000/healthz"),
        ({"GRASP_HOST": "0.0.0.0", "GRASP_PORT": "18601"}, "http://127.0.0.1:18601/healthz"),
        ({"GRASP_HOST": "::", "GRASP_PORT": "9000"}, "http://127.0.0.1:9000/healthz"),
        ({"GRASP_HOST": "10.0.0.5", "GRASP_PORT": "9000"}, "http://10.0.0.5:9000/healthz"),
        ({"GRASP_HOST": "fd00::5"}, "http://[fd00::5]:8000/healthz"),
    ],
)
def test_healthcheck_asks_the_port_the_service_binds(env, url):
    assert probe_url(env) == url
