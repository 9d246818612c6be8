"""The distillation's configuration (``config/train.yaml``): what each network is trained with.

Defaults are the paper's (Section IV, "Training procedure"): Adam on minibatches of 1024, lr 1e-4 for
the torque net and 1e-3 for the feedback net, 20000 batches each. The departures each have one key
here; why, and what was measured, is in docs/learning.md. Training itself is :mod:`.training`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import torch

from hopper_common.robot import robot_parameters
from hopper_common.state import STATE_FIELDS
from hopper_learning.config import load_yaml_config
from hopper_learning.distill.dagger import DaggerConfig
from hopper_learning.distill.fused_step import STEP_IMPLEMENTATIONS
from hopper_learning.distill.label_alignment import AlignmentConfig
from hopper_learning.distill.networks import DEFAULT_HIDDEN, SATURATED_LABELS, X_HAT_LOSSES
from hopper_learning.distill.selection import SelectionConfig

DTYPES = {"float32": torch.float32, "float64": torch.float64}
LEARNING_RATE_SCHEDULES = ("constant", "cosine")



@dataclass(frozen=True)
class NetTraining:
    learning_rate: float
    batches: int = 20000
    batch_size: int = 1024
    members: int = 4  # seeds seed .. seed + members - 1, the best in closed loop is kept (module doc)
    # Adam's step size over the batches (LEARNING_RATE_SCHEDULES): "constant", the paper's; "cosine":
    # from learning_rate down to 0 along half a cosine (Loshchilov & Hutter, SGDR, ICLR 2017, eq. 5
    # without restarts), so the last batches settle into a minimum instead of jittering around it.
    learning_rate_schedule: str = "constant"


@dataclass(frozen=True)
class NetworkShape:
    hidden: tuple[int, ...] = DEFAULT_HIDDEN
    activation: str = "elu"
    # State fields the nets do not see: their first-layer weights start at 0 and get no gradient, so
    # the written net's outputs (the torque, or k, K, x_hat) do not depend on them. (): the paper's
    # nets see the whole state.
    ignored_inputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if isinstance(self.ignored_inputs, str):
            raise ValueError(f"network.ignored_inputs must be a list of state fields, got {self.ignored_inputs!r}")
        object.__setattr__(self, "ignored_inputs", tuple(self.ignored_inputs))  # a YAML list arrives as a list
        unknown = [f for f in self.ignored_inputs if f not in STATE_FIELDS]
        if unknown or len(set(self.ignored_inputs)) != len(self.ignored_inputs):
            raise ValueError(f"network.ignored_inputs must name distinct state fields of {list(STATE_FIELDS)}, "
                             f"got {list(self.ignored_inputs)}")

    @property
    def ignored_indices(self) -> tuple[int, ...]:
        return tuple(sorted(STATE_FIELDS.index(f) for f in self.ignored_inputs))


@dataclass(frozen=True)
class TrainConfig:
    """Defaults are the paper's; ``config/train.yaml`` holds the same values."""

    seed: int = 0
    # Train on the rollouts recorded with Sigma = gamma I, gamma <= this (module doc); None: all of
    # them, the paper's [0, 0.30].
    max_noise_level: float | None = None
    # Label each state with its nearest nominal step in a window around its own (label_alignment.py);
    # None: the paper's labels of the state's own time step.
    align_labels: AlignmentConfig | None = AlignmentConfig()
    holdout_fraction: float = 0.2
    eval_every: int = 250
    # Training precision. Written nets are float64 whatever it is, so the numpy policy reproduces
    # the TorchScript twin to ~1e-15; float32 trains the same nets ~1.4x faster.
    dtype: str = "float32"
    threads: int = 1
    # How each Adam step is computed (fused_step.py): "fused", compiled into one graph (about half the
    # eager step's time); "eager": the reference, op by op (ensemble.py). The same nets up to float rounding.
    step: str = "fused"
    robot: str = "sim"
    torque_limit: float | None = None
    # The x_hat term of L_feedback (networks.X_HAT_LOSSES): "gain_weighted" measures it through the
    # iLQR gains (see the module doc); "raw" is eq:loss_nn_feedback's unweighted norm.
    x_hat_loss: str = "gain_weighted"
    # gain_weighted only (raw ignores it): weight of the x_hat error in units of the states' spread,
    # which keeps x_hat physical where the gains do not see it (networks.feedback_losses_of); 0: none
    x_hat_anchor: float = 0.01
    # How a torque label at the nominal limit is read (networks.SATURATED_LABELS): "bound": a
    # prediction beyond it costs nothing (the policy holds its output there); "exact": the paper's.
    saturated_labels: str = "bound"
    network: NetworkShape = NetworkShape()
    # Floor-shift augmentation: every minibatch state's base height h, and its x_hat_h label, moved by
    # one draw of U[-f, f] x the leg length. The dynamics do not change when the floor and the robot
    # move together, so the shifted state with the shifted nominal is the teacher on a floor that much
    # higher or lower, label-exact (k, K and g are unchanged); 0: the paper's data as recorded.
    floor_shift_fraction: float = 0.0
    # Times each training rollout that starts at x0^1, x0^2 is in the minibatch table (others: once).
    # (1, 1): the paper's data, every sample equally likely; (1, 2) draws the x0^2 teacher's rollouts twice
    # as often, where a time-invariant net averaging both teachers' labels in shared states loses most.
    x0_repeats: tuple[int, int] = (1, 1)
    # With x0_repeats, only each such rollout's first this many steps are repeated: the transient from
    # its start, which only that teacher's data cover (from x0^2 the fall from 0.3 m, the first landing and
    # the rebound that follows); None: the whole rollout.
    x0_repeats_steps: int | None = None
    torque_net: NetTraining = NetTraining(learning_rate=1e-4)
    feedback_net: NetTraining = NetTraining(learning_rate=1e-3)
    selection: SelectionConfig = SelectionConfig()
    # Rounds of the members' own rollouts labelled by the teachers (dagger.py); rounds 0: the paper
    dagger: DaggerConfig = DaggerConfig()

    def __post_init__(self) -> None:
        robot_parameters(self.robot)
        if self.x_hat_loss not in X_HAT_LOSSES:
            raise ValueError(f"x_hat_loss {self.x_hat_loss!r} is not one of {list(X_HAT_LOSSES)}")
        if self.saturated_labels not in SATURATED_LABELS:
            raise ValueError(f"saturated_labels {self.saturated_labels!r} is not one of {list(SATURATED_LABELS)}")
        if not (math.isfinite(self.floor_shift_fraction) and 0.0 <= self.floor_shift_fraction <= 1.0):
            raise ValueError(f"floor_shift_fraction must be in [0, 1], got {self.floor_shift_fraction}")
        if len(self.x0_repeats) != 2 or any(not (isinstance(r, int) and r >= 1) for r in self.x0_repeats):
            raise ValueError(f"x0_repeats must be two whole numbers >= 1 (for x0^1, x0^2), got {list(self.x0_repeats)}")
        if self.x0_repeats_steps is not None and not (isinstance(self.x0_repeats_steps, int) and self.x0_repeats_steps >= 1):
            raise ValueError(f"x0_repeats_steps must be a whole number of steps >= 1 or null, got {self.x0_repeats_steps!r}")
        if not (math.isfinite(self.x_hat_anchor) and self.x_hat_anchor >= 0.0):
            raise ValueError(f"x_hat_anchor must be a non-negative number, got {self.x_hat_anchor}")
        if self.step not in STEP_IMPLEMENTATIONS:
            raise ValueError(f"step {self.step!r} is not one of {list(STEP_IMPLEMENTATIONS)}")
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype {self.dtype!r} is not one of {sorted(DTYPES)}")
        for name in ("torque_net", "feedback_net"):
            t = getattr(self, name)
            if not (t.learning_rate > 0 and t.batches > 0 and t.batch_size > 0 and t.members > 0):
                raise ValueError(f"{name}: learning_rate, batches, batch_size and members must be positive, got {t}")
            if t.learning_rate_schedule not in LEARNING_RATE_SCHEDULES:
                raise ValueError(f"{name}: learning_rate_schedule {t.learning_rate_schedule!r} is not one of "
                                 f"{list(LEARNING_RATE_SCHEDULES)}")
        if self.max_noise_level is not None and not (math.isfinite(self.max_noise_level) and self.max_noise_level >= 0):
            raise ValueError(f"max_noise_level must be a non-negative number or null, got {self.max_noise_level}")
        if self.eval_every <= 0 or self.threads <= 0:
            raise ValueError("eval_every and threads must be positive")
        for name in ("torque_net", "feedback_net"):
            self.dagger.round_starts(getattr(self, name).batches)

    @property
    def resolved_torque_limit(self) -> float:
        return robot_parameters(self.robot).nominal_torque_limit if self.torque_limit is None else self.torque_limit

    @property
    def label_bound(self) -> float | None:
        """The torque limit the losses read saturated labels against; None: read exactly."""
        return self.resolved_torque_limit if self.saturated_labels == "bound" else None

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))


def load_train_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> TrainConfig:
    """``config/train.yaml`` with ``path``'s keys and then ``overrides`` merged over it."""
    return load_yaml_config(TrainConfig, "train.yaml", path, overrides, "training config")
