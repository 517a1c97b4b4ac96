"""`grasp serve`: check the model before binding the port, then run uvicorn until a graceful stop."""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import uvicorn
from pydantic import ValidationError

from service.app import create_app
from service.engine import OnnxEngine
from service.errors import ModelLoadError
from service.settings import Settings
from service.shutdown import GracefulServer

__all__ = ["serve"]

log = logging.getLogger(__name__)


def serve(
    host: str | None = None, port: int | None = None, model: Path | None = None, attachments: Sequence = ()
) -> int:
    """Exit 2 with one clear line if settings or the model are bad; never bind a port for a dead model.

    ``attachments`` run with the service (``grasp ros2`` passes its DDS bridge).
    """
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
    app = create_app(settings, engine, attachments)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=settings.log_level,
        server_header=False,
        timeout_graceful_shutdown=settings.shutdown_timeout_s,  # GracefulServer lowers it to what is left
        limit_concurrency=256,
    )
    server = GracefulServer(config, app.state.service)
    server.run()
    return 0 if server.started else 3  # 3: uvicorn's own code for a failed start (port taken)
