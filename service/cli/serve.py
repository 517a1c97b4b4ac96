"""`grasp serve`: the HTTP service (settings from ``GRASP_*``; these flags override three of them)."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("serve", help="run the HTTP service")
    p.add_argument("--host", help="bind address (default: GRASP_HOST, else 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default: GRASP_PORT, else 8000)")
    p.add_argument("--model", type=Path, help="ONNX file (default: GRASP_MODEL_PATH, else the shipped model)")
    return p


def run(args: argparse.Namespace) -> int:
    from service.server import serve

    return serve(host=args.host, port=args.port, model=args.model)
