"""The workspace's minimal ``ros2`` command: the verbs this stack's users need, ros2cli's syntax.

Only used where ros2cli is not installed (PyPI serves no ros2cli); scripts/ros2 defers to a real
ros2cli when there is one. ``ros2 topic`` imports rclpy lazily so that ``run``/``pkg``/``interface``
start fast.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from . import ament_index
from .interface_text import show
from .settle import DISCOVERY_CAP_S

VERBS = ("run", "pkg", "interface", "topic", "service", "node", "param", "bag")
BANNER = (
    "this is the workspace's minimal ros2 (package hopper_ros2cli; ros2cli is not installed here).\n"
    f"Verbs: {', '.join(VERBS)}. Examples:\n"
    "  ros2 run hopper_sim sim_node --ros-args -p clock_mode:=lockstep\n"
    "  ros2 pkg list | ros2 pkg executables [PKG] | ros2 pkg prefix PKG\n"
    "  ros2 interface show hopper_msgs/msg/PolicyOutput | ros2 interface list | ros2 interface package PKG\n"
    "  ros2 topic list [-t] | ros2 topic info TOPIC | ros2 topic echo TOPIC [TYPE] [--once] | ros2 topic hz TOPIC\n"
    "  ros2 topic pub [--once | -r RATE | -t TIMES] /hopper/estop std_msgs/msg/Bool \"{data: true}\"\n"
    "  ros2 service list [-t] | ros2 service type SERVICE | ros2 service call /hopper/arm std_srvs/srv/Trigger\n"
    "  ros2 node list | ros2 node info /policy_node\n"
    "  ros2 param list [NODE] | ros2 param get /policy_node beta | ros2 param set /policy_node beta 0.05\n"
    "  ros2 param describe /policy_node torque_limit | ros2 param dump NODE\n"
    "  ros2 bag record [-o OUT] [-a | TOPIC ...] | ros2 bag info BAG"
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ros2", description=BANNER, formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = parser.add_subparsers(dest="verb", metavar="VERB")

    run = verbs.add_parser("run", help="run an executable of a package")
    run.add_argument("package_name")
    run.add_argument("executable_name")
    run.add_argument("argv", nargs=argparse.REMAINDER, help="passed to the executable (incl. --ros-args ...)")
    _add_pkg_and_interface(verbs)
    graph_verbs = [*_add_topic(verbs), *_add_service_and_node(verbs), _add_param(verbs)]

    bag = verbs.add_parser("bag", help="record and inspect rosbag2 bags").add_subparsers(dest="bag_verb", required=True)
    bag.add_parser("record", help="hopper_controller's recorder (ros2 bag record's options)", add_help=False)
    bag_info = bag.add_parser("info")
    bag_info.add_argument("bag")

    # Every graph verb waits until discovery settles (graph_node.wait_for_discovery), at most this long.
    for sub in graph_verbs:
        sub.add_argument("--spin-time", type=_positive, default=DISCOVERY_CAP_S,
                         help="seconds to wait at most for discovery to settle")
    return parser


def _add_pkg_and_interface(verbs: Any) -> None:
    pkg = verbs.add_parser("pkg", help="packages of the workspace").add_subparsers(dest="pkg_verb", required=True)
    pkg.add_parser("list")
    executables = pkg.add_parser("executables")
    executables.add_argument("package_name", nargs="?")
    prefix = pkg.add_parser("prefix")
    prefix.add_argument("package_name")

    interface = verbs.add_parser("interface", help="message and service definitions").add_subparsers(
        dest="interface_verb", required=True)
    show_parser = interface.add_parser("show")
    show_parser.add_argument("type")
    interface.add_parser("list")
    package = interface.add_parser("package")
    package.add_argument("package_name")


def _add_topic(verbs: Any) -> list[argparse.ArgumentParser]:
    """The topic verbs; returns those that read the graph."""
    topic = verbs.add_parser("topic", help="topics of the running graph").add_subparsers(dest="topic_verb", required=True)
    topic_list = topic.add_parser("list")
    topic_list.add_argument("-t", "--show-types", action="store_true")
    for name in ("info", "echo", "hz"):
        sub = topic.add_parser(name)
        sub.add_argument("topic_name")
        if name == "echo":
            sub.add_argument("message_type", nargs="?")
            sub.add_argument("--once", action="store_true", help="print the first message and exit")
        else:
            sub.set_defaults(message_type=None)
        if name == "hz":
            sub.add_argument("--window", "-w", type=int, default=10000)
    pub = topic.add_parser("pub", help="publish a message built from YAML values")
    pub.add_argument("topic_name")
    pub.add_argument("message_type", help="e.g. std_msgs/msg/Bool")
    pub.add_argument("values", nargs="?", default="{}", help='YAML, e.g. "{data: true}"')
    mode = pub.add_mutually_exclusive_group()
    mode.add_argument("-1", "--once", action="store_true", help="publish one message and exit")
    mode.add_argument("-t", "--times", type=int, default=0, help="publish this many messages and exit (0: forever)")
    pub.add_argument("-r", "--rate", type=_positive, default=1.0, help="publishing rate in Hz (default 1)")
    pub.add_argument("-p", "--print", type=int, default=1, help="print every N-th message (0: none)")
    pub.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None,
                     help="wait for this many subscribers first (default 1 with --once/--times, else 0)")
    pub.add_argument("--keep-alive", type=float, default=0.1, help="seconds to stay after the last message")
    pub.add_argument("--qos-depth", type=int, default=1)
    pub.add_argument("--qos-reliability", choices=("reliable", "best_effort"), default="reliable")
    pub.add_argument("--qos-durability", choices=("volatile", "transient_local"), default="volatile")
    return [topic_list, *[topic.choices[n] for n in ("info", "echo", "hz")]]


def _add_service_and_node(verbs: Any) -> list[argparse.ArgumentParser]:
    """The service and node verbs; returns those that read the graph."""
    service = verbs.add_parser("service", help="services of the running graph").add_subparsers(
        dest="service_verb", required=True)
    service_list = service.add_parser("list")
    service_list.add_argument("-t", "--show-types", action="store_true")
    service_list.add_argument("--include-hidden-services", action="store_true")
    service_type = service.add_parser("type")
    service_type.add_argument("service_name")
    call = service.add_parser("call", help="call a service with a request built from YAML values")
    call.add_argument("service_name")
    call.add_argument("service_type", help="e.g. std_srvs/srv/Trigger")
    call.add_argument("values", nargs="?", default="{}")
    call.add_argument("-r", "--rate", type=_positive, default=None, help="call repeatedly at this rate [Hz] until Ctrl-C")

    node = verbs.add_parser("node", help="nodes of the running graph").add_subparsers(dest="node_verb", required=True)
    node_list = node.add_parser("list")
    node_list.add_argument("-a", "--all", action="store_true", help="include hidden nodes")
    node_list.add_argument("-c", "--count-nodes", action="store_true")
    node_info = node.add_parser("info")
    node_info.add_argument("node_name")
    node_info.add_argument("--include-hidden", action="store_true")
    return [service_list, service_type, node_list, node_info]


def _add_param(verbs: Any) -> argparse.ArgumentParser:
    """The param verbs; returns ``param list``, the one that reads the graph."""
    param = verbs.add_parser("param", help="parameters of running nodes").add_subparsers(
        dest="param_verb", required=True)
    param_list = param.add_parser("list")
    param_list.add_argument("node_name", nargs="?")
    param_get = param.add_parser("get")
    param_get.add_argument("node_name")
    param_get.add_argument("parameter_name")
    param_get.add_argument("--hide-type", action="store_true")
    param_set = param.add_parser("set")
    param_set.add_argument("node_name")
    param_set.add_argument("parameter_name")
    param_set.add_argument("value", help="YAML: 0.1, true, sim, [1.0, 2.0]")
    param_describe = param.add_parser("describe", help="what a parameter means, its type and constraints")
    param_describe.add_argument("node_name")
    param_describe.add_argument("parameter_names", nargs="+")
    param_dump = param.add_parser("dump")
    param_dump.add_argument("node_name")
    for sub in (param_list, param_get, param_set, param_describe, param_dump):
        sub.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the node's parameter services")
    return param_list


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _run(args: argparse.Namespace) -> int:
    path = ament_index.executable_path(args.package_name, args.executable_name)
    argv = args.argv[1:] if args.argv[:1] == ["--"] else args.argv
    os.execv(str(path), [str(path), *argv])
    return 0  # not reached


def _pkg(args: argparse.Namespace) -> int:
    if args.pkg_verb == "list":
        print("\n".join(sorted(ament_index.packages())))
    elif args.pkg_verb == "prefix":
        print(ament_index.package_prefix(args.package_name))
    else:
        names = [args.package_name] if args.package_name else sorted(ament_index.packages())
        for package in names:
            for executable in ament_index.executables(package):
                print(f"{package} {executable}")
    return 0


def _interface(args: argparse.Namespace) -> int:
    if args.interface_verb == "show":
        print(show(args.type))
    elif args.interface_verb == "list":
        print("\n".join(ament_index.interfaces()))
    else:
        ament_index.package_prefix(args.package_name)
        print("\n".join(ament_index.interfaces(args.package_name)))
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and not argv[0].startswith("-") and argv[0] not in VERBS:
        print(f"ros2: '{argv[0]}' is not a verb here: {BANNER}", file=sys.stderr)
        return 2
    if argv[:2] == ["bag", "record"]:  # the recorder parses its own options (-o, -a, topics)
        from .bag_verbs import record

        try:
            return record(argv[2:])
        except ament_index.NotFound as error:
            print(f"{error}: ros2 bag record needs hopper_controller's recorder", file=sys.stderr)
            return 1
    args = _parser().parse_args(argv)
    if args.verb is None:
        print(f"usage: ros2 VERB ...\n{BANNER}")
        return 0
    try:
        if args.verb == "run":
            return _run(args)
        if args.verb == "pkg":
            return _pkg(args)
        if args.verb == "interface":
            return _interface(args)
        if args.verb == "bag":
            from . import bag_verbs

            return bag_verbs.info_command(args.bag)
        if args.verb == "service":
            from .ros_service import run as service

            return service(args)
        if args.verb == "node":
            from .ros_node import run as node

            return node(args)
        if args.verb == "param":
            from .ros_param import run as param

            return param(args)
        from .ros_topic import run as topic

        return topic(args)
    except ament_index.NotFound as error:
        print(error, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
