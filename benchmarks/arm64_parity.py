"""The arm64 image's answers against the x86_64 image's on the shared scenes: the same grasps?

    python -m benchmarks.arm64_parity --json benchmarks/results/arm64_parity.json

Both images run on this machine (the arm64 one under emulation: ``bash .ci/arm64.sh up`` first, and
both built first: ``make image-test`` and ``make image-test ARCH=arm64`` leave them as
``localhost/rescnn-grasp:smoke`` and ``:smoke-arm64``), each on its own loopback port. Every Cornell
and Jacquard scene (Jacquard with its perfect and its stereo depth) goes to both by ``POST /detect``
as :mod:`benchmarks.answers` sends it (the camera's files, intrinsics, ``top_k`` 5). Per frame: is the
top grasp the same (its centre, angle and opening within ``--centre-px``, ``--angle-rad``,
``--width-px``), how far apart the qualities are (top grasp and every rank), and are the answers
identical; the frames that differ at all are listed with their largest differences. The two images
differ in CPU and in the wheels their locks pin (serve-cpu.txt and serve-arm64.txt), and both are
written down. The emulated latency is written too, and is no speed figure: qemu-user runs arm64 code
many times slower than an arm64 CPU would.

To tell the wheels' versions from the CPU, ``--versions-only SITE`` answers the same scenes twice on
this machine, natively: with this environment's numpy, OpenCV and onnxruntime (serve-cpu.txt's), then
with the arm64 lock's, installed into SITE and put first on the path::

    pip install --no-deps --target /tmp/pins numpy==1.26.4 onnxruntime==1.23.2 opencv-python-headless==4.11.0.86
    python -m benchmarks.arm64_parity --versions-only /tmp/pins --json benchmarks/results/arm64_parity_versions.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

from benchmarks.answers import answers
from benchmarks.stats import command_line
from models.datasets import DEFAULT_CORNELL_ROOT, DEFAULT_JACQUARD_ROOT
from models.shipped import SHIPPED_ONNX
from service.launcher import free_port, running_server

__all__ = ["compare", "main"]

IMAGES = {"x86_64": "localhost/rescnn-grasp:smoke", "aarch64": "localhost/rescnn-grasp:smoke-arm64"}
PLATFORMS = {"x86_64": "linux/amd64", "aarch64": "linux/arm64"}
VERSIONS = (
    "import json, platform, numpy, cv2, onnxruntime as o; print(json.dumps({'machine': platform.machine(), "
    "'python': platform.python_version(), 'numpy': numpy.__version__, 'opencv': cv2.__version__, "
    "'onnxruntime': o.__version__}))"
)


@contextlib.contextmanager
def serving(engine: str, image: str, platform_: str, ready_s: float = 1800) -> Iterator[str]:
    """``image`` serving on a free loopback port (host networking) until the block ends."""
    port = free_port()
    name = f"grasp-parity-{time.monotonic_ns()}"
    env = ["-e", f"GRASP_PORT={port}", "-e", "GRASP_QUEUE_TIMEOUT_S=60", "-e", "GRASP_WARMUP_RUNS=1"]
    cmd = [engine, "run", "-d", "--rm", "--name", name, "--platform", platform_, "--network", "host", *env, image]
    subprocess.run(cmd, check=True, capture_output=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + ready_s
        while True:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(url + "/readyz", timeout=5).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{image} was not ready within {ready_s:g} s")
            time.sleep(1)
        yield url
    finally:
        subprocess.run([engine, "rm", "--force", name], capture_output=True)


def _angle(a: float, b: float) -> float:
    """How far apart two grasp angles are: a grasp is the same turned by pi."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def _frame(x86: dict, arm: dict, centre_px: float, angle_rad: float, width_px: float) -> dict:
    a, b = x86["grasps"], arm["grasps"]
    out: dict = {"grasps": [len(a), len(b)], "view_same": x86["view"] == arm["view"]}
    if not a or not b:
        out |= {"top_same": not a and not b, "identical": a == b}
        return out
    ranks = list(zip(a, b, strict=False))
    centre = [math.dist(p["center"], q["center"]) for p, q in ranks]
    angle = [_angle(p["angle"], q["angle"]) for p, q in ranks]
    width = [abs(p["width"] - q["width"]) for p, q in ranks]
    quality = [abs(p["quality"] - q["quality"]) for p, q in ranks]
    out |= {
        "top_same": centre[0] <= centre_px and angle[0] <= angle_rad and width[0] <= width_px,
        "top_quality": [a[0]["quality"], b[0]["quality"]],
        "top_dquality": quality[0],
        "max_dquality": max(quality),
        "max_dcentre_px": max(centre),
        "max_dangle_rad": max(angle),
        "max_dwidth_px": max(width),
        "identical": a == b and out["view_same"],
    }
    return out


def compare(x86: dict[str, dict], arm: dict[str, dict], centre_px: float, angle_rad: float, width_px: float) -> dict:
    """Per-frame differences and their summary; ``x86`` and ``arm`` are :func:`benchmarks.answers.answers`."""
    frames = {name: _frame(x86[name], arm[name], centre_px, angle_rad, width_px) for name in sorted(x86)}
    scored = [f for f in frames.values() if "top_dquality" in f]

    def most(key: str) -> float:
        return max((f[key] for f in scored), default=0.0)

    return {
        "frames": len(frames),
        "top_same": sum(f["top_same"] for f in frames.values()),
        "identical": sum(f["identical"] for f in frames.values()),
        "view_same": sum(f["view_same"] for f in frames.values()),
        "same_count": sum(f["grasps"][0] == f["grasps"][1] for f in frames.values()),
        "max_top_dquality": most("top_dquality"),
        "max_dquality": most("max_dquality"),
        "max_dcentre_px": most("max_dcentre_px"),
        "max_dangle_rad": most("max_dangle_rad"),
        "max_dwidth_px": most("max_dwidth_px"),
        "top_differs": sorted(n for n, f in frames.items() if not f["top_same"]),
        "differ": {n: f for n, f in frames.items() if not f["identical"]},
    }


def _versions(engine: str, image: str, platform_: str) -> dict:
    r = subprocess.run(
        [engine, "run", "--rm", "--platform", platform_, image, "python", "-c", VERSIONS],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(r.stdout)


def _native(site: str | None, cornell: Path, jacquard: Path) -> tuple[dict, dict]:
    """This machine's answers, with ``site``'s packages first on the path (the server inherits it)."""
    env = {"PYTHONPATH": os.pathsep.join(p for p in (site, os.environ.get("PYTHONPATH")) if p)} if site else {}
    run = subprocess.run([sys.executable, "-c", VERSIONS], env={**os.environ, **env}, capture_output=True, text=True)
    versions = json.loads(run.stdout)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        with tempfile.TemporaryDirectory() as tmp, running_server(SHIPPED_ONNX, Path(tmp) / "server.log") as server:
            return answers(server.url, cornell, jacquard, 0, v2=False), versions
    finally:
        for k, v in saved.items():
            os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def _cpu() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--engine", default="podman")
    p.add_argument("--x86-image", default=IMAGES["x86_64"])
    p.add_argument("--arm64-image", default=IMAGES["aarch64"])
    p.add_argument("--cornell", type=Path, default=DEFAULT_CORNELL_ROOT)
    p.add_argument("--jacquard", type=Path, default=DEFAULT_JACQUARD_ROOT)
    p.add_argument("--centre-px", type=float, default=1.0, help="the top grasp is the same within this (pixels)")
    p.add_argument("--angle-rad", type=float, default=0.02)
    p.add_argument("--width-px", type=float, default=1.0)
    p.add_argument("--quality", type=float, default=0.01, help="the stated tolerance on any grasp's quality")
    p.add_argument("--versions-only", metavar="SITE", help="no images: native answers, this env's wheels vs SITE's")
    p.add_argument("--json", type=Path, required=True)
    args = p.parse_args(argv)
    if args.versions_only:
        (base, old), (pinned, new) = (
            _native(None, args.cornell, args.jacquard),
            _native(args.versions_only, args.cornell, args.jacquard),
        )
        result = compare(base, pinned, args.centre_px, args.angle_rad, args.width_px)
        report = {
            "question": "do the wheels' versions alone (same x86_64 CPU) make the arm64 image's differences?",
            "versions": {"this_env": old, "site": new},
            **result,
            "host": {"cpu": _cpu()},
        }
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")
        print(
            f"versions only: top grasp the same on {result['top_same']}/{result['frames']}, differs on "
            f"{result['top_differs']}, largest quality difference {result['max_dquality']:.2g}: {args.json}"
        )
        return 0

    runs, timings, versions = {}, {}, {}
    for machine, image in (("x86_64", args.x86_image), ("aarch64", args.arm64_image)):
        versions[machine] = _versions(args.engine, image, PLATFORMS[machine])
        timings[machine] = {}
        start = time.monotonic()
        with serving(args.engine, image, PLATFORMS[machine]) as url:
            runs[machine] = answers(
                url, args.cornell, args.jacquard, 0, v2=False, timeout_s=600, timings=timings[machine]
            )
        print(f"{machine}: {len(runs[machine])} frames answered in {time.monotonic() - start:.0f} s")
    result = compare(runs["x86_64"], runs["aarch64"], args.centre_px, args.angle_rad, args.width_px)
    ok = result["top_same"] == result["frames"] and result["max_dquality"] <= args.quality
    report = {
        "question": "does the arm64 image (run here under emulation) answer what the x86_64 image answers?",
        "verdict": "same" if ok else "differs",
        "tolerance": {
            "top_grasp": {"centre_px": args.centre_px, "angle_rad": args.angle_rad, "width_px": args.width_px},
            "quality": args.quality,
        },
        **{k: v for k, v in result.items() if k != "differ"},
        "images": {
            m: {"image": i, **versions[m]} for m, i in (("x86_64", args.x86_image), ("aarch64", args.arm64_image))
        },
        "host": {"cpu": _cpu(), "cores": len(Path("/proc/cpuinfo").read_text().split("processor\t")) - 1},
        "latency_ms_p50": {m: statistics.median(t.values()) for m, t in timings.items()},
        "latency_note": "aarch64 ran under qemu-user emulation on the x86_64 host: not a speed figure",
        "commands": command_line("benchmarks.arm64_parity", argv),
        "differ": result["differ"],
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1) + "\n")
    print(
        f"{report['verdict']}: top grasp the same on {result['top_same']}/{result['frames']} frames, "
        f"identical answers on {result['identical']}, largest quality difference {result['max_dquality']:.2g} "
        f"(tolerance {args.quality:g}), centre {result['max_dcentre_px']:.2g} px, angle "
        f"{result['max_dangle_rad']:.2g} rad, opening {result['max_dwidth_px']:.2g} px: {args.json}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
