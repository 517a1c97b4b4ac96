"""A candidate model against the served one, on labelled frames the candidate never trained on.

A swap must not make the robot worse, and the frames to judge that on are the robot's own: its
dataset (drawn labels and outcomes). Each frame is judged on the answer's first grasp, viewed as
served: right when it matches a positive rectangle (the rectangle metric); on a frame labelled only
by misses (an outcomes scene without a success), right when it is none of the misses again. Frames
the candidate trained on (:attr:`models.modelinfo.ModelInfo.trained_on`) are left out: a fine-tune
always fits its own frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from models.datasets import Scene
from models.geometry import DecodeParams, Grasp, grasp_matches
from models.modelinfo import scene_digest
from models.pipeline import Predictor, detect_batch
from models.views import View

__all__ = ["Comparison", "Score", "compare", "judge"]


def judge(grasp: Grasp, scene: Scene) -> bool:
    """The first grasp of an answer on a labelled frame: a positive's match, or (misses only) no miss again."""
    if scene.grasps:
        return grasp_matches(grasp, scene.grasps)
    return not grasp_matches(grasp, scene.negatives)


@dataclass(frozen=True)
class Score:
    name: str
    version: str
    correct: int
    frames: int
    wrong: tuple[str, ...]  # the frames it got wrong


@dataclass(frozen=True)
class Comparison:
    served: Score
    candidate: Score
    skipped: tuple[str, ...]  # frames the candidate trained on

    @property
    def worse(self) -> bool:
        return self.candidate.correct < self.served.correct

    def to_dict(self) -> dict[str, object]:
        return {
            "served": vars(self.served),
            "candidate": vars(self.candidate),
            "skipped_trained_on": list(self.skipped),
            "worse": self.worse,
        }


def _score(model: Predictor, scenes: Sequence[Scene], view: View) -> Score:
    answers = detect_batch(model, [(s.rgb, s.depth) for s in scenes], DecodeParams(top_k=1), view)
    wrong = tuple(s.name for s, (ranked, *_) in zip(scenes, answers, strict=True) if not _right(ranked.grasps, s))
    return Score(model.info.name, model.info.version, len(scenes) - len(wrong), len(scenes), wrong)


def _right(grasps: list[Grasp], scene: Scene) -> bool:
    return bool(grasps) and judge(grasps[0], scene)


def compare(served: Predictor, candidate: Predictor, scenes: Sequence[Scene], views: tuple[View, View]) -> Comparison:
    """Both models on ``scenes`` less those the candidate trained on; ``views``: each one's served view."""
    seen = set(candidate.info.trained_on)
    fresh = [s for s in scenes if scene_digest(s.rgb) not in seen]
    skipped = tuple(s.name for s in scenes if scene_digest(s.rgb) in seen)
    if not fresh:
        raise ValueError(f"no labelled frame the candidate did not train on (it trained on all {len(scenes)})")
    return Comparison(_score(served, fresh, views[0]), _score(candidate, fresh, views[1]), skipped)
