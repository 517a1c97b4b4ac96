"""Command-line flags made from a config dataclass's fields, so a default is written once: in the config.

``grasp train`` and ``grasp finetune`` (and the benchmarks that run their recipes) offer a config's
fields as flags. Writing each flag's default again next to the dataclass's is how the two drift
apart; here a flag takes its type and default from the field it fills, and
:func:`config_values` reads the parsed flags back as that config's keyword arguments.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping
from pathlib import Path

__all__ = ["add_config_flags", "config_values"]

_TYPES = {"int": int, "float": float, "str": str, "Path": Path}


def _field_type(annotation: str) -> type:
    """``int``, ``float``, ``str`` or ``Path`` from a field's (string) annotation, ``| None`` allowed."""
    name = annotation.replace(" | None", "").strip()
    if name not in _TYPES:
        raise TypeError(f"no command-line type for a field annotated {annotation!r}")
    return _TYPES[name]


def _default(f: dataclasses.Field) -> object:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def add_config_flags(
    parser: argparse.ArgumentParser,
    config: type,
    helps: Mapping[str, str],
    choices: Mapping[str, tuple] | None = None,
) -> None:
    """Add ``--field-name`` for each field named in ``helps`` (its help text), with the field's type and
    default; ``bool`` fields become on/off switches (``--name``, ``--no-name``)."""
    fields = {f.name: f for f in dataclasses.fields(config)}
    for name, text in helps.items():
        f = fields[name]
        flag = "--" + name.replace("_", "-")
        default = _default(f)
        if f.type == "bool":
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, help=text)
            continue
        options = (choices or {}).get(name)
        parser.add_argument(
            flag,
            # A field of a Literal alias (a choice of strings) takes the type of its default.
            type=type(default) if options and default is not None else _field_type(f.type),
            default=default,
            choices=options,
            help=f"{text} (default: %(default)s)",
        )


def config_values(args: argparse.Namespace, helps: Mapping[str, str]) -> dict[str, object]:
    """The parsed flags of :func:`add_config_flags` as keyword arguments of their config."""
    return {name: getattr(args, name) for name in helps}
