"""Reading rosbag2 bags (metadata.yaml + MCAP), for any message types, with their CRCs checked.

Reading goes through ``mcap`` + ``mcap-ros2-support`` rather than rosbags' decoder, which rejects
the trailing padding Fast-CDR leaves on messages recorded from DDS. The file is streamed record by
record, so a file that ends without its summary and footer (a killed recorder) keeps every complete
chunk.

Integrity: every chunk's CRC32 is checked before any of its records is parsed. A chunk that fails
it is dropped and named in the warnings (its number, log-time range and byte offset), never
decoded: a flipped bit in message data must not become a plausible number. Dropping rather than
refusing the whole bag keeps a long recording usable after one bad sector; readers of episodes see
the hole as missing messages (see :mod:`hopper_common.bag.rollout`). ``allow_recovery=False``
refuses any damaged bag instead. The data-section CRC (DataEnd) and the summary CRC (Footer) are
checked too. Chunks written with a CRC of 0 (bags from before CRCs were written) cannot be
checked: that is said in a warning.

Every failure is a :class:`BagError` naming the file and the problem.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, BinaryIO, Callable, Iterable

import yaml


class BagError(Exception):
    """A bag cannot be written or read; the message names the bag and the problem."""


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


@dataclass
class BagSummary:
    """What the MCAP file(s) of a bag hold, counted from the data itself (``ros2 bag info``)."""

    path: Path
    files: list[Path]
    topics: dict[str, str]  # topic -> type
    serialization: dict[str, str]  # topic -> message encoding
    counts: dict[str, int]  # topic -> messages
    start_ns: int | None
    end_ns: int | None
    metadata: dict[str, Any] | None
    damaged: list[str] = field(default_factory=list)  # what is unreadable (its data is not counted)
    notes: list[str] = field(default_factory=list)  # e.g. chunks without CRCs

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


# --------------------------------------------------------------------------------------------
# metadata.yaml
# --------------------------------------------------------------------------------------------


# libyaml's safe loader where PyYAML has it: the same documents, parsed in C (a 1-s rollout bag read
# 47 -> 40 ms, median of 3 x 30 bags at load 7 on the 2-core Xeon).
_SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _load_metadata(bag: Path) -> dict[str, Any]:
    meta_path = bag / "metadata.yaml"
    try:
        doc = yaml.load(meta_path.read_text(), Loader=_SAFE_LOADER)  # noqa: S506 - a safe loader
    except (OSError, UnicodeDecodeError, yaml.YAMLError, ValueError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BagError(f"{bag}: metadata.yaml is unreadable: {first}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{bag}: metadata.yaml has no rosbag2_bagfile_information mapping")
    storage = info.get("storage_identifier")
    if storage != "mcap":
        raise BagError(f"{bag}: storage {storage!r} is not supported, only mcap")
    files = info.get("relative_file_paths")
    if not isinstance(files, list) or not files or not all(isinstance(f, str) and f for f in files):
        raise BagError(f"{bag}: metadata.yaml lists no relative_file_paths (a list of file names)")
    if any(Path(f).is_absolute() or ".." in Path(f).parts for f in files):
        raise BagError(f"{bag}: metadata.yaml's relative_file_paths {files} leave the bag directory")
    if info.get("compression_mode"):
        raise BagError(f"{bag}: compressed bags ({info['compression_mode']!r}) are not supported")
    custom = info.get("custom_data")
    if custom is not None and not (isinstance(custom, dict) and all(isinstance(v, str) for v in custom.values())):
        raise BagError(f"{bag}: metadata.yaml's custom_data is not a mapping of strings")
    return info


def _metadata_counts(bag: Path, info: dict[str, Any]) -> dict[str, int]:
    entries = info.get("topics_with_message_count") or []
    counts: dict[str, int] = {}
    try:
        for entry in entries:
            name, count = entry["topic_metadata"]["name"], entry["message_count"]
            if not isinstance(name, str) or isinstance(count, bool) or not isinstance(count, int) or count < 0:
                raise TypeError
            counts[name] = count
    except (TypeError, KeyError):
        raise BagError(f"{bag}: metadata.yaml's topics_with_message_count is malformed") from None
    return counts


def _bag_files(bag: Path, allow_recovery: bool, warnings: list[str]) -> tuple[list[Path], dict[str, Any] | None]:
    """The MCAP files of ``bag`` and its metadata (None if missing: a killed recorder)."""
    if bag.is_file() and bag.suffix == ".mcap":
        return [bag], None
    if not bag.exists():
        raise BagError(f"{bag}: no such bag")
    if not bag.is_dir():
        raise BagError(f"{bag}: not a bag directory nor an .mcap file")
    if (bag / "metadata.yaml").exists():
        metadata = _load_metadata(bag)
        files = [bag / name for name in metadata["relative_file_paths"]]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{bag}: metadata.yaml lists {missing}, which {'is' if len(missing) == 1 else 'are'} missing")
        return files, metadata
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise BagError(f"{bag}: not a bag: no metadata.yaml and no .mcap file")
    problem = f"{bag}: metadata.yaml is missing (recorder killed before closing?)"
    if not allow_recovery:
        raise BagError(problem)
    warnings.append(problem)
    return files, None


# --------------------------------------------------------------------------------------------
# MCAP records
# --------------------------------------------------------------------------------------------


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


@dataclass
class _FileScan:
    damaged: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


_DATA_END_RECORD_SIZE = 1 + 8 + 4  # opcode, length, data_section_crc


def _describe(exc: BaseException) -> str:
    text = str(exc).splitlines()[0] if str(exc) else ""
    return type(exc).__name__ + (f" ({text})" if text else "")


def _crc_of_prefix(handle: BinaryIO, length: int) -> int:
    handle.seek(0)
    crc, left = 0, length
    while left > 0:
        block = handle.read(min(left, 1 << 20))
        if not block:
            break
        crc, left = zlib.crc32(block, crc), left - len(block)
    return crc


def _summary_crc_problem(handle: BinaryIO, footer: Any, size: int) -> str | None:
    if not footer.summary_start or not footer.summary_crc:
        return None
    # The summary CRC covers the summary section and the Footer up to (excluding) its CRC field.
    end = size - 8 - 4  # closing magic, the CRC field
    if not 0 < footer.summary_start < end:
        return "the footer's summary offset is damaged"
    handle.seek(footer.summary_start)
    if zlib.crc32(handle.read(end - footer.summary_start)) != footer.summary_crc:
        return "the summary section fails its CRC (the data itself is intact)"
    return None


def _scan_mcap_file(file: Path, on_channel: Callable[[Any, Any], None],
                    on_message: Callable[[Any, Any, Any], None]) -> _FileScan:
    """Call ``on_channel(channel, schema)`` for every channel and ``on_message(channel, schema,
    message)`` for every message of ``file`` whose chunk passes its CRC; return what was damaged
    (dropped) and what could not be checked."""
    scanner = _McapScanner(file, on_channel, on_message)
    size = file.stat().st_size
    with file.open("rb") as handle:
        scanner.read_records(handle, size)
        scanner.check_crcs(handle, size)
    return scanner.finish()


class _McapScanner:
    """One pass over an MCAP file's records: one method per record kind and damage case."""

    def __init__(self, file: Path, on_channel: Callable[[Any, Any], None],
                 on_message: Callable[[Any, Any, Any], None]) -> None:
        self.file = file
        self.on_channel = on_channel
        self.on_message = on_message
        self.scan = _FileScan()
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        # The summary repeats the schemas and channels; once its CRC holds it adds those of topics
        # without messages (the writer keeps no chunk without a message) and of dropped chunks, whose
        # messages wait for it.
        self.summary_records: list[Any] = []
        self.waiting: list[Any] = []
        self.chunks = self.unchecked = 0
        self.footer: Any = None
        self.data_end: tuple[int, int] | None = None  # (offset of the DataEnd record, its CRC)
        from mcap.records import Channel, Message, Schema

        self._kinds = (Channel, Message, Schema)

    def on_record(self, record: Any) -> None:
        Channel, Message, Schema = self._kinds  # the record classes, imported once per file
        if isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
            self.on_channel(record, self.schemas.get(record.schema_id))
        elif isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            if channel is None:
                self.waiting.append(record)
            else:
                self.on_message(channel, self.schemas.get(channel.schema_id), record)

    def on_chunk(self, record: Any, end_offset: int) -> None:
        from mcap.stream_reader import CRCValidationError, breakup_chunk

        self.chunks += 1
        self.unchecked += record.uncompressed_crc == 0
        where = (f"{self.file.name}: chunk {self.chunks} (log time {record.message_start_time} to "
                 f"{record.message_end_time} ns, ending at byte {end_offset})")
        try:
            inner = breakup_chunk(record, validate_crc=True)
        except CRCValidationError:
            self.scan.damaged.append(f"{where} fails its CRC: dropped unread")
            return
        except Exception as exc:  # damaged chunk header fields (outside the CRC)
            self.scan.damaged.append(f"{where} is unreadable ({_describe(exc)}): dropped")
            return
        for inner_record in inner:
            self.on_record(inner_record)

    def read_records(self, handle: Any, size: int) -> None:
        from mcap.records import Chunk, DataEnd, Footer, Header
        from mcap.stream_reader import StreamReader

        # Chunk CRCs are checked here one by one and the data-section CRC afterwards: the
        # reader's own check would stop at DataEnd, before the summary that may still be needed.
        reader = StreamReader(_StrictFile(handle), emit_chunks=True, validate_crcs=False,
                              record_size_limit=max(size, 1))
        saw_header = data_ended = False
        try:
            for record in reader.records:
                if isinstance(record, Header):
                    saw_header = True
                elif isinstance(record, Chunk):
                    self.on_chunk(record, handle.tell())
                elif isinstance(record, DataEnd):
                    data_ended = True
                    self.data_end = (handle.tell() - _DATA_END_RECORD_SIZE, record.data_section_crc)
                elif isinstance(record, Footer):
                    self.footer = record
                elif data_ended:
                    self.summary_records.append(record)
                else:
                    self.on_record(record)
        except BagError:
            raise
        except Exception as exc:  # the mcap parser's errors on a cut or damaged file, of any type
            if not saw_header:
                raise BagError(f"{self.file}: not an MCAP file (no valid magic and header record)") from None
            if self.footer is not None:
                self.scan.damaged.append(f"{self.file.name}: the closing magic after the footer is damaged")
            else:
                self.scan.damaged.append(f"{self.file.name} is truncated or corrupt after its last complete chunk: "
                                         f"{_describe(exc)}")

    def check_crcs(self, handle: Any, size: int) -> None:
        """The data section's and the summary's CRCs; a valid summary adds its schemas and channels."""
        from mcap.records import Channel, Schema

        name, data_end, footer = self.file.name, self.data_end, self.footer
        if data_end is not None and data_end[1] and not self.scan.damaged:  # a dropped chunk explains a mismatch
            if _crc_of_prefix(handle, data_end[0]) != data_end[1]:
                self.scan.damaged.append(f"{name}: the data section fails its CRC (damage outside the chunks)")
        if footer is not None and (problem := _summary_crc_problem(handle, footer, size)):
            self.scan.damaged.append(f"{name}: {problem}")
        elif footer is not None and footer.summary_crc:
            for record in self.summary_records:
                if isinstance(record, (Schema, Channel)) and record.id not in (
                        self.schemas if isinstance(record, Schema) else self.channels):
                    self.on_record(record)

    def finish(self) -> _FileScan:
        """Messages that waited for their channel, and what stays undeclared or unchecked."""
        for record in self.waiting:
            if record.channel_id in self.channels:
                self.on_record(record)
        undeclared = sorted({r.channel_id for r in self.waiting} - set(self.channels))
        if undeclared:
            lost = sum(r.channel_id in undeclared for r in self.waiting)
            self.scan.damaged.append(f"{self.file.name}: {lost} messages on channel(s) {undeclared}, declared nowhere "
                                     "readable: dropped")
        if self.unchecked:
            self.scan.notes.append(f"{self.file.name}: {self.unchecked} of {self.chunks} chunks carry no CRC (written "
                                   "before CRCs were): a flipped bit in them cannot be detected")
        return self.scan


# --------------------------------------------------------------------------------------------
# Bags
# --------------------------------------------------------------------------------------------


@lru_cache(maxsize=64)
def _decoder(message_encoding: str, schema_name: str, schema_encoding: str, schema_data: bytes) -> Any:
    """mcap_ros2's decoder for one schema, or None for an encoding it does not decode.

    A decoder depends only on the schema, and an optimisation reads hundreds of bags with the same
    three schemas: parsing them once per process rather than once per bag saves ~0.6 ms a bag
    (whose write and read back take ~20-30 ms). Parse errors are not cached: they raise each time.
    """
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=1, name=schema_name, encoding=schema_encoding, data=schema_data)
    return DecoderFactory().decoder_for(message_encoding, schema)


def _decoder_for(message_encoding: str, schema: Any) -> Any:
    if schema is None:
        return None
    return _decoder(message_encoding, schema.name, schema.encoding, bytes(schema.data))


def read_bag(
    path: str | os.PathLike[str],
    topics_filter: Iterable[str] | None = None,
    *,
    allow_recovery: bool = True,
) -> BagContents:
    """Decode every message of a rosbag2 MCAP directory (or of one ``.mcap`` file).

    Works for bags written by :class:`~hopper_common.bag.write.BagWriter` and for bags
    recorded from DDS (Fast-CDR padding). A directory without metadata.yaml (a killed recorder),
    an MCAP file cut short or a chunk failing its CRC is read without the damaged part when
    ``allow_recovery`` (``recovered`` is then True and ``warnings`` say what was lost); otherwise
    it raises :class:`BagError`.
    """
    bag = Path(path)
    warnings: list[str] = []
    files, metadata = _bag_files(bag, allow_recovery, warnings)
    recovered = metadata is None and bag.is_dir()
    wanted = set(topics_filter) if topics_filter is not None else None
    messages: list[BagMessage] = []
    channel_types: dict[str, str] = {}
    decoders: dict[tuple[Path, int], Any] = {}

    for file in files:
        def on_channel(channel: Any, schema: Any) -> None:
            channel_types[channel.topic] = schema.name if schema is not None else ""

        def on_message(channel: Any, schema: Any, record: Any, file: Path = file) -> None:
            type_name = channel_types[channel.topic]
            if wanted is not None and channel.topic not in wanted:
                return
            decoder = decoders.get((file, channel.id))
            if decoder is None:
                decoder = _decoder_for(channel.message_encoding, schema)
                if decoder is None:
                    raise BagError(f"{file}: topic {channel.topic} has encoding {channel.message_encoding!r} / "
                                   f"schema {schema.encoding if schema else None!r}; expected cdr / ros2msg")
                decoders[(file, channel.id)] = decoder
            try:
                decoded = decoder(record.data)
            except Exception as exc:  # the decoder's errors on bytes that are not this type
                raise BagError(f"{file}: cannot decode a {type_name} message on {channel.topic} at log time "
                               f"{record.log_time}: {_describe(exc)}") from None
            messages.append(BagMessage(channel.topic, type_name, record.log_time, decoded))

        before = len(messages)
        scan = _scan_mcap_file(file, on_channel, on_message)
        warnings.extend(f"{bag}: {note}" for note in scan.notes)
        for problem in scan.damaged:
            message = f"{bag}: {problem}"
            if not allow_recovery:
                raise BagError(message)
            warnings.append(message)
            recovered = True
        if scan.damaged:
            warnings.append(f"{bag}: recovered {len(messages) - before} messages from {file.name}")

    if metadata is not None and not recovered:
        counts: dict[str, int] = {}
        for m in messages:
            counts[m.topic] = counts.get(m.topic, 0) + 1
        for topic, count in _metadata_counts(bag, metadata).items():
            if (wanted is None or topic in wanted) and counts.get(topic, 0) != count:
                raise BagError(f"{bag}: metadata.yaml counts {count} messages on {topic}, "
                               f"the MCAP holds {counts.get(topic, 0)}")

    messages.sort(key=lambda m: m.log_time_ns)  # stable: keeps write order at equal times
    custom = dict((metadata or {}).get("custom_data") or {})
    return BagContents(bag, channel_types, messages, metadata, custom, recovered, warnings)


def summarize_bag(path: str | os.PathLike[str]) -> BagSummary:
    """Count what the bag's MCAP file(s) really hold, checking every CRC (nothing is decoded).

    ``damaged`` lists what could not be read (dropped chunks, a cut file, a missing
    metadata.yaml); raises :class:`BagError` when the bag cannot be read at all.
    """
    bag = Path(path)
    warnings: list[str] = []
    files, metadata = _bag_files(bag, True, warnings)
    summary = BagSummary(bag, files, {}, {}, {}, None, None, metadata, damaged=warnings)

    def on_channel(channel: Any, schema: Any) -> None:
        summary.topics[channel.topic] = schema.name if schema is not None else ""
        summary.serialization[channel.topic] = channel.message_encoding
        summary.counts.setdefault(channel.topic, 0)

    def on_message(channel: Any, schema: Any, record: Any) -> None:
        summary.counts[channel.topic] = summary.counts.get(channel.topic, 0) + 1
        t = int(record.log_time)
        summary.start_ns = t if summary.start_ns is None else min(summary.start_ns, t)
        summary.end_ns = t if summary.end_ns is None else max(summary.end_ns, t)

    for file in files:
        scan = _scan_mcap_file(file, on_channel, on_message)
        summary.damaged.extend(scan.damaged)
        summary.notes.extend(scan.notes)
    if metadata is not None and not summary.damaged:
        for topic, count in _metadata_counts(bag, metadata).items():
            if summary.counts.get(topic, 0) != count:
                summary.damaged.append(f"metadata.yaml counts {count} messages on {topic}, "
                                       f"the MCAP holds {summary.counts.get(topic, 0)}")
    return summary


__all__ = ["BagContents", "BagError", "BagMessage", "BagSummary", "read_bag", "summarize_bag"]
