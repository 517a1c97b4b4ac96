import json

import cv2
import pytest

from service.cli import main as grasp
from tests.conftest import DEFAULT_ONNX

pytestmark = pytest.mark.data


@pytest.mark.parametrize("kind", ["checkpoint", "onnx"])
def test_evaluate_cli_on_a_few_scenes(kind, cornell_root, random_checkpoint, random_onnx, tmp_path, capsys):
    model = random_checkpoint if kind == "checkpoint" else random_onnx
    out, picture = tmp_path / "eval.json", tmp_path / "grid.png"
    rc = grasp(
        [
            "evaluate",
            "--data",
            str(cornell_root),
            "--model",
            str(model),
            "--limit",
            "4",
            "--json",
            str(out),
            "--grid",
            str(picture),
        ]
    )
    assert rc == 0
    result = json.loads(out.read_text())
    assert result["n"] == 4 and 0 <= result["correct"] <= 4
    assert result["accuracy"] == result["correct"] / 4
    assert result["command"].startswith("grasp evaluate --data ") and str(model) in result["command"]
    assert len(result["scenes"]) == 4
    assert cv2.imread(str(picture)) is not None
    assert "rectangle metric" in capsys.readouterr().out


def test_checkpoint_and_its_onnx_agree(cornell_root, random_checkpoint, random_onnx, tmp_path):
    results = []
    for model in (random_checkpoint, random_onnx):
        out = tmp_path / f"{model.suffix[1:]}.json"
        assert (
            grasp(["evaluate", "--data", str(cornell_root), "--model", str(model), "--limit", "6", "--json", str(out)])
            == 0
        )
        results.append(json.loads(out.read_text()))
    for a, b in zip(results[0]["scenes"], results[1]["scenes"], strict=True):
        assert a["grasp"]["center"] == pytest.approx(b["grasp"]["center"], abs=0.5)


def test_evaluate_object_wise_fold(cornell_root, random_onnx, tmp_path):
    out = tmp_path / "fold.json"
    assert (
        grasp(
            [
                "evaluate",
                "--data",
                str(cornell_root),
                "--model",
                str(random_onnx),
                "--split",
                "object",
                "--fold",
                "2",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert 10 <= json.loads(out.read_text())["n"] <= 22


def test_shipped_model_on_jacquard(jacquard_root, tmp_path):
    """Cross-dataset: the Cornell-trained default model on the Jacquard samples runs end to end."""
    if not DEFAULT_ONNX.exists():
        pytest.fail(f"{DEFAULT_ONNX} is missing")
    out = tmp_path / "jacquard.json"
    assert (
        grasp(
            [
                "evaluate",
                "--data",
                str(jacquard_root),
                "--format",
                "jacquard",
                "--model",
                str(DEFAULT_ONNX),
                "--json",
                str(out),
            ]
        )
        == 0
    )
    assert json.loads(out.read_text())["n"] == 8


def test_missing_data_root_is_a_clear_error(tmp_path, random_onnx, capsys):
    assert grasp(["evaluate", "--data", str(tmp_path / "nowhere"), "--model", str(random_onnx)]) == 2
    assert "does not exist" in capsys.readouterr().err
