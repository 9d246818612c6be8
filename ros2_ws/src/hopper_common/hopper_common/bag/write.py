"""Writing rosbag2 bags (metadata.yaml version 9 + one MCAP file), for any message types.

``rosbags`` writes the rosbag2 side (metadata.yaml, QoS in Jazzy's format, type hashes, the
``ros2msg`` schemas) so ``ros2 bag info/play`` on a real ROS 2 install read our bags; the MCAP file
itself goes through the ``mcap`` library, plugged into rosbags as its storage, because rosbags
writes every chunk CRC as 0 and a flipped bit in message data would then read back silently.
With the ``mcap`` writer every chunk carries the CRC32 of its records, DataEnd the CRC of the data
section and the Footer the CRC of the summary; :mod:`hopper_common.bag.read` checks them.

Bags survive a killed recorder: :class:`BagWriter` closes an MCAP chunk (and flushes it to the OS)
every ``chunk_duration_s`` of message time or ``chunk_bytes`` of data.
"""

from __future__ import annotations

import os
import weakref
from functools import lru_cache
from importlib.metadata import version
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .read import BagError

ROSBAG2_VERSION = 9

# rosbag2's spelling of an infinite QoS duration (what Jazzy writes for default publishers).
_INFINITE_SEC, _INFINITE_NSEC = 9223372036, 854775807
# CDR encapsulation identifiers (first two bytes of every serialized ROS 2 message).
_CDR_ENCAPSULATIONS = (b"\x00\x00", b"\x00\x01")  # CDR_BE, CDR_LE
# An MCAP Message record around its data: opcode, length, channel, sequence, log and publish time.
_MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8
_QOS_ENUM_FIELDS = {"history": "QosHistory", "reliability": "QosReliability",
                    "durability": "QosDurability", "liveliness": "QosLiveliness"}


# --------------------------------------------------------------------------------------------
# Types and QoS
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=8)
def _typestore_for(msg_dirs: tuple[tuple[str, Path], ...]) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for package, msg_dir in msg_dirs:
        files = sorted(msg_dir.glob("*.msg"))
        if not files:
            raise BagError(f"no .msg files in {msg_dir} (expected the {package} interface definitions)")
        for file in files:
            try:
                types.update(get_types_from_msg(file.read_text(), f"{package}/msg/{file.stem}"))
            except Exception as exc:  # rosbags raises its own parse errors
                raise BagError(f"cannot parse message definition {file}: {exc}") from exc
    store.register(types)
    return store


# Per typestore: type name -> (message definition, RIHS01 hash). Writing a bag asks for them per
# topic, and rosbags derives both from the type tree each time (~0.2 ms a type, for every bag of an
# optimisation's hundreds); a registered type never changes (register refuses a different
# definition), so the first answer stays right for the store's lifetime.
_TYPE_DESCRIPTIONS: "weakref.WeakKeyDictionary[Any, dict[str, tuple[str, str]]]" = weakref.WeakKeyDictionary()


def _type_description(typestore: Any, type_name: str) -> tuple[str, str]:
    """(ros2msg definition, RIHS01 hash) of ``type_name``, what rosbags' add_connection would compute."""
    known = _TYPE_DESCRIPTIONS.setdefault(typestore, {})
    if type_name not in known:
        msgdef, _ = typestore.generate_msgdef(type_name, ros_version=2)
        known[type_name] = (msgdef, typestore.hash_rihs01(type_name))
    return known[type_name]


def typestore_with(msg_dirs: Mapping[str, str | os.PathLike[str]]) -> Any:
    """A rosbags typestore with ROS 2 Jazzy's types plus each ``package``'s ``.msg`` files."""
    key = tuple(sorted((package, Path(d).resolve()) for package, d in msg_dirs.items()))
    return _typestore_for(key)


def normalize_type_name(type_name: str) -> str:
    """``pkg/msg/Name`` for ``pkg/Name`` (ROS 1 / ros2cli short form); other names unchanged."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return type_name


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


# --------------------------------------------------------------------------------------------
# The MCAP storage (rosbags' StorageWriter protocol, written by the mcap library)
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _mcap_library() -> str:
    """The Header's library string; importlib.metadata scans the installed distributions on every
    call (~0.5 ms, once per bag otherwise)."""
    return f"hopper_common, mcap-python {version('mcap')}"


class _CheckedMcapStorage:
    """One ``<bag>/<bag>.mcap`` with chunk, data-section and summary CRCs (``ros2`` profile)."""

    def __init__(self, path: Path, compression: Any) -> None:
        from mcap.writer import CompressionType, Writer

        del compression  # BagWriter never asks rosbags for compression
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        # BagWriter decides when a chunk closes (so it knows what reached the OS): never mcap itself.
        self._mcap = Writer(self._file, chunk_size=2**62, compression=CompressionType.NONE,
                            enable_crcs=True, enable_data_crcs=True)
        self._mcap.start(profile="ros2", library=_mcap_library())
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}  # rosbags connection id -> MCAP channel id

    def add_msgtype(self, connection: Any) -> None:
        from rosbags.interfaces import MessageDefinitionFormat

        encoding = "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl"
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode())

    def add_connection(self, connection: Any, offered_qos_profiles: str) -> None:
        self._channels[connection.id] = self._mcap.register_channel(
            connection.topic, connection.ext.serialization_format, self._schemas[connection.msgtype],
            {"offered_qos_profiles": offered_qos_profiles})

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        self._mcap.add_message(self._channels[connection.id], log_time=timestamp, data=bytes(data),
                               publish_time=timestamp)

    def flush(self) -> None:
        self._mcap.flush()
        self._file.flush()

    def close(self, version: int, metadata: str) -> None:
        del version  # rosbag2's MCAP plugin stores it inside the serialized metadata
        self._mcap.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._file.close()

    def abort(self) -> None:
        try:
            self._file.close()
        except OSError:
            pass  # the buffered rest of a chunk the disk refused; the descriptor is closed all the same


# --------------------------------------------------------------------------------------------
# The writer
# --------------------------------------------------------------------------------------------


class BagWriter:
    """Writes a rosbag2 directory (metadata.yaml v9 + MCAP) message by message.

    Usable from a recorder node: ``write`` takes the raw CDR bytes a ``raw=True`` rclpy
    subscription delivers (or a rosbags message object of the topic's type)::

        with BagWriter("runs/bag1", typestore=store) as bag:
            bag.add_topic("/chatter", "std_msgs/msg/String")
            bag.write("/chatter", raw_bytes, stamp_ns)

    ``typestore`` (rosbags; default: ROS 2 Jazzy's types, see :func:`typestore_with`) knows the
    message types. A chunk is closed and flushed to the OS whenever it spans ``chunk_duration_s``
    of message time or holds ``chunk_bytes``, so a SIGKILLed recorder loses at most that much.
    ``custom_data`` (str -> str) lands in metadata.yaml.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        typestore: Any = None,
        chunk_duration_s: float = 1.0,
        chunk_bytes: int = 512 * 1024,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; a bag is never overwritten")
        if not chunk_duration_s > 0 or chunk_bytes <= 0:
            raise BagError(f"{self.path}: chunk_duration_s and chunk_bytes must be positive")
        self._typestore = typestore if typestore is not None else typestore_with({})
        self._chunk_duration_ns = int(chunk_duration_s * 1e9)
        self._chunk_bytes = int(chunk_bytes)
        self._writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        # rosbags' extension point: its rosbag2 side, our CRC-writing MCAP storage.
        self._writer.STORAGE_PLUGINS = {StoragePlugin.MCAP: _CheckedMcapStorage}
        for key, value in (custom_data or {}).items():
            if not isinstance(value, str):
                raise BagError(f"{self.path}: custom_data[{key!r}] must be a str, got {type(value).__name__}")
            self._writer.set_custom_data(key, value)
        self._connections: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._chunk_first_stamp: int | None = None
        self._chunk_pending_bytes = 0
        self._written = 0
        self._flushed = 0
        self._open = False
        self._closed = False
        try:
            self._writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.path}: cannot create bag: {exc}") from exc
        self._open = True

    # -- topics ------------------------------------------------------------------------------

    def add_topic(self, topic: str, type_name: str, qos: Any = None) -> None:
        """Declare ``topic`` with message type ``type_name`` (``pkg/msg/Name`` or ``pkg/Name``).

        ``qos`` is a rosbags ``Qos``, a mapping of :func:`make_qos` arguments, or None for a
        reliable, volatile, keep-last-10 publisher.
        """
        self._check_open()
        type_name = normalize_type_name(type_name)
        if topic in self._connections:
            raise BagError(f"{self.path}: topic {topic} was already added (as {self._types[topic]})")
        if type_name not in self._typestore.types:
            raise BagError(f"{self.path}: unknown message type {type_name!r} for topic {topic} "
                           "(not in the typestore: ROS 2 Jazzy's types and the registered packages)")
        if qos is None:
            qos = make_qos()
        elif isinstance(qos, Mapping):
            qos = make_qos(**qos)
        msgdef, rihs01 = _type_description(self._typestore, type_name)
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, msgdef=msgdef, rihs01=rihs01, offered_qos_profiles=[qos])
        self._types[topic] = type_name

    @property
    def topics(self) -> dict[str, str]:
        """Declared topics and their types."""
        return dict(self._types)

    # -- messages ----------------------------------------------------------------------------

    def message_class(self, type_name: str) -> Any:
        """The rosbags message class of ``type_name``, to build messages for :meth:`write`."""
        return self._typestore.types[normalize_type_name(type_name)]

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
                raise BagError(f"{self.path}: data for {topic} is not serialized CDR "
                               f"(starts with {raw[:4]!r}, expected a CDR encapsulation header)")
        else:
            expected = self._types[topic]
            actual = getattr(data, "__msgtype__", None)
            if actual != expected:
                raise BagError(f"{self.path}: message for {topic} has type {actual or type(data).__name__}, "
                               f"topic type is {expected}; pass raw CDR bytes for rclpy messages")
            raw = bytes(self._typestore.serialize_cdr(data, expected))
        self._writer.write(connection, stamp_ns, raw)
        self._written += 1
        self._chunk_pending_bytes += len(raw) + _MESSAGE_RECORD_OVERHEAD
        if self._chunk_first_stamp is None:
            self._chunk_first_stamp = stamp_ns
        if (stamp_ns - self._chunk_first_stamp >= self._chunk_duration_ns
                or self._chunk_pending_bytes >= self._chunk_bytes):
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk and hand it to the OS (it survives a kill of this process)."""
        self._check_open()
        self._writer.storage.flush()
        self._chunk_first_stamp = None
        self._chunk_pending_bytes = 0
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

    def abort(self) -> None:
        """Give the bag up after a write the disk refused: close its file without the summary and
        metadata.yaml (which would not fit either). The chunks flushed before stay readable."""
        if self._closed or not self._open:
            return
        self._closed = True
        self._writer.storage.abort()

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


__all__ = ["BagWriter", "ROSBAG2_VERSION", "make_qos", "normalize_type_name", "typestore_with"]
