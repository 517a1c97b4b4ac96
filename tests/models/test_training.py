import json

import numpy as np
import pytest

pytest.importorskip("torch")

from models.preprocess import InputSpec, RandomAffine
from models.training import TrainConfig, _sample, train
from service.cli import main as grasp

pytestmark = [pytest.mark.data, pytest.mark.slow]


def _config(root, out, **kw) -> TrainConfig:
    base = dict(
        data=root,
        out=out,
        epochs=2,
        batch_size=2,
        limit=12,
        max_steps=1,
        val_fraction=0.2,
        val_every=1,
        fold=0,
        folds=3,
        split="image",
        precision="fp32",
    )
    return TrainConfig(**{**base, **kw})


def test_two_step_training_smoke_run_then_resume(cornell_root, tmp_path):
    summary = train(_config(cornell_root, tmp_path, epochs=1))
    assert (tmp_path / "best.pt").exists() and (tmp_path / "last.pt").exists()
    assert summary["parameters"] == 1_718_132
    assert len(summary["history"]) == 1 and summary["test"]["n"] == 4
    assert not set(summary["train_scenes"]) & set(summary["test_scenes"])
    assert not set(summary["val_scenes"]) & set(summary["test_scenes"])

    resumed = train(_config(cornell_root, tmp_path, epochs=2, resume=True))
    assert [h["epoch"] for h in resumed["history"]] == [1, 2]
    assert json.loads((tmp_path / "summary.json").read_text())["best_epoch"] in (1, 2)


def test_training_is_seeded(cornell_root, tmp_path):
    a = train(_config(cornell_root, tmp_path / "a", epochs=1, val_fraction=0.0))
    b = train(_config(cornell_root, tmp_path / "b", epochs=1, val_fraction=0.0))
    assert a["history"][0]["loss"] == pytest.approx(b["history"][0]["loss"], rel=1e-6)


def test_train_cli_object_wise_fold(cornell_root, tmp_path, capsys):
    rc = grasp(
        [
            "train",
            "--data",
            str(cornell_root),
            "--out",
            str(tmp_path),
            "--epochs",
            "1",
            "--batch-size",
            "2",
            "--max-steps",
            "2",
            "--split",
            "object",
            "--fold",
            "1",
            "--precision",
            "fp32",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["test"]["n"] > 0 and 0 <= out["test"]["accuracy"] <= 1


def test_crossval_cli_pools_folds_names_objects_and_resumes(cornell_root, tmp_path):
    argv = f"crossval --data {cornell_root} --out {tmp_path} --folds 2 --epochs 1 --batch-size 2 --max-steps 1"
    argv += " --limit 12 --split object --precision fp32"
    assert grasp(argv.split()) == 0
    report = json.loads((tmp_path / "crossval.json").read_text())
    assert report["command"] == "grasp " + argv and report["split"] == "object"
    assert [f["fold"] for f in report["folds"]] == [0, 1]
    assert report["n"] == sum(f["n"] for f in report["folds"]) == 12
    seen = [set(f["test_objects"]) for f in report["folds"]]
    assert seen[0] and seen[1] and not seen[0] & seen[1]  # object-wise: no object on both sides
    for f in report["folds"]:
        assert len(f["failed_objects"]) == len(f["failed"]) and set(f["failed_objects"]) <= set(f["test_objects"])
    stamp = (tmp_path / "fold0" / "summary.json").stat().st_mtime_ns
    assert grasp(argv.split()) == 0  # finished folds are read back, not trained again
    assert (tmp_path / "fold0" / "summary.json").stat().st_mtime_ns == stamp
    assert json.loads((tmp_path / "crossval.json").read_text())["folds"] == report["folds"]
    assert grasp([*argv.split(), "--ema-decay", "0.5"]) == 2  # another recipe: not pooled with these folds
    assert (tmp_path / "fold0" / "summary.json").stat().st_mtime_ns == stamp


def test_rgb_dropout_blanks_colour_and_keeps_depth(cornell_scenes):
    spec, aug, scene = InputSpec(), RandomAffine(), cornell_scenes[0]
    x, targets = _sample(scene, spec, aug, np.random.default_rng(0), rgb_dropout=1.0)
    assert not x[:3].any() and x[3].any() and targets[0].any()
    kept, _ = _sample(scene, spec, aug, np.random.default_rng(0), rgb_dropout=0.0)
    assert kept[:3].any()


def test_kept_model_is_the_weight_average(cornell_root, tmp_path):
    """best.pt holds the averaged weights (what is validated and shipped), last.pt the raw ones."""
    import torch

    train(_config(cornell_root, tmp_path, epochs=2, max_steps=2, val_fraction=0.0, ema_decay=0.5))
    best = torch.load(tmp_path / "best.pt", weights_only=False)
    last = torch.load(tmp_path / "last.pt", weights_only=False)
    key = "encoder.0.0.weight"
    assert not torch.equal(best["model"][key], last["model"][key])
    assert torch.equal(best["model"][key], last["ema"]["module." + key])


def test_ema_decay_must_leave_room_for_new_weights(tmp_path):
    with pytest.raises(ValueError, match="ema_decay"):
        TrainConfig(data=tmp_path, out=tmp_path, ema_decay=1.0)


def test_train_cli_passes_the_target_and_averaging_options(cornell_root, tmp_path):
    argv = f"train --data {cornell_root} --out {tmp_path} --epochs 1 --batch-size 2 --max-steps 1 --limit 8"
    options = ["--peaked-quality", "--ema-decay", "0.9", "--width-weight", "4", "--precision", "fp32"]
    assert grasp([*argv.split(), *options]) == 0
    config = json.loads((tmp_path / "summary.json").read_text())["config"]
    assert config["peaked_quality"] is True and config["ema_decay"] == 0.9 and config["width_weight"] == 4.0


def test_width_weight_scales_only_the_width_term():
    import torch

    from models.training import _loss

    y = torch.zeros(1, 4, 8, 8)
    y[:, 0, 2:4, 2:4] = 1.0
    y[:, 3, 2:4, 2:4] = 0.5
    exact = tuple(y[:, i : i + 1].clone() for i in range(4))
    off_width = (*exact[:3], exact[3] + 0.2)  # only the width prediction is wrong
    base = _loss(exact, y).item()
    assert base == pytest.approx(0.0)
    assert _loss(off_width, y, width_weight=10.0).item() == pytest.approx(10 * _loss(off_width, y).item())
