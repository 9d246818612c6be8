"""The scripted bring-up hop: a saturated PD law written in the structured form of ``eq:ilqr_policy``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from ..robot import RobotParameters, robot_parameters
from ..state import ACTION_DIM, CONTACT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, STATE_DIM
from .base import FloatArray, Policy, PolicyError, PolicyOutputTerms, _check_batch, _check_state


@dataclass(frozen=True)
class PdHopParameters:
    """Joint targets and PD gains of the scripted hop, per phase, as (hip, knee) pairs.

    The targets are those of the paper's cost ``eq:cost_hopper_jump``: in the air ``l_land``
    (hip 1.3, knee 2.3: crouched, ready to land), on the ground ``l_jump`` (hip 0, knee 0: leg
    stretched, which pushes the base up).
    """

    flight_target: tuple[float, float] = (1.3, 2.3)
    stance_target: tuple[float, float] = (0.0, 0.0)
    flight_kp: tuple[float, float] = (2.0, 2.0)  # N m / rad
    flight_kd: tuple[float, float] = (0.05, 0.05)  # N m s / rad
    stance_kp: tuple[float, float] = (5.0, 5.0)
    stance_kd: tuple[float, float] = (0.0, 0.0)

    def to_dict(self) -> dict[str, list[float]]:
        return {name: list(getattr(self, name)) for name in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "PdHopParameters":
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise PolicyError(f"unknown pd_hop parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        parsed: dict[str, tuple[float, float]] = {}
        for name, value in values.items():
            try:
                pair = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                pair = np.full(0, np.nan)  # not numbers: refused below
            if pair.shape != (2,) or not np.all(np.isfinite(pair)):
                raise PolicyError(f"pd_hop parameter {name} must be a finite (hip, knee) pair, got {value!r}")
            if name.endswith(("_kp", "_kd")) and np.any(pair < 0):
                raise PolicyError(f"pd_hop gain {name} must be non-negative, got {pair.tolist()}")
            parsed[name] = (float(pair[0]), float(pair[1]))
        return cls(**parsed)


class PdHopPolicy(Policy):
    """Scripted PD hop for bring-up: crouch in the air, stretch on contact, saturated torques.

    In the structured form u = clip(K (x - x_hat), +-torque_limit) with k = 0, K holding -kp on the
    joint angles and -kd on their rates, and x_hat the phase's joint targets (zero rates; the other
    entries equal x, where K is zero).
    """

    kind = "pd_hop"

    def __init__(
        self,
        params: PdHopParameters | None = None,
        *,
        robot: str = "sim",
        torque_limit: float | None = None,
    ) -> None:
        super().__init__(robot, robot_parameters(robot).nominal_torque_limit if torque_limit is None else torque_limit)
        self.params = params or PdHopParameters()
        p = self.params
        self._K = {}
        self._target = {}
        for phase, kp, kd, target in (("flight", p.flight_kp, p.flight_kd, p.flight_target),
                                      ("stance", p.stance_kp, p.stance_kd, p.stance_target)):
            K = np.zeros((ACTION_DIM, STATE_DIM))
            K[0, PHI_H], K[0, PHI_H_DOT] = -kp[0], -kd[0]
            K[1, PHI_K], K[1, PHI_K_DOT] = -kp[1], -kd[1]
            self._K[phase] = K
            self._target[phase] = np.asarray(target, dtype=float)

    @classmethod
    def for_robot(cls, robot: RobotParameters, params: PdHopParameters | None = None) -> "PdHopPolicy":
        return cls(params, robot=robot.name, torque_limit=robot.nominal_torque_limit)

    def output(self, x: Any) -> PolicyOutputTerms:
        x = _check_state(x)
        phase = "stance" if x[CONTACT] > 0.5 else "flight"
        K = self._K[phase].copy()
        x_hat = x.copy()
        x_hat[PHI_H], x_hat[PHI_K] = self._target[phase]
        x_hat[PHI_H_DOT] = x_hat[PHI_K_DOT] = 0.0
        u = np.clip(K @ (x - x_hat), -self.torque_limit, self.torque_limit)
        return PolicyOutputTerms(np.zeros(ACTION_DIM), K, x_hat, u)

    def outputs(self, states: Any) -> PolicyOutputTerms:
        x = _check_batch(states)
        stance = x[:, CONTACT] > 0.5
        K = np.where(stance[:, None, None], self._K["stance"], self._K["flight"])
        target = np.where(stance[:, None], self._target["stance"], self._target["flight"])
        x_hat = x.copy()
        x_hat[:, PHI_H], x_hat[:, PHI_K] = target[:, 0], target[:, 1]
        x_hat[:, PHI_H_DOT] = x_hat[:, PHI_K_DOT] = 0.0
        u = np.clip(np.einsum("nij,nj->ni", K, x - x_hat), -self.torque_limit, self.torque_limit)
        return PolicyOutputTerms(np.zeros((len(x), ACTION_DIM)), K, x_hat, u)

    def tensors(self) -> dict[str, FloatArray]:
        return {}

    def parameters(self) -> dict[str, Any]:
        return self.params.to_dict()
