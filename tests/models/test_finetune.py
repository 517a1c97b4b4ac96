"""`grasp finetune` on real Cornell scenes: what it writes, that the service serves it, and its errors."""

import json
import shutil
from pathlib import Path

import httpx
import pytest
import torch

from models.checkpoint import file_sha256
from models.finetune import FinetuneConfig
from models.modelinfo import read_metadata
from models.shipped import SHIPPED_CHECKPOINT as DEFAULT_BASE
from service.cli import main as grasp
from service.launcher import running_server
from tests.service.conftest import encode_frame, post_frame

# The version of the shipped ONNX file beside the checkpoint a fine-tune starts from.
SHIPPED = read_metadata(DEFAULT_BASE.with_suffix(".onnx"))["version"]


def _scene_folder(root: Path, dest: Path, *names: str) -> Path:
    """A user's folder in the Cornell layout, made of copies of real scenes."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in names:
        for suffix in ("r.png", "d.tiff", "cpos.txt"):
            shutil.copy(next(root.rglob(f"{name}{suffix}")), dest)
    return dest


@pytest.fixture(scope="module")
def tuned(cornell_root, tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("finetune")
    mine = _scene_folder(cornell_root, tmp / "my-mugs", "pcd0101")
    replay = _scene_folder(cornell_root, tmp / "replay", "pcd0102", "pcd0103")
    argv = f"finetune --data {mine} --out {tmp / 'run'} --steps 2 --workers 0 --replay {replay} --replay-per-batch 4"
    assert grasp(argv.split()) == 0
    return tmp / "run"


def test_finetune_writes_a_checkpoint_and_an_onnx_model_that_say_where_they_came_from(tuned):
    meta = read_metadata(tuned / "model.onnx")
    assert meta["version"] == f"{SHIPPED}+ft.my-mugs"
    assert meta["base_model"] == f"rescnn-cornell {SHIPPED} (sha256 {file_sha256(DEFAULT_BASE)})"
    assert "my-mugs (1 scenes; replayed cornell:replay (2 scenes))" in meta["training_data"]
    assert meta["checkpoint_sha256"] == file_sha256(tuned / "model.pt")
    record = json.loads((tuned / "finetune.json").read_text())
    assert record["scenes"] == ["pcd0101"] and record["steps"] == 2 and record["seconds"] > 0
    base = torch.load(DEFAULT_BASE, weights_only=False)["model"]
    mine = torch.load(tuned / "model.pt", weights_only=False)["model"]
    trained = "decoder.0.0.weight"
    assert not torch.equal(base[trained], mine[trained])
    bn = "encoder.0.1.running_mean"  # the default freezes BatchNorm: its statistics stay the base's
    assert torch.equal(base[bn], mine[bn])


def test_the_service_serves_a_fine_tuned_model(tuned, cornell_scenes, tmp_path):
    with (
        running_server(tuned / "model.onnx", tmp_path / "server.log") as server,
        httpx.Client(base_url=server.url, timeout=30) as client,
    ):
        model = client.get("/model").json()
        assert model["version"] == f"{SHIPPED}+ft.my-mugs" and model["base_model"].startswith(
            f"rescnn-cornell {SHIPPED}"
        )
        r = post_frame(client, encode_frame(cornell_scenes[0]))
        assert r.status_code == 200 and r.json()["grasps"]


def _fails(argv: str, capsys) -> str:
    assert grasp(argv.split()) == 2
    return capsys.readouterr().err


def test_missing_and_empty_folders_say_what_a_scene_is(tmp_path, capsys):
    err = _fails(f"finetune --data {tmp_path / 'nope'} --out {tmp_path / 'r'} --no-replay", capsys)
    assert "no such folder" in err
    (tmp_path / "empty").mkdir()
    err = _fails(f"finetune --data {tmp_path / 'empty'} --out {tmp_path / 'r'} --no-replay", capsys)
    assert "no cornell scenes" in err and "pcdNNNNcpos.txt" in err and "it is empty" in err


def test_a_folder_in_another_layout_gets_a_hint(jacquard_root, tmp_path, capsys):
    err = _fails(f"finetune --data {jacquard_root} --out {tmp_path / 'r'} --no-replay", capsys)
    assert "no cornell scenes" in err and "try --format jacquard" in err


def test_an_unreadable_or_incomplete_scene_stops_the_run(cornell_root, tmp_path, capsys):
    mine = _scene_folder(cornell_root, tmp_path / "mine", "pcd0101", "pcd0102", "pcd0103")
    (mine / "pcd0102r.png").write_bytes(b"not a png")
    (mine / "pcd0103cpos.txt").unlink()
    err = _fails(f"finetune --data {mine} --out {tmp_path / 'r'} --no-replay", capsys)
    assert "2 of 3 scenes cannot be used" in err and "pcd0102" in err and "pcd0103" in err


def test_replay_data_that_is_not_there_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="--no-replay"):
        FinetuneConfig(data=tmp_path, out=tmp_path, replay=tmp_path / "cornell")
