"""rosbag2-compatible bag I/O: a generic MCAP writer for recorders, and rollout bags for learning.

Writing goes through ``rosbags`` (a rosbag2 directory: ``metadata.yaml`` version 9 and one ``.mcap``
with the ``ros2`` profile, ``ros2msg`` schemas and ``cdr`` encoding), so ``ros2 bag info/play`` on a
real ROS 2 install read our bags. Reading goes through ``mcap`` + ``mcap-ros2-support`` rather than
rosbags' decoder, which rejects the trailing padding Fast-CDR leaves on messages recorded from DDS.

Bags survive a killed recorder: the writer closes an MCAP chunk (and flushes it to the OS) every
``chunk_duration_s`` of message time or ``chunk_bytes`` of data, and the reader streams the file
record by record, keeping every complete chunk of a file that ends without its summary and footer.

A rollout bag holds one episode (the learning pipeline's unit of data; paper "Training procedure"):
``/hopper/state`` (T+1 HopperState), ``/hopper/command`` (T TorqueCommand, each stamped with the
stamp of the state it answers) and optionally ``/hopper/policy_output`` (T PolicyOutput with the
terms k, K, x_hat, u of ``eq:ilqr_policy``).
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, BinaryIO, Iterable, Mapping, Sequence

import numpy as np
import yaml
from numpy.typing import NDArray

from . import topics
from .state import ACTION_DIM, STATE_DIM, STATE_FIELDS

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

ROSBAG2_VERSION = 9
MSG_DIR_ENV = "HOPPER_MSGS_MSG_DIR"

# rosbag2's spelling of an infinite QoS duration (what Jazzy writes for default publishers).
_INFINITE_SEC, _INFINITE_NSEC = 9223372036, 854775807
# CDR encapsulation identifiers (first two bytes of every serialized ROS 2 message).
_CDR_ENCAPSULATIONS = (b"\x00\x00", b"\x00\x01")  # CDR_BE, CDR_LE

FloatArray = NDArray[np.float64]


class BagError(Exception):
    """A bag cannot be written or read; the message names the bag and the problem."""


# --------------------------------------------------------------------------------------------
# Types
# --------------------------------------------------------------------------------------------


def _find_msg_dir(msg_dir: str | os.PathLike[str] | None) -> Path:
    if msg_dir is not None:
        return Path(msg_dir)
    env = os.environ.get(MSG_DIR_ENV)
    if env:
        return Path(env)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError as exc:
        raise BagError(
            "cannot locate hopper_msgs: ament_index_python is not importable "
            f"(source the workspace, or pass msg_dir / set {MSG_DIR_ENV})"
        ) from exc
    try:
        return Path(get_package_share_directory("hopper_msgs")) / "msg"
    except PackageNotFoundError:
        raise BagError(
            "hopper_msgs is not installed in the ament index (AMENT_PREFIX_PATH); build the "
            f"workspace and source install/setup.bash, or pass msg_dir / set {MSG_DIR_ENV}"
        ) from None


@lru_cache(maxsize=8)
def _typestore_for(msg_dir: Path) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    files = sorted(msg_dir.glob("*.msg"))
    if not files:
        raise BagError(f"no .msg files in {msg_dir} (expected the hopper_msgs interface definitions)")
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for file in files:
        try:
            types.update(get_types_from_msg(file.read_text(), f"hopper_msgs/msg/{file.stem}"))
        except Exception as exc:  # rosbags raises its own parse errors
            raise BagError(f"cannot parse message definition {file}: {exc}") from exc
    store.register(types)
    return store


def hopper_typestore(msg_dir: str | os.PathLike[str] | None = None) -> Any:
    """A rosbags typestore with ROS 2 Jazzy's types plus hopper_msgs.

    The .msg files come from ``msg_dir``, else ``$HOPPER_MSGS_MSG_DIR``, else the ament index
    (``share/hopper_msgs/msg``).
    """
    return _typestore_for(_find_msg_dir(msg_dir).resolve())


def _normalize_type_name(type_name: str) -> str:
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return type_name


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------

_QOS_ENUM_FIELDS = {"history": "QosHistory", "reliability": "QosReliability",
                    "durability": "QosDurability", "liveliness": "QosLiveliness"}


def make_qos(
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
) -> Any:
    """A rosbags ``Qos`` as rosbag2 records it (infinite deadline/lifespan, automatic liveliness).

    Values are rosbag2's lower-case names: reliability ``reliable``/``best_effort``, durability
    ``volatile``/``transient_local``, history ``keep_last``/``keep_all``.
    """
    from rosbags import interfaces as itf

    def enum(kind: str, value: str) -> Any:
        cls = getattr(itf, _QOS_ENUM_FIELDS[kind])
        try:
            return cls[value.upper()]
        except KeyError:
            names = sorted(m.name.lower() for m in cls)
            raise BagError(f"unknown QoS {kind} {value!r}; choose one of {names}") from None

    infinite = itf.QosTime(_INFINITE_SEC, _INFINITE_NSEC)
    return itf.Qos(
        history=enum("history", history),
        depth=int(depth),
        reliability=enum("reliability", reliability),
        durability=enum("durability", durability),
        deadline=infinite,
        lifespan=infinite,
        liveliness=itf.QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """Writes a rosbag2 directory (metadata.yaml v9 + MCAP) message by message.

    Usable from a recorder node: ``write`` takes the raw CDR bytes a ``raw=True`` rclpy
    subscription delivers (or a rosbags message object of the topic's type)::

        with BagWriter("runs/bag1") as bag:
            bag.add_topic(topics.STATE, "hopper_msgs/msg/HopperState")
            bag.write(topics.STATE, raw_bytes, stamp_ns)

    A chunk is closed and flushed to the OS whenever it spans ``chunk_duration_s`` of message time
    or holds ``chunk_bytes``, so a SIGKILLed recorder loses at most that much. ``custom_data``
    (str -> str) lands in metadata.yaml.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        chunk_duration_s: float = 1.0,
        chunk_bytes: int = 512 * 1024,
        custom_data: Mapping[str, str] | None = None,
        msg_dir: str | os.PathLike[str] | None = None,
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; a bag is never overwritten")
        if not chunk_duration_s > 0 or chunk_bytes <= 0:
            raise BagError(f"{self.path}: chunk_duration_s and chunk_bytes must be positive")
        self._typestore = hopper_typestore(msg_dir)
        self._chunk_duration_ns = int(chunk_duration_s * 1e9)
        self._chunk_bytes = int(chunk_bytes)
        self._writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            if not isinstance(value, str):
                raise BagError(f"{self.path}: custom_data[{key!r}] must be a str, got {type(value).__name__}")
            self._writer.set_custom_data(key, value)
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._chunk_first_stamp: int | None = None
        self._written = 0
        self._flushed = 0
        self._open = False
        self._closed = False
        self._writer_error = WriterError
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc}") from exc
        self._open = True

    # -- topics ------------------------------------------------------------------------------

    def add_topic(self, topic: str, type_name: str, qos: Any = None) -> None:
        """Declare ``topic`` with message type ``type_name`` (``pkg/msg/Name`` or ``pkg/Name``).

        ``qos`` is a rosbags ``Qos``, a mapping of :func:`make_qos` arguments, or None for a
        reliable, volatile, keep-last-10 publisher.
        """
        self._check_open()
        type_name = _normalize_type_name(type_name)
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic} was already added (as {self._types[topic]})")
        if type_name not in self._typestore.types:
            raise BagError(
                f"{self.path}: unknown message type {type_name!r} for topic {topic} "
                "(not in ROS 2 Jazzy's types nor hopper_msgs)"
            )
        if qos is None:
            qos = make_qos()
        elif isinstance(qos, Mapping):
            qos = make_qos(**qos)
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, typestore=self._typestore, offered_qos_profiles=[qos]
        )
        self._types[topic] = type_name

    @property
    def topics(self) -> dict[str, str]:
        """Declared topics and their types."""
        return dict(self._types)

    # -- messages ----------------------------------------------------------------------------

    def message_class(self, type_name: str) -> Any:
        """The rosbags message class of ``type_name``, to build messages for :meth:`write`."""
        return self._typestore.types[_normalize_type_name(type_name)]

    def write(self, topic: str, data: bytes | bytearray | memoryview | Any, stamp_ns: int) -> None:
        """Append one message received (or sent) at ``stamp_ns`` (ns since the epoch / sim start).

        ``data`` is either serialized CDR (what DDS carries, e.g. ``rclpy.serialization.
        serialize_message`` or a raw subscription) or a rosbags message object of the topic's type.
        """
        self._check_open()
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(f"{self.path}: topic {topic} was not added (known: {sorted(self._connections)})")
        if isinstance(stamp_ns, (bool, float)) or not isinstance(stamp_ns, (int, np.integer)) or stamp_ns < 0:
            raise BagError(f"{self.path}: stamp_ns for {topic} must be a non-negative int, got {stamp_ns!r}")
        stamp_ns = int(stamp_ns)
        if isinstance(data, (bytes, bytearray, memoryview)):
            raw = bytes(data)
            if len(raw) < 4 or raw[:2] not in _CDR_ENCAPSULATIONS:
                raise BagError(
                    f"{self.path}: data for {topic} is not serialized CDR "
                    f"(starts with {raw[:4]!r}, expected a CDR encapsulation header)"
                )
        else:
            expected = self._types[topic]
            actual = getattr(data, "__msgtype__", None)
            if actual != expected:
                raise BagError(
                    f"{self.path}: message for {topic} has type {actual or type(data).__name__}, "
                    f"topic type is {expected}; pass raw CDR bytes for rclpy messages"
                )
            raw = bytes(self._typestore.serialize_cdr(data, expected))
        self._writer.write(connection, stamp_ns, raw)
        self._written += 1
        self._maybe_close_chunk(stamp_ns)

    def _maybe_close_chunk(self, stamp_ns: int) -> None:
        # rosbags only closes a chunk at 1 MiB: close earlier so a kill loses little.
        storage = self._writer.storage
        if self._chunk_first_stamp is None:
            self._chunk_first_stamp = stamp_ns
        if (
            stamp_ns - self._chunk_first_stamp >= self._chunk_duration_ns
            or storage.chunk.bio.tell() >= self._chunk_bytes
        ):
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk and hand it to the OS (it survives a kill of this process)."""
        self._check_open()
        storage = self._writer.storage
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()
        self._chunk_first_stamp = None
        self._flushed = self._written

    # -- lifetime ----------------------------------------------------------------------------

    def _check_open(self) -> None:
        if not self._open or self._closed:
            raise BagError(f"{self.path}: bag is closed")

    def close(self) -> None:
        """Write the summary, the footer and metadata.yaml. Idempotent."""
        if self._closed or not self._open:
            return
        self._closed = True
        try:
            self._writer.close()
            self._flushed = self._written
        except Exception as exc:
            raise BagError(f"{self.path}: closing the bag failed: {exc}") from exc

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return self._written

    @property
    def flushed_message_count(self) -> int:
        """Messages in chunks already handed to the OS: what a kill of this process keeps."""
        return self._flushed

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        # Even after an error the bag is closed properly: what was written stays readable.
        self.close()


# --------------------------------------------------------------------------------------------
# Reading (generic)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BagMessage:
    """One decoded message: ``message`` has the ROS fields as attributes (mcap_ros2 objects)."""

    topic: str
    type_name: str
    log_time_ns: int
    message: Any


@dataclass
class BagContents:
    """Everything :func:`read_bag` found in a bag directory."""

    path: Path
    topics: dict[str, str]  # topic -> type, as found in the MCAP channels
    messages: list[BagMessage]  # in log-time order
    metadata: dict[str, Any] | None  # rosbag2_bagfile_information, None when metadata.yaml is missing
    custom_data: dict[str, str]
    recovered: bool = False  # True when part of the bag was unreadable and skipped
    warnings: list[str] = field(default_factory=list)

    def by_topic(self, topic: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == topic]


class _StrictFile:
    """A file whose short reads raise, so a record cut by truncation is never half-parsed."""

    def __init__(self, file: BinaryIO) -> None:
        self._file = file

    def read(self, size: int = -1) -> bytes:
        data = self._file.read(size)
        if size is not None and size >= 0 and len(data) != size:
            from mcap.exceptions import EndOfFile

            raise EndOfFile()
        return data


def _load_metadata(bag: Path) -> dict[str, Any]:
    meta_path = bag / "metadata.yaml"
    try:
        doc = yaml.safe_load(meta_path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagError(f"{bag}: metadata.yaml is unreadable: {exc}") from exc
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{bag}: metadata.yaml has no rosbag2_bagfile_information mapping")
    storage = info.get("storage_identifier")
    if storage != "mcap":
        raise BagError(f"{bag}: storage {storage!r} is not supported, only mcap")
    if not isinstance(info.get("relative_file_paths"), list) or not info["relative_file_paths"]:
        raise BagError(f"{bag}: metadata.yaml lists no relative_file_paths")
    if info.get("compression_mode"):
        raise BagError(f"{bag}: compressed bags ({info['compression_mode']}) are not supported")
    return info


def _read_mcap_file(
    file: Path,
    wanted: set[str] | None,
    out: list[BagMessage],
    channel_types: dict[str, str],
) -> str | None:
    """Append the decodable messages of ``file`` to ``out``; return why reading stopped early."""
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Channel, Footer, Header, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    size = file.stat().st_size
    with file.open("rb") as handle:
        reader = StreamReader(_StrictFile(handle), validate_crcs=True, record_size_limit=max(size, 1))
        saw_header = saw_footer = False
        try:
            for record in reader.records:
                if isinstance(record, Header):
                    saw_header = True
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    channel_types[record.topic] = schema.name if schema else ""
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise BagError(f"{file}: message on undeclared channel {record.channel_id}")
                    if wanted is not None and channel.topic not in wanted:
                        continue
                    decoder = decoders.get(channel.id)
                    if decoder is None:
                        schema = schemas.get(channel.schema_id)
                        decoder = factory.decoder_for(channel.message_encoding, schema)
                        if decoder is None:
                            raise BagError(
                                f"{file}: topic {channel.topic} has encoding {channel.message_encoding!r} / "
                                f"schema {schema.encoding if schema else None!r}; expected cdr / ros2msg"
                            )
                        decoders[channel.id] = decoder
                    try:
                        decoded = decoder(record.data)
                    except Exception as exc:
                        raise BagError(
                            f"{file}: cannot decode a {channel_types[channel.topic]} message on "
                            f"{channel.topic} at log time {record.log_time}: {exc}"
                        ) from exc
                    out.append(BagMessage(channel.topic, channel_types[channel.topic], record.log_time, decoded))
                elif isinstance(record, Footer):
                    saw_footer = True
        except (EndOfFile, McapError, ValueError, struct.error, UnicodeDecodeError, MemoryError) as exc:
            if not saw_header:
                raise BagError(f"{file}: not an MCAP file (no valid magic and header record)") from None
            if saw_footer:
                return f"{file.name}: the closing magic after the footer is damaged"
            what = type(exc).__name__ + (f" ({exc})" if str(exc) else "")
            return f"{file.name} is truncated or corrupt after its last complete chunk: {what}"
    return None


def read_bag(
    path: str | os.PathLike[str],
    topics_filter: Iterable[str] | None = None,
    *,
    allow_recovery: bool = True,
) -> BagContents:
    """Decode every message of a rosbag2 MCAP directory (or of one ``.mcap`` file).

    Works for bags written by :class:`BagWriter` and for bags recorded from DDS (Fast-CDR padding).
    A directory without metadata.yaml (a killed recorder) or an MCAP file cut short is read up to
    its last complete chunk when ``allow_recovery`` (``recovered`` is then True and ``warnings``
    say what was lost); otherwise it raises :class:`BagError`.
    """
    bag = Path(path)
    warnings: list[str] = []
    recovered = False
    metadata: dict[str, Any] | None = None
    if bag.is_file() and bag.suffix == ".mcap":
        files = [bag]
    elif bag.is_dir():
        if (bag / "metadata.yaml").exists():
            metadata = _load_metadata(bag)
            files = [bag / name for name in metadata["relative_file_paths"]]
            missing = [f.name for f in files if not f.is_file()]
            if missing:
                raise BagError(f"{bag}: metadata.yaml lists {missing}, which {'is' if len(missing) == 1 else 'are'} missing")
        else:
            files = sorted(bag.glob("*.mcap"))
            if not files:
                raise BagError(f"{bag}: not a bag: no metadata.yaml and no .mcap file")
            problem = f"{bag}: metadata.yaml is missing (recorder killed before closing?)"
            if not allow_recovery:
                raise BagError(problem)
            warnings.append(problem)
            recovered = True
    elif not bag.exists():
        raise BagError(f"{bag}: no such bag")
    else:
        raise BagError(f"{bag}: not a bag directory nor an .mcap file")

    wanted = set(topics_filter) if topics_filter is not None else None
    messages: list[BagMessage] = []
    channel_types: dict[str, str] = {}
    for file in files:
        before = len(messages)
        problem = _read_mcap_file(file, wanted, messages, channel_types)
        if problem is not None:
            message = f"{bag}: {problem}; recovered {len(messages) - before} messages from it"
            if not allow_recovery:
                raise BagError(message)
            warnings.append(message)
            recovered = True

    if metadata is not None and not recovered:
        expected = {
            t["topic_metadata"]["name"]: int(t["message_count"])
            for t in metadata.get("topics_with_message_count") or []
        }
        counts: dict[str, int] = {}
        for m in messages:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        for topic, count in expected.items():
            if (wanted is None or topic in wanted) and counts.get(topic, 0) != count:
                raise BagError(
                    f"{bag}: metadata.yaml counts {count} messages on {topic}, the MCAP holds {counts.get(topic, 0)}"
                )

    messages.sort(key=lambda m: m.log_time_ns)  # stable: keeps write order at equal times
    custom = dict((metadata or {}).get("custom_data") or {})
    return BagContents(bag, channel_types, messages, metadata, custom, recovered, warnings)


# --------------------------------------------------------------------------------------------
# Rollout bags
# --------------------------------------------------------------------------------------------


@dataclass
class Rollout:
    """One episode read from a rollout bag; arrays follow ``hopper_common.state`` order.

    ``states[t]`` is answered by ``commands[t]`` (and the policy terms at t); ``states[T]`` is the
    state the last command led to. The policy arrays are None when the bag has no policy output.
    """

    path: Path
    states: FloatArray  # (T+1, 7)
    commands: FloatArray  # (T, 2) the applied torques (hip, knee)
    stamps_ns: NDArray[np.int64]  # (T+1,) header stamps of the states
    foot_force: FloatArray  # (T+1,) measured foot normal force [N] (NaN if not measured)
    k: FloatArray | None = None  # (T, 2)
    K: FloatArray | None = None  # (T, 2, 7)
    x_desired: FloatArray | None = None  # (T, 7)
    u_mean: FloatArray | None = None  # (T, 2)
    policy: str | None = None  # PolicyOutput.policy of the first step
    metadata: dict[str, Any] = field(default_factory=dict)
    recovered: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def num_steps(self) -> int:
        return int(self.commands.shape[0])

    @property
    def has_policy_terms(self) -> bool:
        return self.k is not None


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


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
        terms: dict[str, FloatArray] = {}
        if policy_terms is not None:
            unknown = set(policy_terms) - {"k", "K", "x_desired", "u_mean"}
            if unknown:
                raise BagError(f"unknown policy_terms {sorted(unknown)}")
            for name, shape in (("k", (steps, ACTION_DIM)), ("K", (steps, ACTION_DIM, STATE_DIM)),
                                ("x_desired", (steps, STATE_DIM))):
                if name not in policy_terms:
                    raise BagError(f"policy_terms lacks {name!r}")
                terms[name] = _as_array(name, policy_terms[name], shape)
            if policy_terms.get("u_mean") is not None:
                terms["u_mean"] = _as_array("u_mean", policy_terms["u_mean"], (steps, ACTION_DIM))
            else:
                dx = x[:-1] - terms["x_desired"]
                terms["u_mean"] = terms["k"] + np.einsum("tij,tj->ti", terms["K"], dx)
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
    with BagWriter(path, custom_data=custom, msg_dir=msg_dir) as bag:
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
                phi_k_dot=s[5], contact=bool(s[6] == 1.0), foot_force=float(force[t]),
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


def _index_by_stamp(bag: Path, messages: Sequence[BagMessage], what: str) -> dict[int, Any]:
    index: dict[int, Any] = {}
    for m in messages:
        stamp = _stamp_ns(m.message)
        if stamp in index:
            raise BagError(f"{bag}: two {what} messages carry header stamp {stamp} ns")
        index[stamp] = m.message
    return index


def read_rollout_bag(path: str | os.PathLike[str], *, allow_recovery: bool = True) -> Rollout:
    """Read one episode written by :func:`write_rollout_bag` or recorded from the live topics.

    Commands and policy outputs are matched to states by header stamp. In a complete bag every
    state but the last has a command; a recovered (truncated) bag is cut to its longest prefix of
    commanded states plus the next state. Raises :class:`BagError` for missing topics, wrong
    types, non-finite states, gaps and count mismatches.
    """
    contents = read_bag(path, ROLLOUT_TOPIC_TYPES.keys(), allow_recovery=allow_recovery)
    try:
        return _rollout_from_contents(contents)
    except BagError as exc:
        if contents.recovered:  # say what was lost: it is usually why the rest is unusable
            raise BagError(f"{exc} [after recovery: {'; '.join(contents.warnings)}]") from None
        raise


def _rollout_from_contents(contents: BagContents) -> Rollout:
    bag = contents.path
    warnings = list(contents.warnings)
    for topic, expected in ROLLOUT_TOPIC_TYPES.items():
        actual = contents.topics.get(topic)
        if actual is None and topic != topics.POLICY_OUTPUT:
            raise BagError(f"{bag}: topic {topic} is missing (topics: {sorted(contents.topics)})")
        if actual is not None and actual != expected:
            raise BagError(f"{bag}: topic {topic} has type {actual}, expected {expected}")

    states_by_stamp = _index_by_stamp(bag, contents.by_topic(topics.STATE), topics.STATE)
    commands = _index_by_stamp(bag, contents.by_topic(topics.COMMAND), topics.COMMAND)
    outputs = _index_by_stamp(bag, contents.by_topic(topics.POLICY_OUTPUT), topics.POLICY_OUTPUT)
    has_terms = bool(outputs)
    stamps = sorted(states_by_stamp)

    for what, index in ((topics.COMMAND, commands), (topics.POLICY_OUTPUT, outputs)):
        orphans = sorted(set(index) - set(states_by_stamp))
        if orphans:
            raise BagError(
                f"{bag}: {len(orphans)} {what} message(s) answer no recorded state "
                f"(first header stamp {orphans[0]} ns)"
            )

    answered = [s in commands for s in stamps]
    steps = 0
    while steps < len(stamps) and answered[steps]:
        steps += 1
    later = [i for i in range(steps, len(stamps)) if answered[i]]
    if later:
        raise BagError(
            f"{bag}: state {steps} (stamp {stamps[steps]} ns) has no command but state {later[0]} has "
            f"({len(stamps)} states, {len(commands)} commands)"
        )
    # A live recording answers its last state too; that command's outcome was never recorded.
    last_answered = steps == len(stamps)
    if last_answered:
        steps -= 1
    if steps < 1:
        raise BagError(f"{bag}: no complete step ({len(stamps)} states, {len(commands)} commands)")
    if len(stamps) != steps + 1 or len(commands) != steps + int(last_answered):
        problem = (f"{bag}: states/commands count mismatch: {len(stamps)} states and {len(commands)} "
                   f"commands, expected T+1 states for T commands")
        if not contents.recovered:
            raise BagError(problem)
        warnings.append(problem + f"; kept the first {steps} steps")
    if has_terms:
        missing = [i for i in range(steps) if stamps[i] not in outputs]
        if missing:
            raise BagError(
                f"{bag}: state {missing[0]} (stamp {stamps[missing[0]]} ns) has a command but no "
                f"{topics.POLICY_OUTPUT} ({len(missing)} missing)"
            )

    kept = [states_by_stamp[s] for s in stamps[: steps + 1]]
    x = np.array([[m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot, float(bool(m.contact))]
                  for m in kept], dtype=float)
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        i, j = bad[0]
        raise BagError(f"{bag}: state {i} (stamp {stamps[i]} ns) has {STATE_FIELDS[j]} = {x[i, j]}")
    u = np.array([[commands[s].hip, commands[s].knee] for s in stamps[:steps]], dtype=float)
    bad = np.argwhere(~np.isfinite(u))
    if bad.size:
        i, j = bad[0]
        raise BagError(f"{bag}: command {i} (stamp {stamps[i]} ns) has a non-finite torque {u[i, j]}")

    rollout = Rollout(
        path=bag,
        states=x,
        commands=u,
        stamps_ns=np.asarray(stamps[: steps + 1], dtype=np.int64),
        foot_force=np.array([m.foot_force for m in kept], dtype=float),
        recovered=contents.recovered,
        warnings=warnings,
    )
    if has_terms:
        out = [outputs[s] for s in stamps[:steps]]
        rollout.k = np.array([o.k for o in out], dtype=float).reshape(steps, ACTION_DIM)
        rollout.K = np.array([o.gains for o in out], dtype=float).reshape(steps, ACTION_DIM, STATE_DIM)
        rollout.x_desired = np.array([o.x_desired for o in out], dtype=float).reshape(steps, STATE_DIM)
        rollout.u_mean = np.array([o.u for o in out], dtype=float).reshape(steps, ACTION_DIM)
        rollout.policy = out[0].policy
        for name in ("k", "K", "x_desired", "u_mean"):
            arr = getattr(rollout, name)
            if not np.all(np.isfinite(arr)):
                i = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise BagError(f"{bag}: policy output {i} (stamp {stamps[i]} ns) has a non-finite {name}")
    raw_meta = contents.custom_data.get(ROLLOUT_METADATA_KEY)
    if raw_meta:
        try:
            rollout.metadata = json.loads(raw_meta)
        except json.JSONDecodeError as exc:
            raise BagError(f"{bag}: custom_data {ROLLOUT_METADATA_KEY} is not JSON: {exc}") from exc
    return rollout


__all__ = [
    "BagContents", "BagError", "BagMessage", "BagWriter", "HOPPER_STATE_TYPE", "POLICY_OUTPUT_TYPE",
    "ROLLOUT_METADATA_KEY", "ROLLOUT_TOPIC_TYPES", "Rollout", "TERRAIN_TYPE", "TORQUE_COMMAND_TYPE",
    "hopper_typestore", "make_qos", "read_bag", "read_rollout_bag", "write_rollout_bag",
]
