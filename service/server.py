"""`grasp serve`: check the model before binding the port, then run uvicorn."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import uvicorn
from pydantic import ValidationError

from service.app import create_app
from service.engine import ModelLoadError, OnnxEngine
from service.settings import Settings

__all__ = ["serve"]

log = logging.getLogger(__name__)


def serve(host: str | None = None, port: int | None = None, model: Path | None = None) -> int:
    """Exit 2 with one clear line if settings or the model are bad; never bind a port for a dead model."""
    overrides = {k: v for k, v in {"host": host, "port": port, "model_path": model}.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        print(f"grasp serve: invalid settings: {exc}", file=sys.stderr)
        return 2
    try:
        engine = OnnxEngine.from_path(settings.model_path, config=settings.provider_config(), threads=settings.threads)
    except (ModelLoadError, RuntimeError) as exc:
        print(f"grasp serve: cannot load the model: {exc}", file=sys.stderr)
        return 2
    for msg in engine.skipped_providers:
        print(f"grasp serve: warning: {msg}", file=sys.stderr)
    print(
        f"grasp serve: {engine.info.name} {engine.info.version} on {engine.provider}, "
        f"http://{settings.host}:{settings.port}",
        file=sys.stderr,
    )
    uvicorn.run(
        create_app(settings, engine),
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        server_header=False,
        timeout_graceful_shutdown=5,
        limit_concurrency=256,
    )
    return 0
