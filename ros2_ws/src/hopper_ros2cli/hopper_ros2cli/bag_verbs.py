"""``ros2 bag record`` (hopper_controller's recorder) and ``ros2 bag info`` (from the MCAP data)."""

from __future__ import annotations

import datetime as dt
import os
import sys

from hopper_common.bag.read import BagError, summarize_bag

from . import ament_index

RECORDER = ("hopper_controller", "record")


def record(argv: list[str]) -> int:
    path = ament_index.executable_path(*RECORDER)
    os.execv(str(path), [str(path), *argv])
    return 0  # not reached


def _when(ns: int) -> str:
    stamp = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.timezone.utc)
    return f"{stamp:%b %d %Y %H:%M:%S}.{ns % 10**9:09d} ({ns // 10**9}.{ns % 10**9:09d})"


def info(bag: str) -> tuple[str, list[str]]:
    """``ros2 bag info``'s text, counted from the MCAP data (every CRC checked), and what is damaged.

    metadata.yaml's counts are not trusted: a truncated or damaged MCAP holds fewer messages than
    it says. Raises BagError (naming the file and the problem) when the bag cannot be read at all.
    """
    summary = summarize_bag(bag)
    metadata = summary.metadata or {}
    files = [f.name for f in summary.files]
    size = sum(f.stat().st_size for f in summary.files)
    start = summary.start_ns or 0
    duration = (summary.end_ns - start) if summary.end_ns is not None else 0
    lines = [
        f"Files:             {files[0] if files else ''}",
        *[f"                   {f}" for f in files[1:]],
        f"Bag size:          {size / 1024:.1f} KiB",
        "Storage id:        mcap",
        f"ROS Distro:        {metadata.get('ros_distro', 'unknown')}",
        f"Duration:          {duration / 1e9:.9f}s",
        f"Start:             {_when(start)}",
        f"End:               {_when(start + duration)}",
        f"Messages:          {summary.message_count}",
    ]
    for i, (topic, type_name) in enumerate(summary.topics.items()):
        prefix = "Topic information: " if i == 0 else "                   "
        lines.append(f"{prefix}Topic: {topic} | Type: {type_name} | Count: {summary.counts[topic]} | "
                     f"Serialization Format: {summary.serialization[topic]}")
    lines += [f"Note:              {note}" for note in summary.notes]
    return "\n".join(lines), summary.damaged


def info_command(bag: str) -> int:
    """Print the info; 0 for a whole bag, 1 for a damaged one (what is readable is printed, the
    damage on stderr), 2 for a bag that cannot be read."""
    try:
        text, damaged = info(bag)
    except BagError as error:
        print(f"[ERROR] [ros2bag]: {error}", file=sys.stderr)
        return 2
    print(text)
    for problem in damaged:
        print(f"[WARN] [ros2bag]: damaged: {problem}", file=sys.stderr)
    return 1 if damaged else 0
