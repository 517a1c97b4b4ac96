"""`torchrun` with 2 CPU processes (gloo): equal weights on both ranks, one set of files, resumable."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from models.checkpoint import load_model
from models.distributed import weights_digest

HERE = Path(__file__).resolve().parent


def _torchrun(script: list[str], out: Path, root: Path, *extra: str) -> subprocess.CompletedProcess:
    argv = f"train --data {root} --out {out} --steps 4 --val-every 2 --batch-size 4 --limit 6 --workers 0"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    proc = subprocess.Popen(
        [*cmd, *script, *argv.split(), "--val-fraction", "0", "--precision", "fp32", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=HERE.parent.parent,
        start_new_session=True,  # a hung rank is killed with torchrun, not left behind
    )
    try:
        out, err = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _grasp() -> list[str]:
    entry = shutil.which("grasp", path=str(Path(sys.executable).parent))
    assert entry, "the grasp entry point is not installed beside this interpreter"
    return [entry]


@pytest.fixture(scope="module")
def straight(cornell_root, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("ddp") / "straight"
    run = _torchrun(_grasp(), out, cornell_root)
    assert run.returncode == 0, run.stderr[-3000:]
    return out, run


def test_both_ranks_hold_the_same_weights_and_rank_0_alone_writes(straight):
    out, run = straight
    history = json.loads((out / "history.json").read_text())
    assert [r["step"] for r in history] == [2, 4] and all(r["ranks"] == 2 for r in history)
    for r in history:  # each rank's own digest of its parameters, gathered after the step
        assert len(r["weights_sha256"]) == 2 and len(set(r["weights_sha256"])) == 1
    assert history[0]["weights_sha256"] != history[1]["weights_sha256"]  # the steps did move the weights
    model, _, _ = load_model(out / "last.pt")
    assert weights_digest(model) == history[1]["weights_sha256"][0]  # the checkpoint holds those weights
    assert sorted(p.name for p in out.iterdir()) == ["best.pt", "final.pt", "history.json", "last.pt", "summary.json"]
    log = run.stdout + run.stderr
    assert log.count("step 2: ") == 1 and log.count("rank 0 of 2") == 1 and "rank 1 of 2" not in log


def test_a_cut_distributed_run_resumes_to_the_same_weights(straight, cornell_root, tmp_path):
    cut = tmp_path / "cut"
    died = _torchrun([str(HERE / "ddp_cut.py")], cut, cornell_root)
    assert died.returncode != 0 and "session ended" in died.stderr
    assert json.loads((cut / "history.json").read_text())[-1]["step"] == 2 and not (cut / "final.pt").exists()
    resumed = _torchrun(_grasp(), cut, cornell_root, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    a = torch.load(straight[0] / "final.pt", weights_only=False)["model"]
    b = torch.load(cut / "final.pt", weights_only=False)["model"]
    assert all(torch.allclose(a[k].float(), b[k].float(), atol=1e-6) for k in a)
