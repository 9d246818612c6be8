"""``ros2 bag record`` (hopper_controller's recorder) and ``ros2 bag info`` (from metadata.yaml)."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

import yaml

from . import ament_index

RECORDER = ("hopper_controller", "record")


def record(argv: list[str]) -> int:
    path = ament_index.executable_path(*RECORDER)
    os.execv(str(path), [str(path), *argv])
    return 0  # not reached


def _when(ns: int) -> str:
    stamp = dt.datetime.fromtimestamp(ns / 1e9, tz=dt.timezone.utc)
    return f"{stamp:%b %d %Y %H:%M:%S}.{ns % 10**9:09d} ({ns // 10**9}.{ns % 10**9:09d})"


def info(bag: str) -> str:
    metadata_path = Path(bag) / "metadata.yaml"
    if not metadata_path.is_file():
        raise ament_index.NotFound(f"[ERROR] [ros2bag]: No metadata.yaml in '{bag}': not a rosbag2 bag, or "
                                   "its recorder was killed (hopper_common.bag.read_bag recovers such bags)")
    info = yaml.safe_load(metadata_path.read_text())["rosbag2_bagfile_information"]
    files = info.get("relative_file_paths", [])
    size = sum((Path(bag) / f).stat().st_size for f in files if (Path(bag) / f).exists())
    start = int(info["starting_time"]["nanoseconds_since_epoch"])
    duration = int(info["duration"]["nanoseconds"])
    lines = [
        f"Files:             {files[0] if files else ''}",
        *[f"                   {f}" for f in files[1:]],
        f"Bag size:          {size / 1024:.1f} KiB",
        f"Storage id:        {info.get('storage_identifier', '')}",
        f"ROS Distro:        {info.get('ros_distro', 'unknown')}",
        f"Duration:          {duration / 1e9:.9f}s",
        f"Start:             {_when(start)}",
        f"End:               {_when(start + duration)}",
        f"Messages:          {info.get('message_count', 0)}",
    ]
    topics = info.get("topics_with_message_count", [])
    for i, entry in enumerate(topics):
        meta = entry["topic_metadata"]
        prefix = "Topic information: " if i == 0 else "                   "
        lines.append(f"{prefix}Topic: {meta['name']} | Type: {meta['type']} | Count: {entry['message_count']} | "
                     f"Serialization Format: {meta.get('serialization_format', 'cdr')}")
    return "\n".join(lines)
