"""The cornell-crops loader on the real files: geometry checked against the image itself."""

import math

import cv2
import numpy as np
import pytest

from models.crops import CROP_FRAME_SHAPE, crop_grasp, crop_view_matrix, load_cornell_crops, scene_blocks
from models.evaluation import evaluate_crops
from models.geometry import encode_targets, transform_grasps
from models.modelinfo import ModelInfo
from models.preprocess import InputSpec

pytestmark = pytest.mark.data


@pytest.fixture(scope="module")
def crops(crops_root):
    return load_cornell_crops(crops_root)


@pytest.fixture(scope="module")
def object_mask():
    """Pixels far in colour from the crop's median (the white table): the object, roughly. Each crop's mask
    is made once for the module (the tests read the same crops several ways)."""
    masks: dict[int, np.ndarray] = {}

    def mask(crop) -> np.ndarray:
        if id(crop) not in masks:
            lab = cv2.cvtColor(crop.rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
            masks[id(crop)] = np.linalg.norm(lab - np.median(lab.reshape(-1, 3), axis=0), axis=2) > 25
        return masks[id(crop)]

    return mask


def _fingertips_on_object(crops, object_mask, turn) -> float:
    """Share of points just inside/outside the opening's two ends (where fingers go) on the object."""
    hits = []
    for c in crops:
        mask = object_mask(c)
        for g in c.grasps:
            a = turn(g.angle)
            u = np.array([math.cos(a), math.sin(a)])
            for f in (-0.6, -0.5, 0.5, 0.6):
                x, y = np.round(np.asarray(g.center) + f * g.width * u).astype(int)
                if 0 <= x < 224 and 0 <= y < 224:
                    hits.append(mask[y, x])
    return float(np.mean(hits))


def test_loader_reads_every_crop_and_reports_the_quirks(crops):
    found, report = crops
    assert len(found) == 4996 and len({c.scene for c in found}) == 626
    assert all(c.rgb.shape == (224, 224, 3) and c.rgb.dtype == np.uint8 for c in found)
    # Rectangles whose centre fell outside the crop are dropped and named; 9 crops had only those.
    assert len(report.skipped_scenes) == 9 and all("no usable grasp" in m for m in report.skipped_scenes)
    assert report.skipped_grasps and all("off-crop" in m for m in report.skipped_grasps)


def test_rectangles_sit_on_object_pixels(crops, object_mask):
    found, _ = crops
    sample = found[::10]
    on = [object_mask(c)[int(g.center[1]), int(g.center[0])] for c in sample for g in c.grasps]
    assert np.mean(on) > 0.85


def test_binned_angle_maps_to_the_opening_direction(crops, object_mask):
    """With angle = -theta the jaws' ends land off the object; the mirrored or turned reading does not.

    Fingers close from outside the object, so the two ends of a correct opening lie on the table.
    Measured on these files: 0.25 with our mapping, 0.46 mirrored (+theta), 0.76 turned 90 deg.
    """
    found, _ = crops
    sample = found[::4]
    ours = _fingertips_on_object(sample, object_mask, lambda a: a)
    mirrored = _fingertips_on_object(sample, object_mask, lambda a: -a)
    turned = _fingertips_on_object(sample, object_mask, lambda a: a + math.pi / 2)
    assert ours < 0.35 and ours < mirrored - 0.1 and ours < turned - 0.3, (ours, mirrored, turned)


def test_label_line_geometry():
    g = crop_grasp(1, 10.0, 20.0, 50.0, 30.0)  # cls 1: theta = -90 deg
    assert g.center == (30.0, 25.0) and g.width == 40.0 and g.jaw_size == 10.0
    assert g.angle == pytest.approx(-math.pi / 2)  # -90 and +90 deg are one opening
    assert crop_grasp(7, 0, 0, 10, 4).angle == pytest.approx(math.radians(30))  # theta -30 deg, y down


def test_loader_survives_broken_files(crops_root, tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    src = crops_root / "images" / "pcd0201_1.jpg"
    for name in ("pcd0201_1", "pcd0201_2", "pcd0201_3"):
        (tmp_path / "images" / f"{name}.jpg").write_bytes(src.read_bytes())
    (tmp_path / "labels" / "pcd0201_1.txt").write_text(
        (crops_root / "labels" / "pcd0201_1.txt").read_text() + "25 1 2 3 4\nx 1 2 3 4\n5 1 2\n"
    )
    (tmp_path / "labels" / "pcd0201_2.txt").write_text("5 10 10 10 40\n")  # zero opening
    (tmp_path / "images" / "pcd0201_3.jpg").write_bytes(b"not a jpeg")
    (tmp_path / "labels" / "pcd0201_3.txt").write_text("5 10 10 40 20\n")
    found, report = load_cornell_crops(tmp_path)
    assert [c.name for c in found] == ["pcd0201_1"]
    assert len(report.skipped_grasps) == 4
    assert any("pcd0201_2" in m for m in report.skipped_scenes) and any("pcd0201_3" in m for m in report.skipped_scenes)


def test_scene_blocks_hold_out_whole_runs_of_consecutive_scenes():
    names = [f"pcd{n:04d}" for n in range(200, 300)]
    held = scene_blocks(names, block=10, every=5)
    assert len(held) == 20 and {f"pcd{n:04d}" for n in range(200, 210)} <= held
    assert not held & scene_blocks(names, block=10, every=5, offset=1)


class _Truth:
    """A predictor that answers with the encoded labels: checks the crop evaluation's geometry."""

    def __init__(self, crops, spec):
        self.info = ModelInfo(spec=spec, jaw_fraction=0.05)
        m = crop_view_matrix(spec.size)
        self.maps = [encode_targets(transform_grasps(c.grasps, m), spec.size, spec.width_scale) for c in crops]
        self.i = 0

    def predict(self, batch):
        chunk = self.maps[self.i : self.i + len(batch)]
        self.i += len(batch)
        return tuple(np.stack([m[k] for m in chunk]) for k in range(4))


def test_crop_evaluation_round_trips_the_labels(crops):
    found, _ = crops
    sample = found[::25]
    result = evaluate_crops(_Truth(sample, InputSpec()), sample)
    assert result.accuracy >= 0.97, f"{result.correct}/{result.n}"
    assert CROP_FRAME_SHAPE == (336, 336)


def test_evaluate_cli_scores_only_the_runs_held_out_crops(crops_root, random_onnx, tmp_path, capsys):
    """`grasp evaluate --format cornell-crops --run RUN` never scores crops the run trained on."""
    import json

    from service.cli import main as grasp

    (tmp_path / "summary.json").write_text(json.dumps({"val_crop_scenes": ["pcd0201", "pcd0202"]}))
    out = tmp_path / "crops.json"
    argv = ["evaluate", "--format", "cornell-crops", "--data", str(crops_root), "--model", str(random_onnx)]
    assert grasp([*argv, "--run", str(tmp_path), "--json", str(out)]) == 0
    scored = {s["name"].rsplit("_", 1)[0] for s in json.loads(out.read_text())["scenes"]}
    assert scored == {"pcd0201", "pcd0202"}
    assert grasp([*argv, "--run", str(tmp_path / "missing")]) == 2
    assert "needs a finished training run" in capsys.readouterr().err
