#!/usr/bin/env python3
"""Repair the ROS 2 wheels' exported CMake files so interface packages build in this venv.

The ``ros-*`` wheels were built under ``/opt/python/cp311-cp311`` and their exported
``*Export.cmake`` files name that interpreter's include directory and numpy's include directory.
rosidl's Python generator needs both, so they are rewritten to this interpreter's paths
(shared/docs/environment.md, "Building an interface package"). Idempotent.
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_HOST = "/opt/python/cp311-cp311"
REWRITES = {
    f"{BUILD_HOST}/lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    f"{BUILD_HOST}/include/python3.11": sysconfig.get_paths()["include"],
}


def repair(prefix: Path) -> int:
    changed = 0
    for path in (prefix / "share").rglob("*.cmake"):
        text = path.read_text()
        if BUILD_HOST not in text:
            continue
        new = text
        for old, replacement in REWRITES.items():
            new = new.replace(old, replacement)
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


def main() -> int:
    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        print("repair_ros_wheels: run this with the workspace venv's python", file=sys.stderr)
        return 2
    print(f"repair_ros_wheels: rewrote build-host paths in {repair(prefix)} CMake file(s) under {prefix}/share")
    return 0


if __name__ == "__main__":
    sys.exit(main())
