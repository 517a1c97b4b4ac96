"""Markdown tables of fine-tunes: each scored part as ``base -> tuned``, then the sums per shot count.

``benchmarks/few_shot.py`` (one object at a time) writes them; ``benchmarks/teach.py`` (every unseen
object at once) scores the same parts, per share of the fine-tune's weights (its ``share_table``).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import NamedTuple

__all__ = ["TableRow", "change_table"]


class TableRow(NamedTuple):
    shots: int
    labels: Sequence[str]  # the row's first cells; the second is the shot count
    parts: Mapping[str, dict | None]  # part -> {"n", "base", "tuned"}; None where a row predates the part
    seconds: float


def change_table(header: str, parts: Sequence[str], rows: Sequence[TableRow]) -> str:
    """``header`` is the first line; one line per row, then a bold sum line per shot count."""
    width = len(rows[0].labels) + len(parts) + 1 if rows else header.count("|") - 1
    lines = [header, "|" + " --- |" * width]
    sums: dict[int, dict[str, list[int]]] = defaultdict(lambda: {part: [0, 0, 0] for part in parts})
    for r in rows:
        cells = []
        for part in parts:
            c = r.parts.get(part)
            cells.append(f"{c['base']}/{c['n']} -> {c['tuned']}/{c['n']}" if c else "-")
            for i, v in enumerate((c["base"], c["tuned"], c["n"]) if c else (0, 0, 0)):
                sums[r.shots][part][i] += v
        lines.append(f"| {' | '.join([*r.labels, *cells, str(r.seconds)])} |")
    blanks = [""] * (len(rows[0].labels) - 2) if rows else []
    for k, by_part in sorted(sums.items()):
        cells = [f"**{b}/{n} -> {t}/{n}**" if n else "-" for b, t, n in by_part.values()]
        lines.append(f"| {' | '.join(['**all**', str(k), *blanks, *cells, ''])} |")
    return "\n".join(lines)
