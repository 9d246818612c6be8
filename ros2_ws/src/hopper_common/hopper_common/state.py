"""The state layout x = (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c) of the paper.

Section "Experimental platform": a 7-D state with the base height above the floor datum, hip and
knee angles, their rates and the binary contact flag. ``h`` is the height of the hip along the
rail in the world frame (what the real robot's rail sensor measures), so a lowered floor shows up
as a lower ``h`` at touch-down. All arrays in the stack use this order.
"""

from __future__ import annotations

from typing import Final

import numpy as np
from numpy.typing import NDArray

from .robot import RobotParameters

STATE_FIELDS: Final = ("h", "h_dot", "phi_h", "phi_h_dot", "phi_k", "phi_k_dot", "contact")
ACTION_FIELDS: Final = ("hip", "knee")
STATE_DIM: Final = len(STATE_FIELDS)
ACTION_DIM: Final = len(ACTION_FIELDS)

H, H_DOT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, CONTACT = range(STATE_DIM)
POSITION_INDICES: Final = (H, PHI_H, PHI_K)
VELOCITY_INDICES: Final = (H_DOT, PHI_H_DOT, PHI_K_DOT)

# sensor_msgs/JointState names, in the order of POSITION_INDICES.
JOINT_NAMES: Final = ("rail", "hip", "knee")

CONTROL_RATE_HZ: Final = 100.0
CONTROL_PERIOD_S: Final = 1.0 / CONTROL_RATE_HZ

# The two initial states of the paper ("Training procedure"); both start in the air.
X0_1: Final = np.array([0.2, 0.0, 1.3, 0.0, 2.3, 0.0, 0.0])
X0_2: Final = np.array([0.3, 0.0, 1.0, 0.0, 1.55, 0.0, 0.0])
# Ours, not the paper's: standing at rest, the foot 1 mm above the floor (h = 0.1 cos 0.6 + 0.1 cos 0.9
# + the 5 mm foot radius + 1 mm, for the 0.1 m + 0.1 m leg of both parameter sets). A net distilled
# from the paper's two starts only can come to rest in such a stance and stay there, because no
# teacher ever stood still; a teacher from here shows it how to start a hop from rest (docs/learning.md,
# options left off). The pipeline's ``rest_teacher`` option adds it.
X0_REST: Final = np.array([0.15069456, 0.0, 0.6, 0.0, 1.5, 0.0, 0.0])
REST_INDEX: Final = 3
INITIAL_STATES: Final = {1: X0_1, 2: X0_2, REST_INDEX: X0_REST}

# A generous envelope of physically possible states: anything outside is a sensor or estimation
# fault, not a motion. The knee exceeds 200 rad/s in flight, hence the wide rate bounds.
STATE_LOWER_BOUND: Final = np.array([-1.0, -20.0, -2 * np.pi, -400.0, -2 * np.pi, -400.0, 0.0])
STATE_UPPER_BOUND: Final = np.array([3.0, 20.0, 2 * np.pi, 400.0, 2 * np.pi, 400.0, 1.0])

FloatArray = NDArray[np.float64]


def initial_state(index: int) -> FloatArray:
    """A copy of the paper's initial state x0^index (1 or 2), or of ours standing at rest (3)."""
    try:
        return INITIAL_STATES[index].copy()
    except KeyError:
        raise ValueError(f"initial states are 1 and 2 (the paper's) and 3 (standing at rest), not {index!r}") from None


def foot_height(state: FloatArray, robot: RobotParameters) -> FloatArray:
    """Height of the point foot in the world frame for one state or a batch (..., 7)."""
    x = np.asarray(state, dtype=float)
    return (
        x[..., H]
        - robot.thigh_length * np.cos(x[..., PHI_H])
        - robot.shank_length * np.cos(x[..., PHI_H] - x[..., PHI_K])
    )


def knee_height(state: FloatArray, robot: RobotParameters) -> FloatArray:
    """Height of the knee in the world frame for one state or a batch (..., 7)."""
    x = np.asarray(state, dtype=float)
    return x[..., H] - robot.thigh_length * np.cos(x[..., PHI_H])


_ENVELOPE: Final = tuple(zip(STATE_LOWER_BOUND.tolist(), STATE_UPPER_BOUND.tolist()))


def state_violations(state: FloatArray) -> list[str]:
    """Why ``state`` is not a plausible hopper state: empty when it is fine.

    Checks the shape, non-finite entries and the envelope, and names each offending field.
    """
    x = np.asarray(state, dtype=float)
    if x.shape != (STATE_DIM,):
        return [f"state has shape {x.shape}, expected ({STATE_DIM},)"]
    # The common case on plain floats (2 us; the numpy passes below take 15 us on 7 entries, inside
    # policy_node's 1 kHz callback): a NaN fails every comparison and the bounds are finite.
    if all(low <= v <= high for v, (low, high) in zip(x.tolist(), _ENVELOPE)):
        return []
    problems = [f"{STATE_FIELDS[i]} is {x[i]}" for i in np.flatnonzero(~np.isfinite(x))]
    if problems:
        return problems
    for i in np.flatnonzero((x < STATE_LOWER_BOUND) | (x > STATE_UPPER_BOUND)):
        problems.append(
            f"{STATE_FIELDS[i]} = {x[i]:.4g} outside [{STATE_LOWER_BOUND[i]:.4g}, {STATE_UPPER_BOUND[i]:.4g}]"
        )
    return problems
