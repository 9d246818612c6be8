"""Which of policy_node's parameters may change while it runs, and the rule beyond start-up's.

Pure Python (no rclpy). A change is checked by the start-up rules first (the parameter's range,
``safety_config``: a limit above the robot's ``max_torque`` is refused); on top of them, while the
robot is ``running`` the torque limit may only go down: raising it under torque is a decision for
a stopped robot (disarm, set, arm, start).
"""

from __future__ import annotations

from hopper_common.node_parameters import ParameterError

from .safety import Mode, SafetyConfig

# name -> what a change does (``ros2 param describe`` shows it); the node's other parameters are
# read once at start-up (the policy, the robot, the executor, the QoS depth, ...).
RUNTIME_PARAMETERS = {
    "beta": "the next command's action noise",
    "torque_limit": "for the next command, only lowered while running; /diagnostics' torque_limit is the clamp "
                    "in force",
    "watchdog_periods": "the next watchdog check",
}


def check_runtime_change(in_force: SafetyConfig, requested: SafetyConfig, mode: Mode) -> None:
    """Raise :class:`ParameterError` if ``requested`` may not replace ``in_force`` in ``mode``."""
    if mode is Mode.RUNNING and requested.max_torque > in_force.max_torque:
        raise ParameterError(
            f"parameter torque_limit: the clamp in force is {in_force.max_torque:g} N m and the robot is running; "
            f"it can only be lowered while running (requested {requested.max_torque:g} N m; disarm first to raise it)"
        )
