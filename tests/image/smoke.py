"""Build the `cpu` image and check it for real, with podman or docker.

    python -m tests.image.smoke [--engine podman|docker] [--base IMAGE] [--no-build]   # or: make image-test

Each check prints one line; the first failure stops with exit code 1. What is checked: the build
(offline, ``--network=none``, when ./wheelhouse holds wheels), a start on a non-default port,
``/readyz``, ``/detect`` on a generated frame (a box on a tilted table), the HEALTHCHECK on that port, the
non-root user, nothing left over from the host in the image, that ``stop`` (SIGTERM) lets the
requests in flight finish and the container exit 0, and that ``grasp ros2`` in the image answers a
frame published over DDS from the host.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from service.launcher import free_port
from tests.conftest import REPO
from tests.frames import Thing, frame_files, tabletop
from tests.service.test_shutdown import wait_all_arrived

__all__ = ["SmokeFailure", "find_engine", "run"]

IMAGE = "localhost/rescnn-grasp:smoke"
STAND_IN = "localhost/python:3.11-slim-bookworm"  # ../shared/tools/container-base.sh makes it
IN_FLIGHT = 12


class SmokeFailure(AssertionError):
    pass


def find_engine(preferred: str | None = None) -> str | None:
    for name in [preferred] if preferred else ["podman", "docker"]:
        if path := shutil.which(name):
            return path
    return None


@dataclass
class Smoke:
    engine: str
    base: str
    log: list[str] = field(default_factory=list)

    @property
    def podman(self) -> bool:
        return Path(self.engine).name == "podman"

    def cmd(self, *args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        r = subprocess.run([self.engine, *args], capture_output=True, text=True, timeout=timeout)
        if check and r.returncode != 0:
            shown = f"{Path(self.engine).name} {' '.join(args[:3])} ..."
            raise SmokeFailure(f"{shown} exit {r.returncode}:\n{r.stderr[-3000:]}")
        return r

    def ok(self, what: str) -> None:
        line = f"ok  {what}"
        self.log.append(line)
        print(line, flush=True)

    def check(self, cond: bool, what: str, detail: object = "") -> None:
        if not cond:
            raise SmokeFailure(f"FAIL {what}: {detail}")
        self.ok(what)

    def build(self) -> None:
        offline = any((REPO / "wheelhouse").glob("*.whl"))
        args = ["build", "--target", "cpu", "--build-arg", f"PYTHON_IMAGE={self.base}", "-t", IMAGE]
        args += ["--format", "docker"] if self.podman else []  # OCI images drop HEALTHCHECK
        args += ["--network=none"] if offline else []
        start = time.monotonic()
        self.cmd(*args, str(REPO), timeout=1800)
        how = "from ./wheelhouse with --network=none" if offline else "from the package index"
        self.ok(f"built the cpu image {how} on {self.base} in {time.monotonic() - start:.0f} s")

    def inspect(self, target: str, fmt: str) -> str:
        return self.cmd("inspect", "--format", fmt, target).stdout.strip()


def _frame_files() -> dict[str, tuple[str, bytes, str]]:
    """A box on a tilted table, made here: the image's checks need *a* frame, not the dataset."""
    return frame_files(tabletop([Thing((330, 260), (70, 36))]))


def _wait_ready(url: str, timeout_s: float = 180) -> float:
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        try:
            if httpx.get(url + "/readyz", timeout=2).status_code == 200:
                return time.monotonic() - start
        except httpx.TransportError:
            pass
        time.sleep(0.5)
    raise SmokeFailure(f"/readyz not 200 within {timeout_s:g} s")


def _wait_all_arrived(url: str, n: int, timeout_s: float = 30) -> None:
    """Until the service holds or has answered ``n`` more /detect requests (+ the earlier /detect check)."""
    try:
        wait_all_arrived(url, n + 1, timeout_s)
    except AssertionError as exc:
        raise SmokeFailure(str(exc)) from exc


def _checks(s: Smoke, name: str, port: int) -> None:
    url = f"http://127.0.0.1:{port}"
    files = _frame_files()
    s.ok(f"/readyz 200 on the non-default port {port} after {_wait_ready(url):.1f} s")

    r = httpx.post(url + "/detect", files=files, data={"top_k": "3"}, timeout=60)
    body = r.json() if r.status_code == 200 else r.text
    s.check(
        r.status_code == 200 and len(body["grasps"]) >= 1, "/detect on a generated tabletop frame answers grasps", body
    )
    s.ok(
        f"    best quality {body['grasps'][0]['quality']:.2f}, {body['model']['provider']}, "
        f"total {body['timing_ms']['total']:.0f} ms"
    )

    image = json.loads(s.cmd("image", "inspect", IMAGE).stdout)[0]
    health = image.get("Healthcheck") or image.get("Config", {}).get("Healthcheck")  # podman / docker
    probe = " ".join((health or {}).get("Test", []))
    s.check("service.healthcheck" in probe, "image has the HEALTHCHECK (python -m service.healthcheck)", health)
    if s.podman:
        hc = s.cmd("healthcheck", "run", name, check=False)
        s.check(hc.returncode == 0, f"podman healthcheck run: healthy with GRASP_PORT={port}", hc.stdout + hc.stderr)
    deadline = time.monotonic() + 60
    while (status := s.inspect(name, "{{.State.Health.Status}}")) != "healthy" and time.monotonic() < deadline:
        time.sleep(1)
    s.check(status == "healthy", "inspect: State.Health.Status healthy", status)

    uid = s.cmd("exec", name, "id", "-u").stdout.strip()
    s.check(uid == "10001" and s.inspect(IMAGE, "{{.Config.User}}") == "10001", "runs as uid 10001, not root", uid)
    find = (
        "find / -xdev -name '*.pt'; find /opt/venv /home \\( -name '*.egg-info' -o -name build -o -name pip \\) -print"
    )
    leftovers = s.cmd("exec", name, "sh", "-c", f"{find}; ls -d /app 2>/dev/null", check=False).stdout.split()
    s.check(not leftovers, "no .pt checkpoint, egg-info, pip or copied source tree in the image", leftovers)

    results: list[int | str] = []
    answered: list[float] = []

    def detect() -> None:
        try:
            results.append(httpx.post(url + "/detect", files=files, timeout=120).status_code)
            answered.append(time.monotonic())
        except httpx.HTTPError as exc:
            results.append(f"{type(exc).__name__}: {exc}")

    threads = [threading.Thread(target=detect) for _ in range(IN_FLIGHT)]
    for t in threads:
        t.start()
    _wait_all_arrived(url, IN_FLIGHT)  # one arriving after `stop` would rightly get 503
    start = time.monotonic()
    s.cmd("stop", "--time", "30", name, timeout=60)  # SIGTERM, SIGKILL only after 30 s
    stopped = time.monotonic() - start
    for t in threads:
        t.join(60)
    late = sum(done > start for done in answered)
    s.check(results == [200] * IN_FLIGHT, f"stop with {IN_FLIGHT} /detect sent: every one answered 200", results)
    s.check(late > 0, f"    {late} of them were still in flight when stop was sent", late)
    code = s.inspect(name, "{{.State.ExitCode}}")
    s.check(code == "0" and stopped < 30, f"container exited 0, {stopped:.1f} s after stop", code)
    logs = s.cmd("logs", name).stderr + s.cmd("logs", name).stdout
    drained = "shutting down: draining" in logs and "Cancel" not in logs
    s.check(drained, "logs show the drain, nothing cut off", logs[-800:])


def _ros2_check(s: Smoke) -> None:
    """`grasp ros2` in the image answers a frame this process publishes over DDS (host networking)."""
    import numpy as np

    from tests.ros2.camera import Camera

    domain, port = random.randint(100, 200), free_port()
    name = f"grasp-smoke-ros2-{time.monotonic_ns()}"
    env = ["-e", f"ROS_DOMAIN_ID={domain}", "-e", f"GRASP_PORT={port}"]
    s.cmd("run", "-d", "--name", name, "--network", "host", *env, IMAGE, "grasp", "ros2")
    try:
        _wait_ready(f"http://127.0.0.1:{port}")
        scene = tabletop([Thing((330, 260), (70, 36))])
        camera = Camera(domain)
        camera.send(1, scene.rgb, np.round(scene.depth * 1000).astype(np.uint16))
        detections, poses = camera.answer(1)
        s.check(
            len(detections.detections) >= 1 and len(poses.poses) == len(detections.detections),
            f"grasp ros2 in the image: a frame published on domain {domain} is answered on /grasp_detections",
            detections,
        )
    except AssertionError as exc:
        print(s.cmd("logs", name, check=False).stderr[-3000:], file=sys.stderr)
        raise SmokeFailure(f"grasp ros2 in the image: {exc}") from exc
    finally:
        s.cmd("rm", "--force", name, check=False)


def run(engine: str, base: str, build: bool = True) -> list[str]:
    s = Smoke(engine, base)
    if build:
        s.build()
    size = int(s.cmd("image", "inspect", "--format", "{{.Size}}", IMAGE).stdout.strip())
    s.ok(f"image size {size / 1e6:.0f} MB")
    name = f"grasp-smoke-{time.monotonic_ns()}"
    port = free_port()
    env = {"GRASP_PORT": str(port), "GRASP_MAX_QUEUE": "32", "GRASP_QUEUE_TIMEOUT_S": "60"}  # all may queue
    env_args = [arg for k, v in env.items() for arg in ("-e", f"{k}={v}")]
    # Host networking: no port mapping to set up, and the service's own port is the one checked.
    s.cmd("run", "-d", "--name", name, "--network", "host", "--health-interval", "2s", *env_args, IMAGE)
    try:
        _checks(s, name, port)
    except SmokeFailure:
        print(s.cmd("logs", name, check=False).stderr[-3000:], file=sys.stderr)
        raise
    finally:
        s.cmd("rm", "--force", name, check=False)
    _ros2_check(s)
    return s.log


def default_base(engine: str) -> str:
    exists = subprocess.run([engine, "image", "inspect", STAND_IN], capture_output=True).returncode == 0
    return STAND_IN if exists else "python:3.11-slim-bookworm"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", choices=["podman", "docker"])
    parser.add_argument("--base", help=f"PYTHON_IMAGE (default: {STAND_IN} if present, else python:3.11-slim-bookworm)")
    parser.add_argument("--no-build", action="store_true", help=f"check the {IMAGE} already built")
    args = parser.parse_args()
    engine = find_engine(args.engine)
    if engine is None:
        print("no container engine (docker or podman) on PATH", file=sys.stderr)
        return 2
    try:
        run(engine, args.base or default_base(engine), build=not args.no_build)
    except SmokeFailure as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
