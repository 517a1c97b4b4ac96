"""`grasp crossval`: k-fold cross-validation, every fold trained and tested once."""

from __future__ import annotations

import argparse
import json

from service.cli.train import add_recipe_flags, config

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("crossval", help="k-fold cross-validation: train and test every fold")
    add_recipe_flags(p)
    return p


def run(args: argparse.Namespace) -> int:
    from models.crossval import crossval

    configs = [config(args, k, args.out / f"fold{k}") for k in range(args.folds)]
    report = crossval(configs, args.out, command=" ".join(["grasp", *args.argv]))
    if not report:
        return 0
    print(json.dumps({k: v for k, v in report.items() if k != "folds"}, indent=2))
    return 0
