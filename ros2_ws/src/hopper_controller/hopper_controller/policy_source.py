"""Which policy policy_node runs: the ``policy_kind`` / ``policy_file`` parameters to a policy.

Pure Python. Every problem is a :class:`PolicySourceError` naming the file and what is wrong, so
the node can stop at start-up with that message instead of running something unexpected.

- ``feedback_net`` (default): ``policy_file`` or, when empty, the bundled one for the node's
  ``robot``: ``share/hopper_controller/policies/default_feedback_<robot>.policy.safetensors`` where
  it exists (trained on that parameter set), else ``default_feedback.policy.safetensors`` (sim).
- ``torque_net``, ``tvlg``: ``policy_file`` is required. It may be a file or a folder (a learning
  run) holding exactly one ``*.policy.safetensors`` of that kind among its own files; subfolders
  are not searched (``policy_file:=/`` answers at once instead of reading the whole disk).
- ``pd_hop``: ``policy_file`` if given, else the built-in scripted hop for the robot.

A file trained for another robot parameter set is allowed (the paper runs simulation-trained
policies on the real robot), but reported: the controller clamps to the robot's limit anyway.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from hopper_common.policy.base import Policy
from hopper_common.policy.file import SUFFIX, PolicyFileError, policy_from_file, read_policy_file
from hopper_common.policy.kinds import POLICY_CLASSES
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.robot import is_parameter_file, robot_parameters

PACKAGE = "hopper_controller"
DEFAULT_FEEDBACK_POLICY = "default_feedback" + SUFFIX
POLICY_DIR = "policies"


class PolicySourceError(ValueError):
    """The configured policy cannot be run; the message says which file and why."""


@dataclass
class LoadedPolicy:
    policy: Policy
    path: Path | None  # None for the built-in pd_hop
    warnings: list[str] = field(default_factory=list)


def share_directory() -> Path:
    """``share/hopper_controller`` of the installed package (ament index)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(PACKAGE))
    except PackageNotFoundError:
        raise PolicySourceError(
            f"{PACKAGE} is not in the ament index (AMENT_PREFIX_PATH): build the workspace and "
            "source install/setup.bash, or set policy_file"
        ) from None


def bundled_policy_name(robot: str = "sim") -> str:
    """The bundled feedback policy's file name for a parameter set: ``default_feedback`` (sim),
    ``default_feedback_<robot>`` for another (trained on that set)."""
    name = robot_parameters(robot).name if is_parameter_file(robot) else robot  # a file: its base set's
    return DEFAULT_FEEDBACK_POLICY if name == "sim" else f"default_feedback_{name}{SUFFIX}"


def default_policy_path(share_dir: str | os.PathLike[str] | None = None, robot: str = "sim") -> Path:
    """The bundled feedback policy for ``robot``: its own where one is bundled, else the sim one."""
    base = Path(share_dir) if share_dir is not None else share_directory()
    own = base / POLICY_DIR / bundled_policy_name(robot)
    return own if own.is_file() else base / POLICY_DIR / DEFAULT_FEEDBACK_POLICY


def _file_in_folder(folder: Path, kind: str) -> Path:
    # One level only: a run folder holds its policies at the top (pipeline, optimize, train).
    candidates = sorted(p for p in folder.glob("*" + SUFFIX) if p.is_file())
    matching = []
    for candidate in candidates:
        try:
            if read_policy_file(candidate).kind == kind:
                matching.append(candidate)
        except PolicyFileError:
            continue
    if len(matching) == 1:
        return matching[0]
    if not matching:
        found = ", ".join(str(c.relative_to(folder)) for c in candidates) or "no policy files"
        raise PolicySourceError(
            f"{folder}: no readable {kind} policy file (*{SUFFIX}) in it, subfolders not searched ({found})")
    names = ", ".join(str(m.relative_to(folder)) for m in matching)
    raise PolicySourceError(f"{folder}: {len(matching)} {kind} policy files ({names}); set policy_file to one")


def load_configured_policy(
    kind: str,
    policy_file: str,
    robot: str,
    *,
    share_dir: str | os.PathLike[str] | None = None,
) -> LoadedPolicy:
    """The policy for the node's parameters, or :class:`PolicySourceError`."""
    if kind not in POLICY_CLASSES:
        raise PolicySourceError(f"policy_kind {kind!r} is not one of {sorted(POLICY_CLASSES)}")
    try:
        params = robot_parameters(robot)
    except ValueError as exc:
        raise PolicySourceError(str(exc)) from None
    if not policy_file:
        if kind == "pd_hop":
            policy = PdHopPolicy.for_robot(params)
            policy.name = "pd_hop:built-in"
            return LoadedPolicy(policy, None)
        if kind != "feedback_net":
            raise PolicySourceError(f"policy_kind {kind} needs policy_file (a *{SUFFIX} file or a run folder)")
        path = default_policy_path(share_dir, params.name)
        if not path.is_file():
            raise PolicySourceError(
                f"{path}: the bundled feedback policy is not installed (hopper_learning produces it; "
                f"copy it to {PACKAGE}/{POLICY_DIR}/ and rebuild), or set policy_file / policy_kind:=pd_hop"
            )
    else:
        path = Path(policy_file).expanduser()
        if path.is_dir():
            path = _file_in_folder(path, kind)
        elif not path.exists():
            raise PolicySourceError(f"{path}: no such policy file (policy_file parameter)")

    try:
        loaded = read_policy_file(path)
    except PolicyFileError as exc:
        raise PolicySourceError(str(exc)) from None
    if loaded.kind != kind:
        raise PolicySourceError(f"{path}: holds a {loaded.kind} policy, but policy_kind is {kind}")
    try:
        policy = policy_from_file(loaded)
    except PolicyFileError as exc:
        raise PolicySourceError(str(exc)) from None
    warnings = []
    if policy.robot != params.name:
        warnings.append(
            f"{path}: trained for robot parameter set {policy.robot!r}, running on {params.name!r}; "
            f"commands are clamped to {params.max_torque} N m"
        )
    return LoadedPolicy(policy, path, warnings)
