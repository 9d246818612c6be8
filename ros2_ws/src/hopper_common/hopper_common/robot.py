"""The robot's parameter sets, from the paper's table in ``fig:hopper_setup``.

Two sets are named in the paper: ``sim`` (the CAD model the policies were trained on) and ``real``
(the measured robot, with electronics and sensors). Every package takes its masses, lengths and
torque limits from here, never from its own copy.

A third kind of set is a parameter file (YAML, e.g. written by ``identify``): a named set as its
base with some values replaced, loaded wherever a set's name is accepted (:func:`robot_parameters`
takes a name or a file path)::

    robot:
      base: real
      joint_damping: [0.0102, 0.0097]   # hip, knee [N m s / rad]
      damping_source: "identified: identify --bags ..."
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping

import yaml

# Joint damping a robot of this build plausibly has [N m s / rad]: the paper's robot hopped with
# 0.675 N m, which this model allows only well below 0.05 (at 0.05 the damping takes the whole nominal
# limit at push-off speed). Randomisation ranges and the identification's sanity check use it.
PLAUSIBLE_JOINT_DAMPING = (0.005, 0.03)

# The robot's joint-angle safety limits [rad] (hip, knee), inside its mechanical stops (hip -1.0..2.8,
# knee -0.5..3.0): the driver latches safe mode when a command pushes a joint beyond them, so a policy
# that crosses one ends its run on the robot however well it hops in simulation.
HIP_LIMITS = (-0.8, 2.6)
KNEE_LIMITS = (-0.4, 3.1)


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters of the single-leg hopper.

    Angle convention used everywhere in the stack: the hip angle ``phi_h`` is measured from the
    downward vertical, the knee angle ``phi_k`` is the knee flexion, so the foot sits at height
    ``h - thigh_length * cos(phi_h) - shank_length * cos(phi_h - phi_k)`` below the hip.
    """

    name: str
    hip_mass: float  # kg, the base that slides on the rail (carries the hip motor)
    thigh_mass: float  # kg, upper leg
    shank_mass: float  # kg, lower leg with the point foot
    thigh_length: float  # m
    shank_length: float  # m
    max_torque: float  # N m, per joint
    joint_damping: tuple[float, float]  # N m s / rad (hip, knee), torque = -joint_damping[j] * joint rate
    contact_force_threshold: float  # N, foot normal force above which the contact flag c is 1
    # Where joint_damping comes from: "known" (the model's own value) or, for a robot whose damping
    # nobody measured, "unknown: ..." naming what stands in (the simulator's guess, an identified
    # file, a randomisation range).
    damping_source: str = "known"

    def __post_init__(self) -> None:
        damping = self.joint_damping
        if isinstance(damping, (int, float)):
            damping = (damping, damping)  # one value for both joints
        try:
            hip, knee = (float(v) for v in damping)
        except (TypeError, ValueError):
            raise ValueError(f"robot {self.name!r}: joint_damping must be one number or [hip, knee], not {self.joint_damping!r}") from None
        if not all(math.isfinite(v) and v >= 0.0 for v in (hip, knee)):
            raise ValueError(f"robot {self.name!r}: joint_damping must be finite and >= 0, not {[hip, knee]}")
        object.__setattr__(self, "joint_damping", (hip, knee))

    @property
    def damping_known(self) -> bool:
        return self.damping_source == "known"

    @property
    def leg_length(self) -> float:
        return self.thigh_length + self.shank_length

    @property
    def total_mass(self) -> float:
        return self.hip_mass + self.thigh_mass + self.shank_mass

    @property
    def nominal_torque_limit(self) -> float:
        """90 % of the maximum torque: the limit for nominal (noise-free) commands.

        The paper ("Handling torque limits") keeps the remaining 10 % for exploration noise so that
        sampled torques are rarely clipped, which would bias the fitted dynamics.
        """
        return 0.9 * self.max_torque

    def to_dict(self) -> dict[str, Any]:
        values = asdict(self)
        values["joint_damping"] = list(self.joint_damping)  # YAML- and JSON-plain
        return values

    def with_overrides(self, overrides: Mapping[str, Any]) -> "RobotParameters":
        unknown = set(overrides) - set(asdict(self))
        if unknown:
            raise ValueError(f"unknown robot parameter(s) {sorted(unknown)}; known: {sorted(asdict(self))}")
        return replace(self, **dict(overrides))


SIM = RobotParameters(
    name="sim",
    hip_mass=0.15,
    thigh_mass=0.1,
    shank_mass=0.01,
    thigh_length=0.1,
    shank_length=0.1,
    max_torque=1.3,
    joint_damping=(0.05, 0.05),
    contact_force_threshold=0.5,
)

REAL = RobotParameters(
    name="real",
    hip_mass=0.265,
    thigh_mass=0.145,
    shank_mass=0.025,
    thigh_length=0.1,
    shank_length=0.1,
    max_torque=0.675,
    joint_damping=(0.05, 0.05),
    contact_force_threshold=0.5,
    damping_source=(
        "unknown: the paper does not give it; this is the simulator's guess (the sim set's value). "
        f"A value comes from an identified parameter file (identify --out FILE, then robot FILE) or is "
        f"randomised over {list(PLAUSIBLE_JOINT_DAMPING)}"),
)

PARAMETER_SETS: dict[str, RobotParameters] = {SIM.name: SIM, REAL.name: REAL}
PARAMETER_FILE_SUFFIXES = (".yaml", ".yml")


def is_parameter_file(name: str) -> bool:
    """Whether ``name`` names a parameter file rather than a set."""
    return name not in PARAMETER_SETS and (Path(name).suffix in PARAMETER_FILE_SUFFIXES or "/" in name)


def robot_parameters(name: str) -> RobotParameters:
    """The parameter set called ``name`` (``sim`` or ``real``), or the one in the parameter file ``name``."""
    if name in PARAMETER_SETS:
        return PARAMETER_SETS[name]
    if is_parameter_file(name):
        return load_robot_file(name)
    raise ValueError(
        f"unknown robot parameter set {name!r}; choose one of {sorted(PARAMETER_SETS)} or a parameter file (*.yaml)"
    )


def load_robot_file(path: str | Path) -> RobotParameters:
    """The parameter set a YAML file describes (module docstring); ValueError naming the file and key."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as err:
        reason = " ".join(str(err).split())  # one line: YAML errors span several
        raise ValueError(f"robot parameter file {path}: cannot read it ({reason})") from None
    section = raw.get("robot") if isinstance(raw, dict) else None
    if not isinstance(section, dict):
        raise ValueError(f"robot parameter file {path}: needs a mapping 'robot' (with 'base' and the values it replaces)")
    values = dict(section)
    base = values.pop("base", None)
    if base not in PARAMETER_SETS:
        raise ValueError(f"robot parameter file {path}: robot.base must be one of {sorted(PARAMETER_SETS)}, not {base!r}")
    known = {f.name for f in fields(RobotParameters)} - {"name"}
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"robot parameter file {path}: unknown key(s) robot.{sorted(unknown)}; known: {sorted(known)}")
    for key, value in values.items():
        expected = str if key == "damping_source" else (float, int, list) if key == "joint_damping" else (float, int)
        if isinstance(value, bool) or not isinstance(value, expected):
            raise ValueError(f"robot parameter file {path}: robot.{key} has the wrong type ({value!r})")
    if "joint_damping" in values and "damping_source" not in values:
        values["damping_source"] = f"unknown: from the parameter file {path}"
    try:
        return PARAMETER_SETS[base].with_overrides(values)
    except ValueError as err:
        raise ValueError(f"robot parameter file {path}: {err}") from None


def robot_file_text(robot: RobotParameters, base: str, comment: str = "") -> str:
    """A parameter file (module docstring) holding what ``robot`` changes from the set ``base``."""
    reference = PARAMETER_SETS[base].to_dict()
    values = {k: v for k, v in robot.to_dict().items() if k != "name" and v != reference[k]}
    header = "".join(f"# {line}\n" for line in comment.splitlines())
    return header + yaml.safe_dump({"robot": {"base": base, **values}}, sort_keys=False)
