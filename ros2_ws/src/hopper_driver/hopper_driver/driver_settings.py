"""driver_node's parameters: its own settings (the CAN bus, the calibration file, the emulated robot's
options), the parameter-file block and the checks made before anything starts.

Every :class:`~hopper_driver.driver_config.DriverConfig` field is a parameter too; the two groups
together are what ``config/driver.yaml`` writes out (:func:`declared_defaults`). Pure: no rclpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from hopper_common import node_parameters
from hopper_common.node_parameters import ParameterError, param
from hopper_common.robot import PARAMETER_SETS
from hopper_common.robot_claim import DEFAULT_ROBOT_ID
from hopper_common.state import PHI_H, PHI_K, X0_1

from .driver_config import DriverConfig

NODE_NAME = "driver_node"


@dataclass(frozen=True)
class DriverNodeSettings:
    """driver_node's own parameters; every :class:`DriverConfig` field is one too (the two together
    are what ``config/driver.yaml`` writes out)."""

    config_file: str = param("", "a parameter file whose driver_node block applies under the command line")
    interface: str = param("socketcan", "python-can interface; the robot: socketcan on can0")
    channel: str = "can0"
    bitrate: int = param(1_000_000, minimum=10_000, maximum=8_000_000)
    calibration_file: str = param("", "YAML written by `ros2 run hopper_driver calibrate`")
    emulate: bool = param(False, "the emulated robot in this process on a virtual bus")
    emulator_robot: str = param("real", choices=sorted(PARAMETER_SETS))
    emulator_seed: int = param(0, minimum=0)
    # The emulated robot's hidden truths (the learning side never reads them, only the true-state topic).
    emulator_joint_damping: tuple[float, ...] = param((-1.0, -1.0), "[N m s/rad] the emulated robot's true hip, knee "
                                                      "damping; < 0: the emulator_robot set's", lengths=(2,))
    emulator_torque_scale: float = param(1.0, "the emulated motors' true torque constant / the driver's kt",
                                         minimum=0.5, maximum=2.0)
    # 4 ms: what the stepped robot has always had (the driver ticked on the board's power-on count, and
    # its start-up takes 4 cycles), inside what a real host adds (bus, DDS, the controller: ~1-4 ms).
    emulator_latency_ms: int = param(4, "stepped clock: the age of each published state [ms, whole board cycles], the "
                                     "emulated robot's sensing-to-torque latency less the bus's 1 ms", minimum=0, maximum=9)
    emulator_test_stand: float = param(0.0, "> 0: the base clamped on the rail at this height [m], the joints free "
                                       "(the identification's excitation: hopper_learning excite)", minimum=0.0, maximum=1.0)
    emulator_initial_state: tuple[float, ...] = param(
        tuple(float(v) for v in X0_1[:6]), "h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot", lengths=(6,))
    emulator_floor_height: float = param(0.0, "[m] the emulated floor where the rail meets it "
                                         "(moving floor: the height of its fixed side)")
    emulator_slope: float = param(0.0, "[rad] the emulated floor, positive rises towards the knee side (+x)")
    # The defaults of hopper_sim.moving_floor (not imported: the robot's driver runs without hopper_sim);
    # test_driver_parameters holds them equal.
    emulator_moving_floor_hz: float = param(0.0, "> 0: the emulated floor is the paper's moving slope at this "
                                            "drive frequency [Hz]; 0: fixed", minimum=0.0, maximum=100.0)
    emulator_moving_floor_slopes: tuple[float, ...] = param((math.radians(-5.0), math.radians(15.0)),
                                                            "[rad] the range the moving floor's slope sweeps", lengths=(2,))
    emulator_moving_floor_pivot_x: float = param(-0.3, "[m] x of the moving floor's fixed side", minimum=-10.0, maximum=10.0)
    emulator_moving_floor_phase: float = param(0.0, "[rad] of the floor's drive at t = 0", minimum=-10.0, maximum=10.0)
    # stepped: the driver's 100 Hz loop advances the emulated board 10 x 1 ms per period (the
    # robot's time is immune to host stalls, like sim_node's realtime mode); threaded: the board
    # runs on its own thread against the wall clock (true concurrency; jitters with host load).
    emulator_clock: str = param("stepped", choices=("stepped", "threaded"))
    stamp_source: str = param("ros_time", "ros_time | steps (0, 10 ms, 20 ms, ... like sim_node's clock)",
                              choices=("ros_time", "steps"))
    diagnostics_period_s: float = param(1.0, minimum=0.0, exclusive_minimum=True, maximum=60.0)
    # Publish the first state only once this many subscribers matched /hopper/state (e.g. the
    # policy and a recorder), so a recorded episode starts with an answered state. The stepped
    # emulated robot waits frozen meanwhile; a real board keeps getting its keep-alive references.
    wait_for_subscribers: int = param(0, minimum=0, maximum=1000)
    emulator_operator: bool = param(True, "emulated robot: while the posture is held, the operator's hand holds "
                                    "the base at emulator_initial_state's height (the reset a robot run needs)")
    # What /hopper/driver/hold_posture holds between runs: x0^1's joint angles by default.
    hold_angles: tuple[float, ...] = param((float(X0_1[PHI_H]), float(X0_1[PHI_K])),
                                           "[rad] hip, knee held by /hopper/driver/hold_posture", lengths=(2,))
    robot_id: str = param(DEFAULT_ROBOT_ID, "this robot's id: in every state, the namespace of its services "
                          "(/<robot_id>/driver/estop); a second live driver_node or sim_node of it is refused")


def check_hold_angles(angles: tuple[float, ...], config: DriverConfig) -> None:
    """At start-up, not when the hold service is first called: a posture outside the joint limits."""
    for name, value, (lo, hi) in zip(("hip", "knee"), angles, (config.hip_limits, config.knee_limits)):
        if not lo <= value <= hi:
            raise ParameterError(f"{NODE_NAME} parameter hold_angles: {name} {value:g} rad is outside the {name} "
                                 f"limits [{lo:g}, {hi:g}] (hip_limits/knee_limits)")


def describe_robot(settings: DriverNodeSettings) -> str:
    """Which robot the settings drive, for the node's start-up line."""
    if settings.emulate:
        return f"emulated robot (virtual bus, {settings.emulator_clock} clock)"
    return f"{settings.interface}:{settings.channel}"


def declared_defaults() -> dict[str, Any]:
    """Every parameter's declared default, as ``config/driver.yaml`` writes it."""
    return {**node_parameters.declared_defaults(DriverNodeSettings), **node_parameters.declared_defaults(DriverConfig)}


def config_file_parameters(config_file: Any) -> dict[str, Any]:
    """The block of the ``config_file`` parameter's file (none when it is not given)."""
    return file_parameters(Path(config_file)) if isinstance(config_file, str) and config_file else {}


def file_parameters(path: Path) -> dict[str, Any]:
    """The ``driver_node: ros__parameters:`` (or ``/**``) block of a parameter file."""
    try:
        with open(path, encoding="utf-8") as f:
            document = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ParameterError(f"parameter config_file {str(path)!r}: {error}".replace("\n", " ")) from None
    for key in (NODE_NAME, f"/{NODE_NAME}", "/**"):
        block = document.get(key) if isinstance(document, dict) else None
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return dict(block["ros__parameters"])
    raise ParameterError(f"parameter config_file {str(path)!r}: no '{NODE_NAME}: ros__parameters:' block")
