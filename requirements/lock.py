"""Write the serving lock files: exact pins of pyproject's serving set and everything it pulls in.

    python requirements/lock.py cpu      # -> requirements/serve-cpu.txt  (linux x86_64, CPython 3.11)
    python requirements/lock.py jetson   # -> requirements/serve-jetson.txt (linux aarch64, CPython 3.10)

`make lock` runs both; either also writes requirements/build.txt, the pinned build backend
(pyproject's ``build-system.requires``) that the image builds the project's own wheel with.

pip resolves the set for the image's platform (`pip install --dry-run
--report`, binary wheels only, nothing installed here), so the lock holds what the image gets,
whatever this machine is. The Jetson lock swaps onnxruntime for NVIDIA's onnxruntime-gpu build
(from the Jetson AI Lab index, which carries no other packages): its dependencies are resolved
from PyPI's onnxruntime of the same version, which declares the same ones.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

TARGETS = {
    "cpu": {
        "arch": "x86_64",
        "python": "3.11",
        "replace": {},
        "extra": [],
        "extras": ["ros2"],  # `grasp ros2`: cyclonedds's x86_64 wheel bundles its C library
        "from_source": [],
    },
    "jetson": {
        # JetPack 6 (L4T r36) is Ubuntu 22.04: CPython 3.10, glibc 2.35. NVIDIA's onnxruntime-gpu 1.20
        # for it is built against numpy 1.x.
        "arch": "aarch64",
        "python": "3.10",
        "replace": {"onnxruntime": ("onnxruntime==1.20.0", "onnxruntime-gpu==1.20.0")},
        "extra": ["numpy<2"],
        "extras": ["ros2"],
        # No aarch64 wheel of cyclonedds exists: the image builds the C library and the binding from
        # source (Dockerfile, `cyclone-build`); the lock pins what the binding needs from PyPI.
        "from_source": ["cyclonedds"],
    },
}


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def serving_requirements(extras: list[str] = ()) -> list[str]:
    """The serving set plus the optional ``extras`` the image carries."""
    project = _pyproject()["project"]
    return [*project["dependencies"], *(r for e in extras for r in project["optional-dependencies"][e])]


def _source_dependencies(names: list[str]) -> list[str]:
    """What packages built from source in the image need from PyPI, read from this machine's install."""
    from importlib.metadata import requires

    return [r for name in names for r in requires(name) or [] if "extra ==" not in r]


def _name(requirement: str) -> str:
    return requirement.split(";")[0].split("[")[0].split("<")[0].split(">")[0].split("=")[0].split("!")[0].strip()


def resolve(target: str, reqs: list[str] | None = None) -> list[tuple[str, str]]:
    spec = TARGETS[target]
    if reqs is None:
        skip = {*spec["replace"], *spec["from_source"]}
        reqs = [r for r in serving_requirements(spec["extras"]) if _name(r).lower() not in skip]
        reqs += [pinned for pinned, _ in spec["replace"].values()] + spec["extra"]
        reqs += _source_dependencies(spec["from_source"])
    arch, py = spec["arch"], spec["python"]
    platforms = [f"manylinux_2_{v}_{arch}" for v in (28, 27, 17)] + [f"manylinux2014_{arch}"]
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        cmd = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet"]
        cmd += ["--report", str(report), "--only-binary=:all:", "--python-version", py]
        cmd += ["--implementation", "cp", "--abi", f"cp{py.replace('.', '')}"]
        cmd += [arg for p in platforms for arg in ("--platform", p)]
        subprocess.run([*cmd, *reqs], check=True)
        installs = json.loads(report.read_text())["install"]
    renames = {_name(pinned).lower(): _name(real) for pinned, real in spec["replace"].values()}
    meta = [i["metadata"] for i in installs]
    pins = [(renames.get(m["name"].lower(), m["name"]), m["version"]) for m in meta]
    return sorted(pins, key=lambda p: p[0].lower())


def _write(out: Path, header: str, pins: list[tuple[str, str]]) -> Path:
    lines = [header, "# Written by `make lock` (python requirements/lock.py) from pyproject.toml; do not edit."]
    out.write_text("\n".join([*lines, *(f"{name}=={version}" for name, version in pins)]) + "\n")
    return out


def write(target: str) -> Path:
    spec = TARGETS[target]
    header = f"# The serving set for the `{target}` image, exact pins: linux {spec['arch']}, CPython {spec['python']}."
    return _write(HERE / f"serve-{target}.txt", header, resolve(target))


def write_build() -> Path:
    header = "# The build backend the image builds the project's wheel with (pyproject's build-system.requires)."
    return _write(HERE / "build.txt", header, resolve("cpu", _pyproject()["build-system"]["requires"]))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", metavar="TARGET", help=f"any of {', '.join(TARGETS)} (default: all)")
    targets = parser.parse_args().targets or list(TARGETS)
    if unknown := set(targets) - set(TARGETS):
        parser.error(f"unknown target(s): {', '.join(sorted(unknown))}")
    for out in [*(write(target) for target in targets), write_build()]:
        print(f"wrote {out.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
