"""The pipeline's configuration: ``config/pipeline.yaml`` resolved into every stage's own config object."""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hopper_common.robot import robot_parameters
from hopper_common.state import REST_INDEX
from hopper_learning.config import from_mapping, merge, package_config_path, read_yaml_mapping

# ilqr_x03 (the teacher from standing at rest, ours) runs only with ``rest_teacher: true``.
STAGES: tuple[str, ...] = ("ilqr_x01", "ilqr_x02", "ilqr_x03", "data", "networks", "evaluation")
DEPENDS_ON: dict[str, tuple[str, ...]] = {
    "ilqr_x01": (),
    "ilqr_x02": (),
    "ilqr_x03": (),
    "data": ("ilqr_x01", "ilqr_x02", "ilqr_x03"),
    "networks": ("data",),
    "evaluation": ("ilqr_x01", "ilqr_x02", "networks"),
}
FORCE_ALIASES: dict[str, tuple[str, ...]] = {"ilqr": ("ilqr_x01", "ilqr_x02", "ilqr_x03"), "all": STAGES}
X0_INDICES = (1, 2)  # the paper's starts: evaluated, and the ones every pipeline optimises from
FEEDBACK_FILE = "feedback.policy.safetensors"
TORQUE_FILE = "torque.policy.safetensors"
POLICY_FILES = {"feedback_net": FEEDBACK_FILE, "torque_net": TORQUE_FILE}
CONFIG_SECTIONS = ("seed", "training_draw", "workers", "robot", "rest_teacher", "optimize_config", "optimize", "distill", "train_config",
                   "train", "evaluation", "domain", "real", "fast")
# Presets of pipeline.yaml merged over the rest before the command line's keys: ``real`` for a robot based
# on the `real` set, ``fast`` with --fast.
PRESETS = ("real", "fast")



def default_config_path() -> Path:
    return package_config_path("pipeline.yaml")


@dataclass(frozen=True)
class EvaluationConfig:
    betas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    rollouts: int = 10
    duration_s: float = 1.0
    policies: tuple[str, ...] = ("feedback_net", "torque_net", "ilqr")
    # The noise draws' seed; None: the pipeline's. Another one measures the same nets on draws no
    # choice was made on.
    seed: int | None = None

    def __post_init__(self) -> None:
        if not self.betas or any(not (b >= 0 and np.isfinite(b)) for b in self.betas):
            raise ValueError(f"evaluation.betas must be non-negative numbers, got {list(self.betas)}")
        if self.rollouts < 1 or not self.duration_s > 0:
            raise ValueError(f"evaluation needs rollouts >= 1 and duration_s > 0, got {self.rollouts}, {self.duration_s}")
        bad = set(self.policies) - {"feedback_net", "torque_net", "ilqr"}
        if bad:
            raise ValueError(f"evaluation.policies: unknown {sorted(bad)}; choose from feedback_net, torque_net, ilqr")


@dataclass
class PipelineConfig:
    """The resolved configuration: every stage's own config object, plus the raw mapping."""

    raw: dict[str, Any]
    seed: int
    workers: int
    robot: str  # hopper_common.robot parameter set every stage simulates
    optimize: dict[int, Any]  # x0 index -> hopper_learning.loop.optimize.OptimizeConfig, one per teacher
    distill: Any  # DistillRolloutConfig
    train: Any  # TrainConfig
    evaluation: EvaluationConfig

    @property
    def teacher_x0s(self) -> tuple[int, ...]:
        """The initial states an iLQR teacher is optimised from: the paper's two, and with
        ``rest_teacher`` ours standing at rest (its rollouts join the training data only)."""
        return tuple(sorted(self.optimize))

    @property
    def stages(self) -> tuple[str, ...]:
        """The stages this configuration runs, in order."""
        return tuple(s for s in STAGES if not s.startswith("ilqr_x0") or int(s[-1]) in self.optimize)

    def depends_on(self, stage: str) -> tuple[str, ...]:
        """The stages ``stage`` reads; for the data stage, only the teachers this configuration has
        (so a run without the rest teacher keeps the markers it had before the option existed)."""
        return tuple(d for d in DEPENDS_ON[stage] if d in self.stages)

    def stage_config(self, stage: str) -> dict[str, Any]:
        """What a stage's result depends on (its fingerprint is a hash of this)."""
        from hopper_sim.sim_config import FALL_HIP_HEIGHT_M

        # The robot key joins a fingerprint only when it is not sim: runs made before it existed
        # simulated sim and stay valid.
        if stage.startswith("ilqr_x0"):
            values = self.optimize[int(stage[-1])].to_dict()
            if values["simulator"]["robot"] == "sim":
                del values["simulator"]["robot"]
            if values["simulator"]["fall_height"] == FALL_HIP_HEIGHT_M:  # the line every earlier run had
                del values["simulator"]["fall_height"]
            if values["simulator"]["domain"] is None:  # and the samples' drawn robots when off
                del values["simulator"]["domain"]
            return values
        if stage == "data":
            values = self.distill.to_dict() | {"workers": None}  # the worker count does not change the data
            # terrain and domain join only when set: data recorded before they existed stay valid
            return {k: v for k, v in values.items()
                    if not (k == "robot" and self.robot == "sim") and not (k in ("terrain", "domain") and v is None)
                    and not (k == "optimised_steps_only" and not v)}
        if stage == "networks":
            values = self.train.to_dict()
            # ignored_inputs joins only when set: nets trained before it existed saw the whole state
            if not values["network"]["ignored_inputs"]:
                del values["network"]["ignored_inputs"]
            if values["floor_shift_fraction"] == 0.0:  # and the floor-shift augmentation when off
                del values["floor_shift_fraction"]
            if values["x0_repeats"] == [1, 1]:  # and the start weighting when every sample counts once
                del values["x0_repeats"]
            if values["x0_repeats_steps"] is None:  # and its window when the whole rollout
                del values["x0_repeats_steps"]
            if values["selection"].get("joint_damping") is None:  # and the validation robots when nominal only
                del values["selection"]["joint_damping"]
            for kind in ("torque_net", "feedback_net"):  # likewise the step-size schedule when constant
                if values[kind]["learning_rate_schedule"] == "constant":
                    del values[kind]["learning_rate_schedule"]
            return values
        if stage == "evaluation":
            e = self.evaluation
            return {"betas": list(e.betas), "rollouts": e.rollouts, "duration_s": e.duration_s,
                    "policies": list(e.policies), "seed": self.seed if e.seed is None else e.seed,
                    **({"robot": self.robot} if self.robot != "sim" else {})}
        raise KeyError(stage)


def load_pipeline_config(
    path: str | os.PathLike[str] | None = None,
    *,
    fast: bool = False,
    overrides: Mapping[str, Any] | None = None,
) -> PipelineConfig:
    """Read ``config/pipeline.yaml`` (or ``path``), merge ``fast`` when asked and ``overrides``."""
    from hopper_learning.distill.teacher_bags import DistillRolloutConfig
    from hopper_learning.distill.train_config import load_train_config
    from hopper_learning.loop.optimize import load_config

    path = Path(path) if path is not None else default_config_path()
    raw = read_yaml_mapping(path, "pipeline config")
    unknown = set(raw) - set(CONFIG_SECTIONS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; known: {list(CONFIG_SECTIONS)}")
    presets = {name: raw.pop(name, None) or {} for name in PRESETS}
    for name, section in presets.items():
        if not isinstance(section, Mapping) or set(section) - set(CONFIG_SECTIONS) - set(PRESETS):
            raise ValueError(f"{path}: section {name!r} must be a mapping of pipeline keys, got "
                             f"{sorted(section) if isinstance(section, Mapping) else section!r}")
    robot = str(merge(raw, overrides or {}).get("robot", "sim"))
    try:
        real_based = robot_parameters(robot).name == "real"
    except ValueError as err:
        raise ValueError(f"{path}: robot: {err}") from None
    if real_based:
        raw = merge(raw, presets["real"])
    if fast:
        raw = merge(raw, presets["fast"])
    raw = merge(raw, overrides or {})
    for section in ("optimize", "distill", "train", "evaluation"):
        if not isinstance(raw.get(section) or {}, Mapping):
            raise ValueError(f"{path}: section {section!r} must be a mapping")
    seed = _integer(raw.get("seed", 0), f"{path}: seed")
    workers = _integer(raw.get("workers", 2), f"{path}: workers")
    if workers < 1:
        raise ValueError(f"{path}: workers must be >= 1, got {workers}")
    robot = str(raw.get("robot", "sim"))
    try:
        robot_parameters(robot)
    except ValueError as err:
        raise ValueError(f"{path}: robot: {err}") from None
    draw = _integer(raw.get("training_draw", 0), f"{path}: training_draw")
    if draw < 0:
        raise ValueError(f"{path}: training_draw must be >= 0, got {draw}")
    rest_teacher = raw.get("rest_teacher", False)
    if not isinstance(rest_teacher, bool):
        raise ValueError(f"{path}: rest_teacher must be true or false, got {rest_teacher!r}")

    optimize_overrides = copy.deepcopy(raw.get("optimize") or {})
    optimize = {}
    for i in X0_INDICES + ((REST_INDEX,) if rest_teacher else ()):
        sections = merge(optimize_overrides, {"run": {"x0": i, "seed": seed}, "simulator": {"robot": robot}})
        # An explicit path: optimize.load_config's own default is missing from an installed package.
        optimize[i] = load_config(raw.get("optimize_config") or robot_optimize_config(robot), sections)
    sim = optimize[1].simulator
    distill_values = merge({"substep_s": sim.substep_s, "solver_iterations": sim.solver_iterations,
                                 "steps": optimize[1].run.trajectory_steps},
                                raw.get("distill") or {})
    distill_values.update(seed=seed, workers=workers, robot=robot)
    if raw.get("domain") is not None:  # the randomised dynamics of the rollouts (distill/domain.py)
        distill_values["domain"] = raw["domain"]
    distill = DistillRolloutConfig.from_mapping(distill_values, f"{path}: distill")
    base_train = load_train_config(raw.get("train_config"))
    train_values = merge(base_train.to_dict(), raw.get("train") or {})
    # Another draw trains other nets on the same teachers and data: the nets' seeds move by a stride
    # wider than any member count, so no two draws share a member.
    train_values.update(seed=seed + TRAINING_DRAW_STRIDE * draw, robot=robot)
    train = load_train_config(raw.get("train_config"), train_values)
    evaluation = from_mapping(EvaluationConfig, raw.get("evaluation") or {}, str(path), "evaluation")
    raw.update(seed=seed, workers=workers, robot=robot, rest_teacher=rest_teacher)
    return PipelineConfig(raw=raw, seed=seed, workers=workers, robot=robot, optimize=optimize, distill=distill,
                          train=train, evaluation=evaluation)


TRAINING_DRAW_STRIDE = 1000


def robot_optimize_config(robot: str) -> Path:
    """The packaged optimisation config for ``robot``: ``optimize_<robot>.yaml`` (merged over
    ``optimize.yaml``) where the package has one, else ``optimize.yaml``."""
    name = robot_parameters(robot).name  # a parameter file takes its base set's recipe
    if name != "sim":
        try:
            return package_config_path(f"optimize_{name}.yaml")
        except FileNotFoundError:
            pass
    return package_config_path("optimize.yaml")


def _integer(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{where} must be an integer, got {value!r}")
    return value


def resolved_config_dict(config: PipelineConfig) -> dict[str, Any]:
    """Every stage's full configuration, as written to ``OUT/pipeline.yaml``."""
    return {"seed": config.seed, "workers": config.workers, "robot": config.robot,
            "rest_teacher": REST_INDEX in config.optimize,
            "optimize": {f"x0{i}": config.optimize[i].to_dict() for i in config.teacher_x0s},
            "distill": config.distill.to_dict(), "train": config.train.to_dict(),
            "evaluation": config.stage_config("evaluation")}


def _fingerprint(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]
