"""The command-line arguments ``experiment`` and ``report`` share: counts, policies, workers."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Sequence

import yaml

from hopper_learning.experiments.common import ROLES, discover_policies


def parse_sets(values: Sequence[str]) -> dict[str, Any]:
    out = {}
    for item in values:
        key, sep, raw = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r}: expected SECTION.KEY=VALUE")
        out[key] = yaml.safe_load(raw)
    return out


def policies_from_args(folder: str | None, pairs: Sequence[str]) -> dict[str, Path]:
    found = discover_policies(folder) if folder else {}
    for item in pairs:
        role, sep, path = item.partition("=")
        if not sep or role not in ROLES + ("pd_hop",):
            raise ValueError(f"--policy {item!r}: expected ROLE=FILE with ROLE in {ROLES}")
        if not Path(path).is_file():
            raise ValueError(f"--policy {item!r}: no such file {path}")
        found[role] = Path(path)
    return found


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="CI-sized counts (config/experiments.yaml: quick)")
    parser.add_argument("--policies", help="folder with the pipeline's policy files")
    parser.add_argument("--policy", action="append", default=[], metavar="ROLE=FILE")
    parser.add_argument("--ppo-run", help="a finished `ppo` run folder to use instead of training PPO")
    parser.add_argument("--work", default="runs/experiments", help="folder for built policies and optimiser runs")
    parser.add_argument("--workers", type=int, default=2, help="process-pool workers (0: in this process)")
    parser.add_argument("--ray-address", help="run on Ray: 'local' or a cluster address")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                        help="override a count of config/experiments.yaml (type-checked; --set seed=N for the seed)")
    parser.add_argument("--quiet", action="store_true")
