"""The hopper's rollout format on top of rosbag2 bags: episodes of states, commands and policy terms.

A rollout bag holds one episode (the learning pipeline's unit of data; paper "Training procedure"):
``/hopper/state`` (T+1 HopperState), ``/hopper/command`` (T TorqueCommand, each stamped with the
stamp of the state it answers) and optionally ``/hopper/policy_output`` (T PolicyOutput with the
terms k, K, x_hat, u of ``eq:ilqr_policy``). :func:`write_rollout_bag` writes one,
:func:`read_rollout_bag` reads one back.

A bag recorded from the running stack (``ros2 run hopper_controller record``) is read with
:func:`read_rollout_episodes`, which cuts it into episodes (:mod:`hopper_common.bag.episodes`
says where and why).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from numpy.typing import NDArray

from .. import topics
from ..robot_claim import DEFAULT_ROBOT_ID
from ..state import ACTION_DIM, STATE_DIM, STATE_FIELDS
from .episodes import Rollout, RolloutRecording, episodes_from_contents
from .read import BagError, read_bag
from .write import BagWriter, typestore_with

HOPPER_STATE_TYPE = "hopper_msgs/msg/HopperState"
TORQUE_COMMAND_TYPE = "hopper_msgs/msg/TorqueCommand"
POLICY_OUTPUT_TYPE = "hopper_msgs/msg/PolicyOutput"
TERRAIN_TYPE = "hopper_msgs/msg/Terrain"

ROLLOUT_TOPIC_TYPES: Mapping[str, str] = {
    topics.STATE: HOPPER_STATE_TYPE,
    topics.COMMAND: TORQUE_COMMAND_TYPE,
    topics.POLICY_OUTPUT: POLICY_OUTPUT_TYPE,
}

# metadata.yaml custom_data key under which write_rollout_bag stores the caller's metadata (JSON).
ROLLOUT_METADATA_KEY = "hopper_rollout"
MSG_DIR_ENV = "HOPPER_MSGS_MSG_DIR"

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Types
# --------------------------------------------------------------------------------------------


def hopper_msg_dir(msg_dir: str | os.PathLike[str] | None = None) -> Path:
    """hopper_msgs' ``.msg`` directory: ``msg_dir``, else ``$HOPPER_MSGS_MSG_DIR``, else the ament index."""
    if msg_dir is not None:
        return Path(msg_dir)
    env = os.environ.get(MSG_DIR_ENV)
    if env:
        return Path(env)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError as exc:
        raise BagError("cannot locate hopper_msgs: ament_index_python is not importable "
                       f"(source the workspace, or pass msg_dir / set {MSG_DIR_ENV})") from exc
    try:
        return Path(get_package_share_directory("hopper_msgs")) / "msg"
    except PackageNotFoundError:
        raise BagError("hopper_msgs is not installed in the ament index (AMENT_PREFIX_PATH); build the "
                       f"workspace and source install/setup.bash, or pass msg_dir / set {MSG_DIR_ENV}") from None


def hopper_typestore(msg_dir: str | os.PathLike[str] | None = None) -> Any:
    """A rosbags typestore with ROS 2 Jazzy's types plus hopper_msgs (see :func:`hopper_msg_dir`)."""
    return typestore_with({"hopper_msgs": hopper_msg_dir(msg_dir)})


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _split_stamp(stamp_ns: int) -> tuple[int, int]:
    return stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000


def _as_array(name: str, value: Any, shape: tuple[int, ...]) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise BagError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise BagError(f"{name}[{', '.join(map(str, bad))}] is {arr[bad]} (non-finite)")
    return arr


def _policy_arrays(policy_terms: Mapping[str, Any], x: FloatArray, steps: int) -> dict[str, FloatArray]:
    unknown = set(policy_terms) - {"k", "K", "x_desired", "u_mean"}
    if unknown:
        raise BagError(f"unknown policy_terms {sorted(unknown)}")
    terms: dict[str, FloatArray] = {}
    for name, shape in (("k", (steps, ACTION_DIM)), ("K", (steps, ACTION_DIM, STATE_DIM)),
                        ("x_desired", (steps, STATE_DIM))):
        if name not in policy_terms:
            raise BagError(f"policy_terms lacks {name!r}")
        terms[name] = _as_array(name, policy_terms[name], shape)
    if policy_terms.get("u_mean") is not None:
        terms["u_mean"] = _as_array("u_mean", policy_terms["u_mean"], (steps, ACTION_DIM))
    else:  # eq:ilqr_policy
        terms["u_mean"] = terms["k"] + np.einsum("tij,tj->ti", terms["K"], x[:-1] - terms["x_desired"])
    return terms


def write_rollout_bag(
    path: str | os.PathLike[str],
    states: Any,
    commands: Any,
    stamps_ns: Any,
    *,
    policy_terms: Mapping[str, Any] | None = None,
    policy_name: str = "",
    foot_force: Any = None,
    metadata: Mapping[str, Any] | None = None,
    msg_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Write one episode as a rosbag2 bag; return its path.

    ``states`` (T+1, 7), ``commands`` (T, 2), ``stamps_ns`` (T+1,) strictly increasing ints.
    ``policy_terms`` holds ``k`` (T, 2), ``K`` (T, 2, 7), ``x_desired`` (T, 7) and optionally
    ``u_mean`` (T, 2; default k + K (x - x_desired), ``eq:ilqr_policy``). ``foot_force`` (T+1,) is
    written as NaN when not given. ``metadata`` (JSON-serializable) is kept in metadata.yaml.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or x.shape[1] != STATE_DIM or x.shape[0] < 2:
        raise BagError(f"{path}: states has shape {x.shape}, expected (T+1, {STATE_DIM}) with T >= 1")
    steps = x.shape[0] - 1
    try:
        x = _as_array("states", x, (steps + 1, STATE_DIM))
        u = _as_array("commands", commands, (steps, ACTION_DIM))
        terms = _policy_arrays(policy_terms, x, steps) if policy_terms is not None else {}
        force = (np.full(steps + 1, np.nan) if foot_force is None
                 else np.asarray(foot_force, dtype=float).reshape(-1))
        if force.shape != (steps + 1,):
            raise BagError(f"foot_force has shape {force.shape}, expected ({steps + 1},)")
    except BagError as exc:
        raise BagError(f"{path}: {exc}") from None
    stamps = np.asarray(stamps_ns)
    if stamps.shape != (steps + 1,) or not np.issubdtype(stamps.dtype, np.integer):
        raise BagError(f"{path}: stamps_ns must be ({steps + 1},) integers, got {stamps.shape} {stamps.dtype}")
    if np.any(stamps < 0) or np.any(np.diff(stamps) <= 0):
        raise BagError(f"{path}: stamps_ns must be non-negative and strictly increasing")
    contact = x[:, STATE_FIELDS.index("contact")]
    if not np.all((contact == 0.0) | (contact == 1.0)):
        bad = int(np.flatnonzero((contact != 0.0) & (contact != 1.0))[0])
        raise BagError(f"{path}: states[{bad}].contact is {contact[bad]}, expected 0 or 1")

    custom = {ROLLOUT_METADATA_KEY: json.dumps(dict(metadata or {}), sort_keys=True)}
    with BagWriter(path, typestore=hopper_typestore(msg_dir), custom_data=custom) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
        if terms:
            bag.add_topic(topics.POLICY_OUTPUT, POLICY_OUTPUT_TYPE)
        State = bag.message_class(HOPPER_STATE_TYPE)
        Command = bag.message_class(TORQUE_COMMAND_TYPE)
        Output = bag.message_class(POLICY_OUTPUT_TYPE)
        Header = bag.message_class("std_msgs/msg/Header")
        Time = bag.message_class("builtin_interfaces/msg/Time")
        for t in range(steps + 1):
            stamp = int(stamps[t])
            header = Header(stamp=Time(*_split_stamp(stamp)), frame_id="")
            s = x[t]
            bag.write(topics.STATE, State(
                header=header, h=s[0], h_dot=s[1], phi_h=s[2], phi_h_dot=s[3], phi_k=s[4],
                phi_k_dot=s[5], contact=bool(s[6] == 1.0), foot_force=float(force[t]), robot_id=DEFAULT_ROBOT_ID,
            ), stamp)
            if t == steps:
                break
            if terms:
                bag.write(topics.POLICY_OUTPUT, Output(
                    header=header, k=terms["k"][t].copy(), gains=terms["K"][t].reshape(-1).copy(),
                    x_desired=terms["x_desired"][t].copy(), u=terms["u_mean"][t].copy(),
                    policy=policy_name,
                ), stamp)
            bag.write(topics.COMMAND, Command(header=header, hip=u[t, 0], knee=u[t, 1]), stamp)
    return Path(path)


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def read_rollout_episodes(
    path: str | os.PathLike[str], *, allow_recovery: bool = True, min_steps: int = 1
) -> RolloutRecording:
    """Every episode of a rollout bag or of a recording of the running stack.

    Messages that belong to no episode (the recording started or stopped mid-stream, a message
    was lost) are dropped with their counts in ``warnings``; episodes shorter than ``min_steps``
    are dropped likewise. Raises :class:`BagError` for missing topics, wrong types, non-finite
    values, duplicate stamps and a bag without any complete step.
    """
    contents = read_bag(path, ROLLOUT_TOPIC_TYPES.keys(), allow_recovery=allow_recovery)
    try:
        for topic, expected in ROLLOUT_TOPIC_TYPES.items():
            actual = contents.topics.get(topic)
            if actual is None and topic != topics.POLICY_OUTPUT:
                raise BagError(f"{contents.path}: topic {topic} is missing (topics: {sorted(contents.topics)})")
            if actual is not None and actual != expected:
                raise BagError(f"{contents.path}: topic {topic} has type {actual}, expected {expected}")
        recording = episodes_from_contents(contents, min_steps=min_steps)
    except BagError as exc:
        if contents.recovered:  # say what was lost: it is usually why the rest is unusable
            raise BagError(f"{exc} [after recovery: {'; '.join(contents.warnings)}]") from None
        raise
    raw_meta = contents.custom_data.get(ROLLOUT_METADATA_KEY)
    if raw_meta:
        try:
            metadata = json.loads(raw_meta)
        except json.JSONDecodeError as exc:
            raise BagError(f"{contents.path}: custom_data {ROLLOUT_METADATA_KEY} is not JSON: {exc}") from None
        if not isinstance(metadata, dict):
            raise BagError(f"{contents.path}: custom_data {ROLLOUT_METADATA_KEY} is not a JSON object")
        for episode in recording.episodes:
            episode.metadata = dict(metadata)
    return recording


def read_rollout_bag(path: str | os.PathLike[str], *, allow_recovery: bool = True) -> Rollout:
    """Read the one episode of a bag written by :func:`write_rollout_bag` or recorded live.

    As :func:`read_rollout_episodes`, and a bag that holds more than one episode is refused
    (read it with :func:`read_rollout_episodes`).
    """
    recording = read_rollout_episodes(path, allow_recovery=allow_recovery)
    if len(recording.episodes) != 1:
        starts = ", ".join(f"{r.stamps_ns[0]} ns" for r in recording.episodes[:4])
        raise BagError(f"{recording.path}: holds {len(recording.episodes)} episodes (starting at {starts}"
                       f"{', ...' if len(recording.episodes) > 4 else ''}), expected one; read it with "
                       "read_rollout_episodes")
    return recording.episodes[0]


__all__ = [  # BagError re-exported: every rollout bag failure is one
    "BagError", "HOPPER_STATE_TYPE", "MSG_DIR_ENV", "POLICY_OUTPUT_TYPE", "ROLLOUT_METADATA_KEY", "ROLLOUT_TOPIC_TYPES",
    "Rollout", "RolloutRecording", "TERRAIN_TYPE", "TORQUE_COMMAND_TYPE", "hopper_msg_dir", "hopper_typestore",
    "read_rollout_bag", "read_rollout_episodes", "write_rollout_bag",
]
