"""``ros2 bag record``'s syntax for this workspace: ``record -o OUT [-a | TOPIC ...]``.

The workspace's minimal ros2 (hopper_ros2cli) wires ``ros2 bag record`` here. Without topics it
records the stack's topics (hopper_common.topics), with ``-a`` everything on the graph. Stops
with Ctrl-C / SIGTERM and leaves a complete rosbag2 MCAP bag.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from .recorder import STACK_TOPICS


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        prog="ros2 bag record",
        description="Record topics into a rosbag2 MCAP bag (default: the hopper stack's topics: "
        + ", ".join(STACK_TOPICS) + ").",
    )
    parser.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic on the graph")
    parser.add_argument("-o", "--output", default="", help="bag directory to create (default rosbag2_<date-time>)")
    parser.add_argument("-s", "--storage", default="mcap", choices=["mcap"], help="storage plugin (only mcap)")
    parser.add_argument("--chunk-duration", type=float, default=1.0, metavar="S",
                        help="seconds of data per MCAP chunk: what a SIGKILL can lose (default 1)")
    argv = list(argv)
    split = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    args = parser.parse_args(argv[:split])
    if args.all and args.topics:
        parser.error("give either -a or topics, not both")
    if args.chunk_duration <= 0:
        parser.error("--chunk-duration must be positive")
    return args, argv[split:]


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_args = parse_args(sys.argv[1:] if argv is None else argv)
    from .recorder_node import RecorderSettings, run

    settings = RecorderSettings(output=args.output, topics=list(args.topics), all_topics=args.all,
                                chunk_duration_s=args.chunk_duration)
    return run(settings, ["ros2_bag_record", *ros_args])


if __name__ == "__main__":
    sys.exit(main())
