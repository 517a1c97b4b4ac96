"""The house's stairs: imports run one way (models <- export <- service <- benchmarks), the command
line sits on top, and no module takes part in an import circle.

Every import counts, including those inside functions and under ``TYPE_CHECKING``: an import
hidden in a function still ties the two rooms together, only later.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# Lower rooms first: a module may import its own room and the rooms listed before it.
ROOMS = ("models", "export", "service", "benchmarks")
# The `grasp` command line: on top of every room, imported by none.
CLI = "service.cli"
MAX_LINES = 420


def _modules() -> dict[str, Path]:
    found = {}
    for room in ROOMS:
        for path in sorted((REPO / room).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = path
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module an import names (``from models.x import y`` may name module ``models.x.y``)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        out |= {m for n in names if (m := _resolve(n)) is not None and m != module}
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _room(module: str) -> int:
    if module == CLI or module.startswith(CLI + "."):
        return len(ROOMS)
    return ROOMS.index(module.split(".")[0])


def test_imports_run_one_way_and_nothing_imports_the_command_line():
    upward = sorted(
        f"{m} -> {d}"
        for m, deps in GRAPH.items()
        for d in deps
        if _room(d) > _room(m) or (_room(d) == len(ROOMS) > _room(m))
    )
    assert not upward, "imports that run up a room (or into the command line):\n" + "\n".join(upward)


def test_no_import_circle():
    # Packages import their own submodules' names; a package and its modules are one node here only
    # when the package's __init__ imports them, which is itself an edge.
    try:
        graphlib.TopologicalSorter(GRAPH).prepare()
    except graphlib.CycleError as exc:
        pytest.fail(f"import circle: {' -> '.join(exc.args[1])}")


def test_no_source_file_does_five_jobs():
    long = sorted(
        f"{p.relative_to(REPO)}: {n}" for p in MODULES.values() if (n := len(p.read_text().splitlines())) > MAX_LINES
    )
    assert not long, f"source files over {MAX_LINES} lines (split them by the jobs they do):\n" + "\n".join(long)


def test_the_check_sees_imports_inside_functions(tmp_path):
    """The checker itself: an import inside a function is an edge (else a hidden circle passes)."""
    path = tmp_path / "probe.py"
    path.write_text("def f():\n    from service.engine import OnnxEngine\n    import models.geometry as g\n")
    assert _imports("models.probe", path) == {"service.engine", "models.geometry"}
