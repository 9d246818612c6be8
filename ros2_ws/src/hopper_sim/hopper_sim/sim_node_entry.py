"""Entry point of ``sim_node``: takes SIGINT/SIGTERM first, then imports and runs the node.

Importing the node (rclpy, numpy, PyBullet) takes 1-2.5 s on a loaded machine. A process started
in the background of a non-interactive shell (``ros2 run hopper_sim sim_node &`` in a script)
inherits SIGINT as *ignored* (POSIX), and Python leaves an ignored SIGINT ignored: every SIGINT of
that window was discarded by the kernel, while rclpy.init later installed a handler, so a script
that stopped sim_node early left it running for good (2 of ~16 runs, more under load).
Claiming both signals before the imports makes a stop during start-up stop the node once it is up.
"""

from __future__ import annotations

import signal

NODE_NAME = "hopper_sim"


def claim_stop_signals() -> list[int]:
    """Record SIGINT and SIGTERM in the returned list instead of raising or being ignored."""
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    return stop


def main() -> None:
    stop = claim_stop_signals()
    from hopper_common.ros_init import exit_on_bad_ros_arguments

    # A bad ROS argument is refused before PyBullet loads (and prints its banner on stderr).
    exit_on_bad_ros_arguments(None, [NODE_NAME], warn=False)
    from .sim_node import main as run_node  # the heavy imports, after the signals are ours

    run_node(stop=stop)


if __name__ == "__main__":
    main()
