"""What the robot reports back: did the grasp it was given work? Answers kept for that, in bounded memory.

Every answer gets a ``detection_id``; the robot posts the outcome of the grasp it tried
(``POST /feedback``). A robot attempts grasps all day, and each attempt is a label nobody has to
draw: a success marks a good grasp, a miss a bad one. So the answers are remembered for a while (the
newest ``capacity``, for ``ttl_s`` seconds), with their frames where a dataset will keep them (the
newest ``frames`` only: a 640 x 480 frame is ~2 MB), and each outcome is counted once per grasp.

Called from the event loop and from worker threads, so every read and write takes the lock.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass, field

import numpy as np

from models.geometry import Grasp
from service.errors import InputError

__all__ = ["Attempt", "FeedbackStore", "Outcome"]

RECENT_OUTCOMES = 50  # the newest outcomes the operator's page lists


@dataclass
class Attempt:
    """One answer waiting for outcomes: what was answered, by which model, and (maybe) its frame."""

    detection_id: str
    time: float
    model: tuple[str, str]  # name, version of the model that answered
    grasps: list[Grasp]
    frame: tuple[np.ndarray, np.ndarray] | None  # RGB uint8, depth metres (NaN = none); None: not kept
    outcomes: dict[int, bool] = field(default_factory=dict)  # grasp index -> worked
    scene: str | None = None  # the dataset scene its outcomes became

    def labelled(self) -> tuple[list[Grasp], list[Grasp]]:
        """The grasps that worked and the ones that missed, in answer order."""
        worked = [self.grasps[i] for i, ok in sorted(self.outcomes.items()) if ok]
        missed = [self.grasps[i] for i, ok in sorted(self.outcomes.items()) if not ok]
        return worked, missed


@dataclass(frozen=True)
class Outcome:
    detection_id: str
    grasp: int
    success: bool
    time: float
    model: tuple[str, str]


class FeedbackStore:
    """The newest ``capacity`` answers for ``ttl_s`` seconds; frames for the newest ``frames`` of them."""

    def __init__(self, capacity: int, ttl_s: float, frames: int) -> None:
        self.capacity, self.ttl_s, self.frames = capacity, ttl_s, frames
        self._attempts: OrderedDict[str, Attempt] = OrderedDict()
        self._counts: dict[tuple[str, str], dict[bool, int]] = {}
        self._recent: deque[Outcome] = deque(maxlen=RECENT_OUTCOMES)
        self._framed: deque[Attempt] = deque()  # the answers holding a frame, oldest first
        self._lock = threading.Lock()

    def remember(self, grasps: list[Grasp], model: tuple[str, str], frame: tuple[np.ndarray, np.ndarray] | None) -> str:
        """Keep one answer; its new ``detection_id`` (unguessable, so one robot cannot report on another's)."""
        detection_id = secrets.token_hex(8)
        attempt = Attempt(detection_id, time.time(), model, list(grasps), frame)
        with self._lock:
            self._attempts[detection_id] = attempt
            while len(self._attempts) > self.capacity:
                self._attempts.popitem(last=False)[1].frame = None
            if frame is not None:
                self._framed.append(attempt)
            while len(self._framed) > self.frames or (self._framed and self._framed[0].frame is None):
                self._framed.popleft().frame = None  # past the newest `frames`, or already dropped with its answer
        return detection_id

    def _attempt(self, detection_id: str) -> Attempt:
        attempt = self._attempts.get(detection_id)
        if attempt is None or time.time() - attempt.time > self.ttl_s:
            raise InputError(
                404,
                "detection_id",
                f"unknown or expired detection_id {detection_id[:40]!r}: answers are kept for feedback for "
                f"{self.ttl_s:g} s, the newest {self.capacity}",
            )
        return attempt

    def record(self, detection_id: str, grasp: int, success: bool) -> tuple[Attempt, bool]:
        """Record one outcome; whether it was new (the same outcome twice counts once). A grasp reported
        both ways is a 409: it either worked or it did not."""
        with self._lock:
            attempt = self._attempt(detection_id)
            if not 0 <= grasp < len(attempt.grasps):
                raise InputError(
                    422, "grasp", f"grasp {grasp} is not in the answer: it had {len(attempt.grasps)} grasps"
                )
            before = attempt.outcomes.get(grasp)
            if before is not None and before != success:
                said = "worked" if before else "missed"
                raise InputError(409, "success", f"grasp {grasp} of {detection_id} was already reported as {said}")
            if before is not None:
                return attempt, False
            attempt.outcomes[grasp] = success
            tally = self._counts.setdefault(attempt.model, {True: 0, False: 0})
            tally[success] += 1
            self._recent.append(Outcome(detection_id, grasp, success, time.time(), attempt.model))
            return attempt, True

    def set_scene(self, attempt: Attempt, scene: str) -> None:
        with self._lock:
            attempt.scene = scene

    def counts(self) -> dict[tuple[str, str], dict[bool, int]]:
        """Outcomes per model (name, version) that gave the answer: {True: worked, False: missed}."""
        with self._lock:
            return {model: dict(tally) for model, tally in self._counts.items()}

    def recent(self) -> list[Outcome]:
        """Newest first."""
        with self._lock:
            return list(reversed(self._recent))
