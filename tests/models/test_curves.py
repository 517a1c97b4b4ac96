"""Training curves draw from a run directory or from a recorded history, and refuse anything else."""

from pathlib import Path

import cv2
import pytest

from models import curves

RESULTS = Path(__file__).resolve().parents[2] / "benchmarks" / "results"


def test_curves_draw_a_run_directory_and_recorded_files_side_by_side(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / "history.json").write_text((RESULTS / "history_1.2.0.json").read_text())
    out = tmp_path / "curves.png"
    argv = [str(run), f"seed 1={RESULTS / 'summary_1.2.0_seed1.json'}", "--out", str(out)]
    assert curves.main(argv) == 0
    one = cv2.imread(str(out))
    assert curves.main([str(run), "--out", str(out)]) == 0
    assert one.shape[1] > 1.8 * cv2.imread(str(out)).shape[1]  # two columns against one


@pytest.mark.parametrize("content", ['{"config": {}}', "[1, 2]", '[{"loss": 0.1}]'])
def test_curves_refuse_a_file_without_a_history(tmp_path: Path, content: str) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    with pytest.raises(SystemExit) as exc:
        curves.main([str(bad), "--out", str(tmp_path / "x.png")])
    assert exc.value.code == 2


def test_curves_name_a_missing_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        curves.main([str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")])
    assert "nope" in capsys.readouterr().err
