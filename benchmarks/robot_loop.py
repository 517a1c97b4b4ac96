"""The robot's own loop, end to end through a real service: try, report, retry, learn, compare, swap.

What a deployed robot does with objects the model never saw, with no person drawing a label:

1. for the first scene of each unseen object, up to ``--tries`` attempts: ``POST /detect`` (v2, the
   client) with the earlier misses as ``exclude``, each try judged by the rectangle metric against
   the scene's labels (the simulated robot's gripper), its outcome posted to ``/feedback``;
2. ``GET /dataset/archive``: the outcomes became dataset scenes; ``grasp finetune`` with its
   defaults on them (a child process, as an operator runs it), replaying the base's own training
   scenes (with the shared data as replay, the taught objects' other scenes would leak in);
3. the robot keeps working with the served model: one try on each other scene of the taught
   objects and each other unseen object (Jacquard), outcomes reported (frames the candidate never
   trained on); ``POST /v2/repository/models/{name}/compare``, then the load with ``refuse_if_worse``;
4. the first try with the model served after the load on those scenes and on the base's training
   scenes (the shared fit), against the first tries before.

Unseen objects are those of a training summary's test or validation scenes (the shipped model's:
``benchmarks/results/summary_1.2.0_seed1.json``).

    python -m benchmarks.robot_loop --json benchmarks/results/robot_loop.json
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import httpx

from benchmarks.stats import command_line
from models.datasets import DEFAULT_CORNELL_ROOT, DEFAULT_JACQUARD_ROOT, Scene, cornell_objects, load_dataset
from models.geometry import grasp_matches
from models.shipped import SHIPPED_ONNX
from service.client import DetectResult, GraspClient
from service.launcher import running_server

__all__ = ["first_tries", "teach_by_outcomes"]

SHIPPED_SUMMARY = Path(__file__).resolve().parent / "results" / "summary_1.2.0_seed1.json"


def _hit(result: DetectResult, scene: Scene) -> bool:
    """Did the answer's first grasp hold the object (the rectangle metric against the scene's labels)?"""
    from models.geometry import Grasp

    if not result.grasps:
        return False
    g = result.grasps[0]
    return grasp_matches(Grasp(g.center, g.angle, g.width, g.jaw_size), scene.grasps)


def teach_by_outcomes(client: GraspClient, scene: Scene, tries: int) -> list[bool]:
    """One scene, tried until a success or ``tries`` misses; every outcome reported. The outcomes, in order."""
    missed, outcomes = [], []
    for _ in range(tries):
        result = client.detect(scene.rgb, scene.depth, top_k=1, exclude=missed)
        ok = _hit(result, scene)
        client.feedback(result.detection_id, 0, ok)
        outcomes.append(ok)
        if ok:
            break
        missed.append(result.grasps[0])
    return outcomes


def first_tries(client: GraspClient, scenes: Sequence[Scene], report: bool = False) -> dict[str, object]:
    """The first grasp of one answer per scene; ``report``: its outcome posted too (the robot at work)."""
    hits = []
    for s in scenes:
        result = client.detect(s.rgb, s.depth, top_k=1)
        ok = _hit(result, s)
        if report:
            client.feedback(result.detection_id, 0, ok)
        hits += [s.name] if ok else []
    return {"n": len(scenes), "correct": len(hits), "missed": sorted({s.name for s in scenes} - set(hits))}


def _unseen(summary: Path, scenes: Sequence[Scene]) -> tuple[list[Scene], list[Scene], list[Scene]]:
    """(first scene of each unseen object, their other scenes, the scenes the base trained on)."""
    s = json.loads(summary.read_text())
    held = set(s.get("test_scenes") or s["val_scenes"])
    objects = cornell_objects()
    by_object: dict[str, list[Scene]] = defaultdict(list)
    for scene in scenes:
        if scene.name in held:
            by_object[objects[scene.name]].append(scene)
    firsts = [group[0] for group in by_object.values() if len(group) > 1]
    others = [x for group in by_object.values() if len(group) > 1 for x in group[1:]]
    trained = [x for x in scenes if x.name in set(s["train_scenes"])]
    return firsts, others, trained


def _replay(cornell: Path, trained: Sequence[Scene], folder: Path) -> Path:
    """The base's own training scenes as a replay folder of links (no unseen object leaks in)."""
    folder.mkdir()
    for scene in trained:
        for src in cornell.rglob(f"{scene.name}*"):
            (folder / src.name).symlink_to(src.resolve())
    return folder


def _finetune(data: Path, out: Path, replay: Path, extra: Sequence[str]) -> float:
    t0 = time.perf_counter()
    command = [sys.executable, "-m", "service.cli", "finetune", "--data", str(data), "--out", str(out)]
    subprocess.run([*command, "--replay", str(replay), *extra], check=True, stdout=sys.stderr)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=SHIPPED_ONNX, help="the served model (ONNX)")
    p.add_argument(
        "--summary", type=Path, default=SHIPPED_SUMMARY, help="its training summary: which objects are unseen"
    )
    p.add_argument("--cornell", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT, help="other unseen objects")
    p.add_argument("--tries", type=int, default=5, help="attempts per taught scene")
    p.add_argument("--finetune-args", default="", help="extra `grasp finetune` flags (default: none, its defaults)")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    firsts, others, trained = _unseen(args.summary, load_dataset(args.cornell, "cornell"))
    jacquard = load_dataset(args.jacquard, "jacquard")
    at_work = {"taught objects' other scenes": others, "other unseen objects (Jacquard)": jacquard}
    parts = {**at_work, "shared fit": trained}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / "repository").mkdir()
        env = {"GRASP_DATASET_DIR": str(root / "labels"), "GRASP_MODEL_REPOSITORY": str(root / "repository")}
        with (
            running_server(args.model, root / "server.log", **env) as server,
            GraspClient(server.url) as client,
            httpx.Client(base_url=server.url, timeout=600) as http,
        ):
            taught = {s.name: teach_by_outcomes(client, s, args.tries) for s in firsts}
            archive = http.get("/dataset/archive")
            with tarfile.open(fileobj=io.BytesIO(archive.content)) as tar:
                tar.extractall(root, filter="data")
            rows = http.get("/dataset/scenes").json()
            replay = _replay(args.cornell, trained, root / "replay")
            seconds = _finetune(root / "dataset", root / "run", replay, args.finetune_args.split())
            (root / "repository" / "taught.onnx").write_bytes((root / "run" / "model.onnx").read_bytes())
            before = {name: first_tries(client, scenes, report=True) for name, scenes in at_work.items()}
            before["shared fit"] = first_tries(client, trained)
            comparison = http.post("/v2/repository/models/taught/compare").json()
            load = http.post("/v2/repository/models/taught/load", json={"parameters": {"refuse_if_worse": True}})
            after = {name: first_tries(client, scenes) for name, scenes in parts.items()}
            served_after = http.get("/model").json()["version"]
    report = {
        "command": command_line("benchmarks.robot_loop", argv),
        "taught": taught,
        "dataset_after_teaching": rows,
        "finetune_seconds": round(seconds, 1),
        "compare": comparison,
        "load": {"status": load.status_code, **load.json()},
        "served_after": served_after,
        "first_try": {name: {"before": before[name], "after": after[name]} for name in parts},
    }
    for name in parts:
        b, a = before[name], after[name]
        print(f"{name:34s} {b['correct']:>3d}/{b['n']} -> {a['correct']}/{a['n']}")
    print(f"load with refuse_if_worse: {load.status_code} {load.json()}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
