"""The container's HEALTHCHECK: `python -m service.healthcheck` asks /healthz on the port the service binds.

It reads the same ``GRASP_HOST`` / ``GRASP_PORT`` the service does (a wildcard bind is asked on
loopback), so `docker run -e GRASP_PORT=18601` stays healthy. Exit 0 healthy, 1 not. Standard
library only: it runs every few seconds and must start fast.
"""

from __future__ import annotations

import os
import sys
import urllib.request

__all__ = ["main", "probe_url"]

_WILDCARDS = {"", "0.0.0.0", "::", "[::]"}


def probe_url(environ: dict[str, str] | os._Environ = os.environ) -> str:
    host = environ.get("GRASP_HOST", "127.0.0.1").strip()
    host = "127.0.0.1" if host in _WILDCARDS else (f"[{host}]" if ":" in host and not host.startswith("[") else host)
    return f"http://{host}:{environ.get('GRASP_PORT', '8000').strip()}/healthz"


def main() -> int:
    try:
        with urllib.request.urlopen(probe_url(), timeout=2) as r:
            return 0 if r.status == 200 else 1
    except OSError as exc:
        print(f"unhealthy: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
