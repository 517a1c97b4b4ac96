import json

import numpy as np
import pytest
import torch

pytest.importorskip("torch")

from models.batches import BatchRecipe, TrainBatches, sample_crop, sample_scene
from models.crops import load_cornell_crops
from models.preprocess import MISSING_DEPTH, InputSpec
from models.training.config import TrainConfig
from models.training.loop import train
from service.cli import main as grasp
from tests.conftest import CROPS, require

pytestmark = [pytest.mark.data, pytest.mark.slow]


def _config(root, out, **kw) -> TrainConfig:
    base = dict(
        data=root,
        out=out,
        steps=2,
        batch_size=2,
        limit=12,
        val_fraction=0.2,
        val_every=1,
        fold=0,
        folds=3,
        split="image",
        precision="fp32",
        workers=0,
    )
    return TrainConfig(**{**base, **kw})


def test_two_step_training_smoke_run(cornell_root, tmp_path):
    summary = train(_config(cornell_root, tmp_path))
    assert all((tmp_path / f).exists() for f in ("best.pt", "last.pt", "final.pt"))
    assert summary["parameters"] == 1_718_132
    assert [h["step"] for h in summary["history"]] == [1, 2] and summary["test"]["n"] == 4
    assert {"loss", "train_accuracy", "val_accuracy", "samples_per_s"} <= set(summary["history"][0])
    assert json.loads((tmp_path / "history.json").read_text()) == summary["history"]
    assert not set(summary["train_scenes"]) & set(summary["test_scenes"])
    assert not set(summary["val_scenes"]) & set(summary["test_scenes"])


def test_interrupted_run_resumes_to_the_same_weights(cornell_root, tmp_path, monkeypatch):
    """Killed after its first checkpoint and resumed, a run ends where an uninterrupted one does."""
    import torch

    import models.training.loop as training

    straight = train(_config(cornell_root, tmp_path / "straight", steps=4, val_every=2, val_fraction=0.0))
    real = training._validate
    calls = []

    def dies_on_second_validation(*args):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("session ended")
        return real(*args)

    monkeypatch.setattr(training, "_validate", dies_on_second_validation)
    with pytest.raises(KeyboardInterrupt):
        train(_config(cornell_root, tmp_path / "cut", steps=4, val_every=2, val_fraction=0.0))
    monkeypatch.setattr(training, "_validate", real)
    resumed = train(_config(cornell_root, tmp_path / "cut", steps=4, val_every=2, val_fraction=0.0, resume=True))
    assert [h["step"] for h in resumed["history"]] == [2, 4]
    assert resumed["history"][1]["loss"] == pytest.approx(straight["history"][1]["loss"], rel=1e-5)
    a = torch.load(tmp_path / "straight" / "last.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "cut" / "last.pt", weights_only=False)["model"]
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-5) for k in a)


def test_resume_of_an_epoch_based_checkpoint_says_why(cornell_root, tmp_path, capsys):
    """A last.pt from before step counting (no "ema", no "step") stops with a clear error."""
    import torch

    train(_config(cornell_root, tmp_path, val_fraction=0.0))
    ckpt = torch.load(tmp_path / "last.pt", weights_only=False)
    del ckpt["ema"]
    ckpt["state"] = {"epoch": 150, "best_score": [1.0, -0.1], "best_epoch": 120, "history": []}
    torch.save(ckpt, tmp_path / "last.pt")
    argv = f"train --data {cornell_root} --out {tmp_path} --steps 2 --limit 12 --workers 0 --resume"
    assert grasp(argv.split()) == 2
    assert "epoch-based trainer" in capsys.readouterr().err


def test_data_workers_make_the_same_batches(cornell_root, tmp_path):
    a = train(_config(cornell_root, tmp_path / "a", val_fraction=0.0, workers=0))
    b = train(_config(cornell_root, tmp_path / "b", val_fraction=0.0, workers=1))
    assert a["history"][1]["loss"] == pytest.approx(b["history"][1]["loss"], rel=1e-6)


def test_train_cli_object_wise_fold(cornell_root, tmp_path, capsys):
    rc = grasp(
        [
            "train",
            "--data",
            str(cornell_root),
            "--out",
            str(tmp_path),
            "--steps",
            "2",
            "--batch-size",
            "2",
            "--workers",
            "0",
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
    argv = f"crossval --data {cornell_root} --out {tmp_path} --folds 2 --steps 1 --batch-size 2 --workers 0"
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
    spec, scene = InputSpec(), cornell_scenes[0]
    x, targets = sample_scene(scene, spec, BatchRecipe(rgb_dropout=1.0), np.random.default_rng(0))
    assert not x[:3].any() and x[3].any() and targets[0].any()
    kept, _ = sample_scene(scene, spec, BatchRecipe(), np.random.default_rng(0))
    assert kept[:3].any()


def test_depth_dropout_shows_depth_as_missing_not_as_a_flat_table(cornell_scenes):
    spec, scene = InputSpec(), cornell_scenes[0]
    x, targets = sample_scene(scene, spec, BatchRecipe(depth_dropout=1.0), np.random.default_rng(0))
    assert (x[3] == MISSING_DEPTH).all() and x[:3].any() and targets[0].any()
    kept, _ = sample_scene(scene, spec, BatchRecipe(), np.random.default_rng(0))
    assert (kept[3] > 0.1).any() and (kept[3] != MISSING_DEPTH).mean() > 0.99


def test_mixed_batches_hold_a_fixed_share_of_crops(cornell_scenes):
    crops, _ = load_cornell_crops(require(CROPS), limit=20)
    batches = TrainBatches(
        cornell_scenes[:10], crops, InputSpec(), BatchRecipe(), batch_size=6, crops_per_batch=2, steps=3, seed=0
    )
    x, y = batches[1]
    assert x.shape == (6, 4, 224, 224) and y.shape == (6, 6, 224, 224)
    assert (x[4:, 3] == MISSING_DEPTH).all() and not (x[:4, 3] == MISSING_DEPTH).all(dim=(1, 2)).any()
    again, _ = batches[1]
    assert (again == x).all()  # a batch is a function of (seed, step): resumes see the same data
    crop_x, crop_y = sample_crop(crops[0], InputSpec(), BatchRecipe(augment=None), np.random.default_rng(0))
    assert (crop_x[3] == MISSING_DEPTH).all() and crop_y[0].any()


def test_crops_per_batch_needs_the_crops(tmp_path):
    with pytest.raises(ValueError, match="crops"):
        TrainConfig(data=tmp_path, out=tmp_path, crops_per_batch=2)


def test_kept_model_is_the_weight_average(cornell_root, tmp_path):
    """best.pt holds the averaged weights (what is validated and shipped), last.pt the raw ones."""
    import torch

    train(_config(cornell_root, tmp_path, val_fraction=0.0, ema_decay=0.5))
    best = torch.load(tmp_path / "best.pt", weights_only=False)
    last = torch.load(tmp_path / "last.pt", weights_only=False)
    key = "encoder.0.0.weight"
    assert not torch.equal(best["model"][key], last["model"][key])
    assert torch.equal(best["model"][key], last["ema"]["module." + key])


def test_ema_decay_must_leave_room_for_new_weights(tmp_path):
    with pytest.raises(ValueError, match="ema_decay"):
        TrainConfig(data=tmp_path, out=tmp_path, ema_decay=1.0)


def test_train_cli_passes_the_target_and_averaging_options(cornell_root, tmp_path):
    argv = f"train --data {cornell_root} --out {tmp_path} --steps 1 --batch-size 2 --workers 0 --limit 8"
    options = ["--peaked-quality", "--ema-decay", "0.9", "--width-weight", "4", "--object-negatives", "2"]
    options += ["--precision", "fp32"]
    assert grasp([*argv.split(), *options]) == 0
    config = json.loads((tmp_path / "summary.json").read_text())["config"]
    assert config["peaked_quality"] is True and config["ema_decay"] == 0.9 and config["width_weight"] == 4.0
    assert config["object_negatives"] == 2.0


def test_train_cli_starts_from_init_weights(cornell_root, tmp_path):
    from models.checkpoint import load_model

    argv = f"train --data {cornell_root} --steps 1 --batch-size 2 --workers 0 --limit 8 --precision fp32 --lr 1e-9"
    init = str(tmp_path / "a" / "final.pt")
    assert grasp([*argv.split(), "--out", str(tmp_path / "a")]) == 0
    assert grasp([*argv.split(), "--out", str(tmp_path / "b"), "--seed", "1", "--init", init]) == 0
    assert grasp([*argv.split(), "--out", str(tmp_path / "c"), "--seed", "1"]) == 0
    assert grasp([*argv.split(), "--out", str(tmp_path / "d"), "--init", init, "--support-degree", "4"]) == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["config"]["init"] == init
    a, b, c = (load_model(tmp_path / run / "final.pt")[0].state_dict()["quality.weight"] for run in "abc")
    assert torch.allclose(a, b, atol=1e-6)  # one step at lr 1e-9 from a's weights
    assert not torch.allclose(a, c, atol=1e-3)  # the same seed and step without --init
    degrees = [load_model(tmp_path / run / "final.pt")[1].spec.support_degree for run in "abd"]
    assert degrees == [2, 2, 4]  # the base's degree unless the run asks for another


def test_support_degree_is_checked_once_in_the_config(tmp_path):
    for degree in (0, 7):
        with pytest.raises(ValueError, match="support_degree"):
            TrainConfig(data=tmp_path, out=tmp_path, support_degree=degree)


def test_width_weight_scales_only_the_width_term():
    import torch

    from models.training.loss import grasp_loss as _loss

    y = torch.zeros(1, 4, 8, 8)
    y[:, 0, 2:4, 2:4] = 1.0
    y[:, 3, 2:4, 2:4] = 0.5
    exact = tuple(y[:, i : i + 1].clone() for i in range(4))
    off_width = (*exact[:3], exact[3] + 0.2)  # only the width prediction is wrong
    base = _loss(exact, y).item()
    assert base == pytest.approx(0.0)
    assert _loss(off_width, y, width_weight=10.0).item() == pytest.approx(10 * _loss(off_width, y).item())


def test_object_negatives_charge_a_false_grasp_on_an_object_not_one_on_the_table():
    from models.training.loss import grasp_loss as _loss

    y = torch.zeros(1, 4, 16, 16)
    y[:, 0, 2:4, 2:4] = 1.0  # the labelled grasp
    standing = torch.zeros(1, 16, 16, dtype=torch.bool)
    standing[:, 1:9, 1:9] = True  # the object it is on, larger than the label
    exact = tuple(y[:, i : i + 1].clone() for i in range(4))
    on_object, on_table = (tuple(t.clone() for t in exact) for _ in range(2))
    on_object[0][:, 0, 6:8, 6:8] = 1.0  # unlabelled, on the object
    on_table[0][:, 0, 12:14, 12:14] = 1.0  # unlabelled, on the empty table
    plain = _loss(on_object, y).item()
    assert plain == pytest.approx(_loss(on_table, y).item())  # the balanced loss cannot tell them apart
    assert _loss(on_table, y, 10.0, standing, 1.0).item() == pytest.approx(plain)
    extra = _loss(on_object, y, 10.0, standing, 1.0).item() - plain
    assert extra == pytest.approx(0.5 * 4 / (64 - 4))  # smooth L1 of 1.0 on 4 of the 60 unlabelled object pixels
    assert _loss(on_object, y, 10.0, None, 1.0).item() == pytest.approx(plain)


def test_labelled_failing_grasps_are_charged_where_no_positive_covers_them(cornell_scenes):
    from models.geometry import Grasp, negative_mask
    from models.training.loss import grasp_loss as _loss

    y = torch.zeros(1, 5, 16, 16)
    y[:, 0, 2:4, 2:4] = 1.0  # the labelled grasp
    y[:, 4, 2:8, 2:8] = 1.0  # a failing grasp overlapping it: 32 of its 36 pixels are not positive
    pred = [y[:, i : i + 1].clone() for i in range(4)]
    pred[0][:, 0, 2:8, 2:8] = 1.0  # the network says "grasp" over the whole failing region
    plain = _loss(tuple(pred), y).item()
    extra = _loss(tuple(pred), y, negatives=1.0).item() - plain
    assert extra == pytest.approx(0.5)  # smooth L1 of 1.0, averaged over the 32 failing, unlabelled pixels
    mask = negative_mask([Grasp((8.0, 8.0), 0.0, 12.0, 4.0)], 16)
    assert 16 <= mask.sum() <= 25  # the middle third of the opening (4 px) by the jaw (4 px), edges included
    assert sum(len(s.negatives) for s in cornell_scenes) > 100  # Cornell's cneg files are read


def test_a_batch_without_a_positive_still_learns_its_failing_grasps():
    from models.training.loss import grasp_loss as _loss

    y = torch.zeros(1, 5, 16, 16)
    y[:, 4, 2:8, 2:8] = 1.0  # only a failing grasp: a robot's missed try
    pred = [torch.zeros(1, 1, 16, 16, requires_grad=True) for _ in range(4)]
    with torch.no_grad():
        pred[0][:, 0, 2:8, 2:8] = 1.0  # the network says "grasp" where the try failed
    plain = _loss(tuple(pred), y).item()
    loss = _loss(tuple(pred), y, negatives=1.0)
    assert loss.item() - plain == pytest.approx(0.5)  # smooth L1 of 1.0 on the 36 failing pixels
    loss.backward()
    assert pred[0].grad[0, 0, 4, 4] > 0  # pushed down where the try failed


def test_a_partially_labelled_sample_leaves_its_untried_object_pixels_alone():
    """An outcomes scene knows one good grasp, not that the rest of the object is bad: a "grasp" said
    elsewhere on the object costs nothing there, on the table it still does, and labelled whole it does."""
    from models.training.loss import grasp_loss as _loss

    y = torch.zeros(1, 6, 16, 16)
    y[:, 0, 2:4, 2:4] = 1.0  # the grasp the robot tried, and it held
    standing = torch.zeros(1, 16, 16, dtype=torch.bool)
    standing[:, 1:9, 1:9] = True  # the object
    exact = tuple(y[:, i : i + 1].clone() for i in range(4))
    on_object, on_table = (tuple(t.clone() for t in exact) for _ in range(2))
    on_object[0][:, 0, 6:8, 6:8] = 1.0  # untried, on the object
    on_table[0][:, 0, 12:14, 12:14] = 1.0  # on the empty table
    whole = (_loss(exact, y, 10.0, standing, 1.0).item(), _loss(on_object, y, 10.0, standing, 1.0).item())
    assert whole[1] > whole[0]  # labelled whole: the untried pixel is charged
    y[:, 5] = 1.0  # labelled only where tried
    base = _loss(exact, y, 10.0, standing, 1.0).item()
    assert _loss(on_object, y, 10.0, standing, 1.0).item() == pytest.approx(base)
    assert _loss(on_table, y, 10.0, standing, 1.0).item() > base
    assert _loss(on_table, y, 10.0, None, 1.0).item() == pytest.approx(base)  # no depth: nothing else known


def test_an_outcomes_scene_loads_partial_and_samples_a_partial_plane(cornell_scenes, tmp_path):
    from models.datasets import load_cornell
    from service.dataset import SceneStore

    scene = cornell_scenes[0]
    store = SceneStore(tmp_path / "dataset", max_scenes=2)
    store.add(scene.rgb, scene.depth, [scene.grasps[0].corners()], [], outcomes={"outcomes": {"0": True}})
    store.add(scene.rgb, scene.depth, [g.corners() for g in scene.grasps], [])
    tried, drawn = load_cornell(tmp_path / "dataset")[0]
    assert tried.partial and not drawn.partial
    spec = InputSpec()
    planes = [sample_scene(s, spec, BatchRecipe(), np.random.default_rng(0))[1] for s in (tried, drawn)]
    assert planes[0].shape[0] == 6 and planes[0][5].min() == 1.0 and planes[1][5].max() == 0.0


def test_l2_sp_is_the_squared_distance_from_the_base_and_needs_one(tmp_path):
    from models.training.loss import l2_sp

    w = [torch.ones(2, 3), torch.zeros(4)]
    anchors = [torch.ones(2, 3), torch.full((4,), 0.5)]
    assert l2_sp(w, anchors).item() == pytest.approx(4 * 0.25)
    assert l2_sp(anchors, anchors).item() == 0.0
    with pytest.raises(ValueError, match="needs init"):
        TrainConfig(data=tmp_path, out=tmp_path, l2sp=0.1)


def test_interpolated_weights_lie_between_base_and_fine_tune_batchnorm_statistics_too():
    from models.network import rescnn
    from models.training.blend import interpolate_weights

    torch.manual_seed(0)
    base, tuned = rescnn().state_dict(), rescnn().state_dict()
    tuned["encoder.0.1.running_mean"] += 1.0
    tuned["encoder.0.1.num_batches_tracked"] += 7
    half = interpolate_weights(base, tuned, 0.5)
    for name in ("encoder.0.0.weight", "encoder.0.1.running_mean"):
        assert torch.allclose(half[name], (base[name] + tuned[name]) / 2)
    assert half["encoder.0.1.num_batches_tracked"] == tuned["encoder.0.1.num_batches_tracked"]
    none = interpolate_weights(base, tuned, 0.0)
    assert all(torch.equal(none[k], base[k]) for k in base if base[k].is_floating_point())
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        interpolate_weights(base, tuned, 1.5)


def test_object_negatives_need_the_depth_channel(tmp_path):
    with pytest.raises(ValueError, match="depth channel"):
        TrainConfig(data=tmp_path, out=tmp_path, object_negatives=1.0, in_channels=3)


def test_ranks_share_out_exactly_the_batch_one_process_makes(cornell_scenes):
    """Under torchrun each rank makes samples j = rank, rank + world, ... of the same step's batch."""
    kw = dict(batch_size=6, crops_per_batch=0, steps=3, seed=0, replay=cornell_scenes[10:14], replay_per_batch=2)
    scenes, spec, recipe = cornell_scenes[:10], InputSpec(), BatchRecipe()
    whole, _ = TrainBatches(scenes, [], spec, recipe, **kw)[2]
    shares = [TrainBatches(scenes, [], spec, recipe, rank=r, world=2, **kw)[2][0] for r in (0, 1)]
    assert [len(s) for s in shares] == [3, 3]
    assert torch.equal(whole[0::2], shares[0]) and torch.equal(whole[1::2], shares[1])
    with pytest.raises(ValueError, match="split evenly"):
        TrainBatches(scenes, [], spec, recipe, rank=0, world=4, **kw)


def test_a_fine_tune_needs_a_base_to_freeze_and_room_in_the_batch(tmp_path):
    with pytest.raises(ValueError, match="needs init"):
        TrainConfig(data=tmp_path, out=tmp_path, freeze="bn")
    with pytest.raises(ValueError, match="leave no room"):
        TrainConfig(data=tmp_path, out=tmp_path, replay=tmp_path, replay_per_batch=8)


def test_copy_paste_lays_training_objects_with_their_labels(cornell_scenes):
    from models.batches import PasteBank

    scenes = cornell_scenes[:12]
    bank = PasteBank(scenes)
    assert {c.scene for c in bank.cutouts} <= {s.name for s in scenes}  # only the scenes it was given
    laid = bank.lay_on(scenes[0], 2, np.random.default_rng(0))
    assert len(laid.grasps) > len(scenes[0].grasps) and not np.array_equal(laid.rgb, scenes[0].rgb)
    own = [g for g in laid.grasps if g in scenes[0].grasps]
    assert own == scenes[0].grasps  # the scene keeps its own object and labels
    recipe = BatchRecipe(paste=1.0)
    x, y = sample_scene(scenes[0], InputSpec(), recipe, np.random.default_rng(1), bank)
    again, _ = sample_scene(scenes[0], InputSpec(), recipe, np.random.default_rng(1), bank)
    _, plain_y = sample_scene(scenes[0], InputSpec(), BatchRecipe(), np.random.default_rng(1), bank)
    assert np.array_equal(x, again) and y[0].sum() > plain_y[0].sum()  # more grasp pixels: the pasted labels


def test_an_rgb_checkpoint_starts_an_rgbd_run_with_depth_filters_at_zero(cornell_root, tmp_path):
    from models.checkpoint import load_model

    train(_config(cornell_root, tmp_path / "rgb", in_channels=3, steps=1))
    rgb_model, rgb_info, _ = load_model(tmp_path / "rgb" / "final.pt")
    assert rgb_info.spec.in_channels == 3
    cfg = _config(cornell_root, tmp_path / "rgbd", init=tmp_path / "rgb" / "final.pt", steps=1, lr=1e-12)
    train(cfg)
    model, info, _ = load_model(tmp_path / "rgbd" / "final.pt")
    assert info.spec.in_channels == 4 and info.spec.support_degree == 2
    first = model.state_dict()["encoder.0.0.weight"]
    assert torch.allclose(first[:, :3], rgb_model.state_dict()["encoder.0.0.weight"], atol=1e-6)
    assert first[:, 3].abs().max() < 1e-6  # a 1e-12 step leaves the depth filters where they started
