"""Every error the service answers with, in one room that every other imports downward.

Each carries what the answer needs (status, the field that is wrong, when to retry); the app's
handlers (:mod:`service.app`) turn them into responses at the edge, and the DDS bridge counts them.
"""

from __future__ import annotations

__all__ = ["Busy", "InputError", "ModelLoadError"]


class InputError(Exception):
    """Something the client sent is wrong (or names what is not there); ``status`` is the HTTP code that says so."""

    def __init__(self, status: int, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.status = status
        self.field = field
        self.message = message


class Busy(Exception):
    """The service is full or not ready; the client should retry after ``retry_after`` seconds (503)."""

    def __init__(self, reason: str, retry_after: int = 1) -> None:
        super().__init__(reason)
        self.retry_after = retry_after


class ModelLoadError(RuntimeError):
    """The model file is missing, unreadable or not one of ours; the message says which."""
