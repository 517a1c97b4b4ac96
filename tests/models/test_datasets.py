import shutil

import numpy as np
import pytest

from models.datasets import load_cornell, load_jacquard
from models.splits import k_fold, train_validation

pytestmark = pytest.mark.data


def test_cornell_loader_reads_every_shared_scene(cornell_root):
    scenes, report = load_cornell(cornell_root)
    assert len(scenes) == 81
    s = scenes[0]
    assert s.rgb.shape == (480, 640, 3) and s.rgb.dtype == np.uint8
    assert s.depth.shape == (480, 640) and s.depth.dtype == np.float32
    assert 0.3 < np.nanmedian(s.depth) < 3.0  # metres
    assert all(g.width > 1 and g.jaw_size > 1 for sc in scenes for g in sc.grasps)
    assert all(sc.object_id for sc in scenes), "every shared scene has an object id"
    # pcd0165cpos.txt holds a rectangle of NaN corners: it is dropped and reported, the scene kept.
    assert any("pcd0165cpos.txt" in msg for msg in report.skipped_grasps)
    assert "pcd0165" in {sc.name for sc in scenes}


def test_cornell_loader_survives_broken_files(cornell_root, tmp_path, caplog):
    src = next(cornell_root.rglob("pcd0100r.png")).parent
    for n in (100, 101, 102, 103):
        for suffix in ("r.png", "d.tiff", "cpos.txt"):
            shutil.copy(src / f"pcd0{n}{suffix}", tmp_path / f"pcd0{n}{suffix}")
    (tmp_path / "pcd0101r.png").write_bytes(b"not a png")
    (tmp_path / "pcd0102d.tiff").unlink()
    (tmp_path / "pcd0103cpos.txt").write_text("1 2\r\n3 4\r\nNaN NaN\r\n")
    with caplog.at_level("WARNING"):
        scenes, report = load_cornell(tmp_path)
    assert [s.name for s in scenes] == ["pcd0100"]
    reasons = " ".join(report.skipped_scenes)
    assert "pcd0101" in reasons and "pcd0102" in reasons and "pcd0103" in reasons
    assert "skipped scene" in caplog.text


def test_jacquard_loader_reads_both_depths(jacquard_root):
    perfect, _ = load_jacquard(jacquard_root)
    stereo, _ = load_jacquard(jacquard_root, depth="stereo")
    assert len(perfect) == len(stereo) == 8
    s = perfect[0]
    assert s.rgb.shape == (1024, 1024, 3)
    assert np.isfinite(s.depth).mean() > 0.99
    assert any(np.isnan(sc.depth).any() for sc in stereo)  # its -1 'invalid' readings become holes
    assert all(np.nanmin(sc.depth) > 0 for sc in stereo)
    assert {sc.object_id for sc in perfect} == {p.name for p in jacquard_root.iterdir() if p.is_dir()}
    assert all(len(sc.grasps) > 10 for sc in perfect)


def test_jacquard_loader_skips_malformed_lines(jacquard_root, tmp_path):
    obj = next(p for p in jacquard_root.iterdir() if p.is_dir())
    dst = tmp_path / obj.name
    shutil.copytree(obj, dst)
    grasps = next(dst.glob("0_*_grasps.txt"))
    grasps.write_text(grasps.read_text() + "572.8;508.4;87.0;169.5\nx;y;z;w;h\n")
    scenes, report = load_jacquard(tmp_path)
    assert len(report.skipped_grasps) == 2
    assert len(scenes) == len(list(dst.glob("*_RGB.png")))


def test_object_wise_folds_share_no_object(cornell_scenes):
    folds = k_fold(cornell_scenes, "object", 5, seed=0)
    assert sorted(i for f in folds for i in f.test) == list(range(len(cornell_scenes)))
    for f in folds:
        train = {cornell_scenes[i].object_id for i in f.train}
        test = {cornell_scenes[i].object_id for i in f.test}
        assert not train & test
        assert 10 <= len(f.test) <= 22
        tr, val = train_validation(cornell_scenes, f.train, "object", 0.15, seed=0)
        assert not {cornell_scenes[i].object_id for i in tr} & {cornell_scenes[i].object_id for i in val}
        assert set(tr) | set(val) == set(f.train)


def test_image_wise_folds_are_a_seeded_partition(cornell_scenes):
    a = k_fold(cornell_scenes, "image", 5, seed=3)
    b = k_fold(cornell_scenes, "image", 5, seed=3)
    assert a == b
    assert sorted(i for f in a for i in f.test) == list(range(len(cornell_scenes)))
    assert {len(f.test) for f in a} <= {16, 17}


def test_a_scene_of_failing_rectangles_alone_is_kept_only_when_asked(cornell_root, tmp_path):
    src = next(cornell_root.rglob("pcd0100r.png")).parent
    for n in (100, 101):
        for suffix in ("r.png", "d.tiff", "cpos.txt"):
            shutil.copy(src / f"pcd0{n}{suffix}", tmp_path / f"pcd0{n}{suffix}")
    (tmp_path / "pcd0100cneg.txt").write_text((tmp_path / "pcd0100cpos.txt").read_text())
    (tmp_path / "pcd0100cpos.txt").write_text("")  # a robot's missed tries, nothing good
    (tmp_path / "pcd0101cpos.txt").write_text("")  # no rectangle at all
    scenes, report = load_cornell(tmp_path)
    assert scenes == [] and "pcd0100: no usable grasp rectangle" in " ".join(report.skipped_scenes)
    scenes, report = load_cornell(tmp_path, negatives_only=True)
    assert [s.name for s in scenes] == ["pcd0100"] and not scenes[0].grasps and len(scenes[0].negatives) > 0
    assert "pcd0101: no usable grasp rectangle, good or failing" in report.skipped_scenes
