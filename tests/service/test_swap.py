"""Swapping the served model on a real server: in flight on the old, then the new; a bad file changes nothing."""

import shutil
import signal
import time
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from service.imageio import encode_depth, encode_rgb
from tests.conftest import DEFAULT_ONNX, require
from tests.frames import Thing, tabletop
from tests.service.conftest import run_server

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def repository(random_onnx, tmp_path_factory):
    repo = tmp_path_factory.mktemp("repository")
    shutil.copyfile(require(DEFAULT_ONNX), repo / "shipped.onnx")
    shutil.copyfile(random_onnx, repo / "random.onnx")
    (repo / "broken.onnx").write_bytes(b"not an onnx file")
    return repo


def _files() -> dict:
    scene = tabletop([Thing((330, 250), (60, 20))])
    return {
        "rgb": ("rgb.png", encode_rgb(scene.rgb), "image/png"),
        "depth": ("depth.png", encode_depth(scene.depth, "png"), "image/png"),
    }


def test_a_repository_model_is_swapped_in_while_frames_keep_being_answered(repository, tmp_path):
    files = _files()
    with run_server(repository / "shipped.onnx", tmp_path, GRASP_MODEL_REPOSITORY=str(repository)) as server:
        before = httpx.get(f"{server.url}/model").json()
        index = httpx.post(f"{server.url}/v2/repository/index").json()
        assert {m["name"]: m["state"] for m in index} == {
            "broken": "UNAVAILABLE",
            "random": "UNAVAILABLE",
            "shipped": "READY",
        }

        def detect(_: int) -> tuple[int, str]:
            r = httpx.post(f"{server.url}/detect", files=files, timeout=60)
            return r.status_code, r.json()["model"]["version"] if r.status_code == 200 else r.text

        with ThreadPoolExecutor(4) as pool:
            pending = [pool.submit(detect, i) for i in range(12)]
            loaded = httpx.post(f"{server.url}/v2/repository/models/random/load", timeout=60)
            answers = [p.result() for p in pending]
        assert loaded.status_code == 200 and loaded.json()["version"] == "0.0.1", loaded.text
        assert all(status == 200 for status, _ in answers), answers  # none failed across the swap
        assert {v for _, v in answers} <= {before["version"], "0.0.1"}
        now = httpx.get(f"{server.url}/model").json()
        assert (now["name"], now["version"]) == ("rescnn-random", "0.0.1") and now["sha256"] != before["sha256"]
        assert httpx.post(f"{server.url}/detect", files=files).json()["model"]["version"] == "0.0.1"
        metrics = httpx.get(f"{server.url}/metrics").text
        new_info = (
            f'grasp_model_info{{name="rescnn-random",provider="CPUExecutionProvider",sha256="{now["sha256"][:12]}"'
        )
        assert f'{new_info},version="0.0.1"}} 1.0' in metrics
        assert f'sha256="{before["sha256"][:12]}",version="{before["version"]}"}} 0.0' in metrics

        broken = httpx.post(f"{server.url}/v2/repository/models/broken/load", timeout=60)
        assert broken.status_code == 400 and "not a loadable ONNX model" in broken.json()["error"]
        assert "still serving" in broken.json()["error"]
        assert httpx.get(f"{server.url}/model").json()["sha256"] == now["sha256"]
        for name, status in (("missing", 404), ("..%2Fshipped", 404), (".hidden", 400)):
            assert httpx.post(f"{server.url}/v2/repository/models/{name}/load").status_code == status, name


def test_sighup_re_reads_the_model_path(repository, random_onnx, tmp_path):
    served = tmp_path / "model.onnx"
    shutil.copyfile(repository / "shipped.onnx", served)
    with run_server(served, tmp_path) as server:
        before = httpx.get(f"{server.url}/model").json()["sha256"]
        (tmp_path / "corrupt.onnx").write_bytes(b"junk")
        shutil.copyfile(tmp_path / "corrupt.onnx", served)
        server.proc.send_signal(signal.SIGHUP)
        time.sleep(2)
        assert httpx.get(f"{server.url}/model").json()["sha256"] == before  # a bad file: the old one serves
        assert "still serving the old model" in server.output()
        shutil.copyfile(random_onnx, served)
        server.proc.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 30
        while httpx.get(f"{server.url}/model").json()["sha256"] == before and time.monotonic() < deadline:
            time.sleep(0.2)
        assert httpx.get(f"{server.url}/model").json()["version"] == "0.0.1"
        assert httpx.post(f"{server.url}/detect", files=_files()).status_code == 200


def test_without_a_repository_loading_by_name_says_how(server):
    r = httpx.post(f"{server.url}/v2/repository/models/x/load")
    assert r.status_code == 404 and "GRASP_MODEL_REPOSITORY" in r.json()["error"]
