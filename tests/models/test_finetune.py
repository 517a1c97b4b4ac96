"""`grasp finetune` on real Cornell scenes: what it writes, that the service serves it, and its errors."""

import json
import re
import shutil
from pathlib import Path

import httpx
import pytest
import torch

from models.checkpoint import file_sha256
from models.datasets import load_cornell
from models.finetune import FinetuneConfig, learned_version
from models.modelinfo import read_metadata, scene_digest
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
    mine = load_cornell(tuned.parent / "my-mugs")[0]
    assert meta["version"] == learned_version(SHIPPED, file_sha256(DEFAULT_BASE), mine)
    assert re.fullmatch(rf"{re.escape(SHIPPED)}\+ft\.[0-9a-f]{{8}}", meta["version"])
    seen = [scene_digest(s.rgb) for s in load_cornell(tuned.parent)[0]]  # my-mugs/ and the replayed scenes
    assert sorted(json.loads(meta["trained_on"])) == sorted(seen)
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
        assert model["version"].startswith(f"{SHIPPED}+ft.") and model["base_model"].startswith(
            f"rescnn-cornell {SHIPPED}"
        )
        r = post_frame(client, encode_frame(cornell_scenes[0]))
        assert r.status_code == 200 and r.json()["grasps"]


def test_every_fine_tune_has_its_own_version_and_a_fine_tune_of_one_adds_to_what_it_trained_on(
    tuned, cornell_root, tmp_path
):
    """Every archive unpacks to dataset/: two rounds on two archives must still be two versions, and a
    round started from the last one keeps its frames in trained_on (a gate must never judge it on them)."""
    again = _scene_folder(cornell_root, tmp_path / "dataset", "pcd0110")
    first = load_cornell(tuned.parent / "my-mugs")[0]
    other = load_cornell(again)[0]
    sha = file_sha256(DEFAULT_BASE)
    assert learned_version(SHIPPED, sha, first) != learned_version(SHIPPED, sha, other)
    assert learned_version(SHIPPED, sha, first) != learned_version(SHIPPED, "0" * 64, first)
    argv = f"finetune --data {again} --out {tmp_path / 'run'} --from {tuned / 'model.pt'} --steps 1 --workers 0"
    argv += " --no-replay"
    assert grasp(argv.split()) == 0
    meta, base = read_metadata(tmp_path / "run" / "model.onnx"), read_metadata(tuned / "model.onnx")
    assert meta["version"].startswith(f"{base['version']}.ft.") and meta["version"] != base["version"]
    assert set(json.loads(base["trained_on"])) | {scene_digest(other[0].rgb)} == set(json.loads(meta["trained_on"]))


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


def _quality_at(checkpoint: Path, scene, grasp) -> float:
    """The network's quality map at a frame-pixel grasp centre, viewed as served."""
    from models.checkpoint import TorchPredictor
    from models.pipeline import detect_batch

    ((_, prepared, maps, _),) = detect_batch(TorchPredictor.from_checkpoint(checkpoint), [(scene.rgb, scene.depth)])
    x, y = prepared.to_input @ [*grasp.center, 1.0]
    return float(maps[0][round(y), round(x)])


@pytest.mark.slow
def test_a_scene_of_failed_tries_alone_fine_tunes_and_lowers_quality_where_they_failed(cornell_scenes, tmp_path):
    from models.checkpoint import TorchPredictor
    from models.evaluation import evaluate
    from service.dataset import SceneStore

    scene = next(s for s in cornell_scenes if s.name == "pcd0110")
    (missed,) = (r.grasp for r in evaluate(TorchPredictor.from_checkpoint(DEFAULT_BASE), [scene]).scenes)
    store = SceneStore(tmp_path / "dataset", max_scenes=1)  # what the service writes for a failed try
    store.add(scene.rgb, scene.depth, [], [missed.corners()], outcomes={"outcomes": {"0": False}})
    run = tmp_path / "run"
    # 8 steps at 4x the default rate: the quality there falls from ~1.0 to ~0.0003 (30 steps at the default took 100 s)
    argv = f"finetune --data {tmp_path / 'dataset'} --out {run} --steps 8 --lr 8e-4 --workers 0 --no-replay"
    argv += " --object-negatives 0"
    assert grasp(argv.split()) == 0
    before, after = _quality_at(DEFAULT_BASE, scene, missed), _quality_at(run / "model.pt", scene, missed)
    assert before > 0.5 and after < before - 0.2, (before, after)
    assert json.loads((run / "finetune.json").read_text())["scenes"] == ["pcd0001"]


def test_the_written_model_is_the_interpolation_between_base_and_fine_tune(cornell_root, tmp_path):
    mine = _scene_folder(cornell_root, tmp_path / "mine", "pcd0101")
    argv = f"finetune --data {mine} --out {tmp_path / 'run'} --steps 2 --workers 0 --no-replay --interpolation 0.25"
    assert grasp(argv.split()) == 0
    base = torch.load(DEFAULT_BASE, weights_only=False)["model"]
    tuned = torch.load(tmp_path / "run" / "train" / "final.pt", weights_only=False)["model"]
    written = torch.load(tmp_path / "run" / "model.pt", weights_only=False)["model"]
    for name in ("decoder.0.0.weight", "encoder.0.1.running_var"):
        assert torch.allclose(written[name], 0.75 * base[name] + 0.25 * tuned[name], atol=1e-6)
    assert not torch.equal(written["decoder.0.0.weight"], tuned["decoder.0.0.weight"])
    record = json.loads((tmp_path / "run" / "finetune.json").read_text())
    assert record["config"]["interpolation"] == 0.25 and record["moved"] > 0


def test_finetune_without_the_shared_data_replays_synthetic_scenes(tmp_path):
    """A clone without ../shared: the user's scenes (here made by grasp synth) fine-tune, and what is replayed
    against forgetting is grasp synth's scenes, made into the run; the command names the missing folder."""
    import os
    import subprocess
    import sys

    from models.finetune import REPLAY_SYNTH_SCENES
    from tests.conftest import REPO

    env = {**os.environ, "GRASP_DATA_ROOT": str(tmp_path / "no-data")}
    mine = tmp_path / "mine"
    run = subprocess.run(
        [sys.executable, "-m", "service.cli", "synth", "--out", str(mine), "--count", "2", "--seed", "3"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    argv = ["finetune", "--data", str(mine), "--out", str(tmp_path / "run"), "--steps", "1", "--workers", "0"]
    done = subprocess.run(
        [sys.executable, "-m", "service.cli", *argv], cwd=REPO, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert f"no base training scenes at {tmp_path / 'no-data' / 'cornell'}" in done.stderr
    assert len(list((tmp_path / "run" / "replay").glob("pcd*r.png"))) == REPLAY_SYNTH_SCENES
    assert json.loads((tmp_path / "run" / "finetune.json").read_text())["config"]["replay"] == str(
        tmp_path / "run" / "replay"
    )
    missing = subprocess.run(
        [sys.executable, "-m", "service.cli", *argv, "--replay", str(tmp_path / "nowhere")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    assert missing.returncode == 2 and f"--replay {tmp_path / 'nowhere'}: no such folder" in missing.stderr
