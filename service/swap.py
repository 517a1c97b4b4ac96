"""Swapping the served model without a restart.

The new file is loaded and warmed beside the old one (in a worker thread: the event loop keeps
answering), then put in place with one assignment. A request takes its engine when it starts, so
the requests in flight finish on the old model and every later one is answered by the new; none
fails. A file that does not load, or that the served view cannot use, leaves the old one serving,
and the error says why. One swap at a time.

Two ways in: ``POST /v2/repository/models/{name}/load`` (the Open Inference Protocol's model
repository extension) loads ``GRASP_MODEL_REPOSITORY/{name}.onnx``; ``SIGHUP`` re-reads
``GRASP_MODEL_PATH`` (a file replaced in place, e.g. by a deployment tool).
"""

from __future__ import annotations

import asyncio
import logging
import re
from collections.abc import Callable
from pathlib import Path

from service.engine import OnnxEngine
from service.errors import InputError, ModelLoadError
from service.state import ServiceState
from service.warmup import served_view, warm

__all__ = ["MODEL_NAME", "ModelSwapper", "repository_dir", "repository_file"]

log = logging.getLogger(__name__)

MODEL_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


def repository_dir(state: ServiceState) -> Path:
    """``GRASP_MODEL_REPOSITORY``, or a 404 saying how to set it."""
    repo = state.settings.model_repository
    if repo is None:
        raise InputError(404, "model", "no model repository: set GRASP_MODEL_REPOSITORY to load models by name")
    return Path(repo)


def repository_file(state: ServiceState, name: str) -> Path:
    """``GRASP_MODEL_REPOSITORY/{name}.onnx``; a name that is not a plain file name is refused."""
    repo = repository_dir(state)
    if not MODEL_NAME.match(name) or name.endswith(".onnx"):
        raise InputError(400, "model", f"model name {name[:40]!r} must be a file name without .onnx")
    path = repo / f"{name}.onnx"
    if not path.is_file():
        raise InputError(404, "model", f"no {path.name} in the model repository")
    return path


class ModelSwapper:
    def __init__(self, state: ServiceState) -> None:
        self.state = state
        self._lock = asyncio.Lock()

    def _load(self, path: Path) -> OnnxEngine:
        s = self.state.settings
        engine = OnnxEngine.from_path(path, config=s.provider_config(), threads=s.threads)
        try:
            served_view(s, engine.any_size)
        except ValueError as exc:
            raise ModelLoadError(f"model file {path.name}: {exc}") from exc
        try:
            warm(engine, s)
        except InputError as exc:
            raise ModelLoadError(f"warming {path.name} on a GRASP_WARMUP_FRAME frame: {exc}") from exc
        return engine

    async def load(self, path: Path, check: Callable[[OnnxEngine], None] | None = None) -> OnnxEngine:
        """Load, warm and swap in ``path``; raises :class:`ModelLoadError` (the old model still serving).

        ``check``: run on the loaded candidate before the swap (in a worker thread); what it raises
        refuses the swap.
        """
        async with self._lock:
            engine = await asyncio.to_thread(self._load, path)
            if check is not None:
                await asyncio.to_thread(check, engine)
            old, self.state.engine = self.state.engine, engine
            m = self.state.metrics
            if old is not None:
                m.model.labels(old.info.name, old.info.version, old.sha256[:12], old.provider).set(0)
            m.model.labels(engine.info.name, engine.info.version, engine.sha256[:12], engine.provider).set(1)
            log.info(
                "swapped in %s (%s %s, sha256 %s) for %s",
                path.name,
                engine.info.name,
                engine.info.version,
                engine.sha256[:12],
                "nothing" if old is None else f"{old.info.version} ({old.sha256[:12]})",
            )
            return engine

    async def reload_configured(self) -> None:
        """SIGHUP: ``GRASP_MODEL_PATH`` again; a failure is logged and the old model keeps serving."""
        path = self.state.settings.model_path
        try:
            await self.load(path)
        except ModelLoadError as exc:
            log.error("SIGHUP: %s; still serving the old model", exc)
