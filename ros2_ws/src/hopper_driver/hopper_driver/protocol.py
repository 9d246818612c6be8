"""Frames of the hopper's CAN bus: the BLMC dual-motor board and the OptoForce foot sensor.

Pure codec over :class:`can.Message` objects, restating the BLMC CAN protocol document (blmc_can_protocol.md):
classic CAN, 11-bit identifiers, big-endian fields, "Q24" = signed 32-bit integer / 2**24.
Every ``encode_*`` returns new messages; :func:`decode_board_frame` turns one board frame into a
typed record; the two OptoForce packets span two frames each and are reassembled by
:class:`OptoForceDataAssembler` and :class:`OptoForceConfigAssembler`. Malformed input raises a
:class:`ProtocolError` that names the frame and what is wrong with it.

The one module to import (``from hopper_driver import protocol as p``): the frame identifiers and errors
(:mod:`hopper_driver.frames`) and the OptoForce packets (:mod:`hopper_driver.optoforce`) are re-exported here.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Final, Union

import can

from .frames import ChecksumError, FrameId, ProtocolError, _frame
from .optoforce import (
    OPTOFORCE_CONFIG_HEADER,
    OPTOFORCE_COUNTS_PER_FULL_SCALE,
    OPTOFORCE_DATA_HEADER,
    OPTOFORCE_FILTER_HZ,
    OPTOFORCE_FULL_SCALE_N,
    OPTOFORCE_SAMPLE_RATE_HZ,
    OPTOFORCE_UNZERO,
    OPTOFORCE_ZERO_NOW,
    OptoForceConfig,
    OptoForceConfigAssembler,
    OptoForceDataAssembler,
    OptoForceSample,
    decode_optoforce_config_packet,
    decode_optoforce_data_packet,
    encode_optoforce_config,
    encode_optoforce_sample,
    filter_code,
    optoforce_config_checksum,
    optoforce_data_checksum,
    optoforce_data_packet,
    sample_rate_code,
)

# The public codec, its own and the re-exported names.
__all__ = [
    "Adc",
    "BOARD_ERROR_TEXT",
    "BOARD_FRAME_IDS",
    "BoardError",
    "BoardFrame",
    "ChecksumError",
    "Command",
    "CommandCode",
    "CurrentReferences",
    "EncoderIndex",
    "FrameId",
    "MeasuredCurrent",
    "OPTOFORCE_CONFIG_HEADER",
    "OPTOFORCE_COUNTS_PER_FULL_SCALE",
    "OPTOFORCE_DATA_HEADER",
    "OPTOFORCE_FILTER_HZ",
    "OPTOFORCE_FULL_SCALE_N",
    "OPTOFORCE_SAMPLE_RATE_HZ",
    "OPTOFORCE_UNZERO",
    "OPTOFORCE_ZERO_NOW",
    "OptoForceConfig",
    "OptoForceConfigAssembler",
    "OptoForceDataAssembler",
    "OptoForceSample",
    "Position",
    "ProtocolError",
    "Q24_SCALE",
    "Status",
    "Velocity",
    "decode_board_frame",
    "decode_optoforce_config_packet",
    "decode_optoforce_data_packet",
    "encode",
    "encode_adc",
    "encode_command",
    "encode_current_references",
    "encode_encoder_index",
    "encode_measured_current",
    "encode_optoforce_config",
    "encode_optoforce_sample",
    "encode_position",
    "encode_status",
    "encode_velocity",
    "filter_code",
    "from_q24",
    "optoforce_config_checksum",
    "optoforce_data_checksum",
    "optoforce_data_packet",
    "sample_rate_code",
    "to_q24",
]

Q24_SCALE: Final = 1 << 24
_INT32_MIN: Final = -(1 << 31)
_INT32_MAX: Final = (1 << 31) - 1


class CommandCode(IntEnum):
    ENABLE_SYSTEM = 1
    ENABLE_MOTOR_1 = 2
    ENABLE_MOTOR_2 = 3
    ENABLE_SPRING_1 = 4
    ENABLE_SPRING_2 = 5
    SEND_CURRENT = 12
    SEND_POSITION = 13
    SEND_VELOCITY = 14
    SEND_ADC = 15
    SEND_ENCODER_INDEX = 16
    SEND_ALL = 20
    SET_CAN_RECV_TIMEOUT = 30  # value: milliseconds, 0 disables the timeout
    ENABLE_POS_ROLLOVER_ERROR = 31


class BoardError(IntEnum):
    """Error code in bits 5-7 of the status byte; any non-zero code is a fault."""

    NONE = 0
    ENCODER = 1
    CAN_RECV_TIMEOUT = 2
    CRITICAL_TEMPERATURE = 3
    POSITION_CONVERTER = 4
    POSITION_ROLLOVER = 5
    OTHER = 7


BOARD_ERROR_TEXT: Final = {
    0: "no error",
    1: "encoder error",
    2: "CAN receive timeout (no current reference within the set timeout)",
    3: "critical temperature",
    4: "position converter error",
    5: "position rollover",
    6: "undefined error code 6",
    7: "other error",
}

# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Command:
    code: int
    value: int


@dataclass(frozen=True, slots=True)
class CurrentReferences:
    motor1: float  # Iq reference [A]
    motor2: float


@dataclass(frozen=True, slots=True)
class Status:
    system_enabled: bool
    motor1_enabled: bool
    motor1_ready: bool
    motor2_enabled: bool
    motor2_ready: bool
    error_code: int = 0

    @property
    def error_text(self) -> str:
        return BOARD_ERROR_TEXT[self.error_code]

    @property
    def motors_ready(self) -> bool:
        return self.motor1_enabled and self.motor1_ready and self.motor2_enabled and self.motor2_ready

    def to_byte(self) -> int:
        if not 0 <= self.error_code <= 7:
            raise ProtocolError(f"status error code {self.error_code} does not fit in bits 5-7")
        return (
            int(self.system_enabled)
            | int(self.motor1_enabled) << 1
            | int(self.motor1_ready) << 2
            | int(self.motor2_enabled) << 3
            | int(self.motor2_ready) << 4
            | self.error_code << 5
        )

    @classmethod
    def from_byte(cls, byte: int) -> "Status":
        return cls(
            system_enabled=bool(byte & 0x01),
            motor1_enabled=bool(byte & 0x02),
            motor1_ready=bool(byte & 0x04),
            motor2_enabled=bool(byte & 0x08),
            motor2_ready=bool(byte & 0x10),
            error_code=(byte >> 5) & 0x07,
        )


@dataclass(frozen=True, slots=True)
class MeasuredCurrent:
    motor1: float  # Iq [A]
    motor2: float


@dataclass(frozen=True, slots=True)
class Position:
    motor1: float  # motor revolutions since board reset
    motor2: float


@dataclass(frozen=True, slots=True)
class Velocity:
    motor1: float  # thousands of motor rpm
    motor2: float


@dataclass(frozen=True, slots=True)
class Adc:
    a: float  # volts
    b: float


@dataclass(frozen=True, slots=True)
class EncoderIndex:
    position: float  # motor revolutions at which the index pulse was seen
    motor: int  # 0 = motor 1, 1 = motor 2


BoardFrame = Union[
    Command, CurrentReferences, Status, MeasuredCurrent, Position, Velocity, Adc, EncoderIndex
]


# ---------------------------------------------------------------------------------------------
# Q24 and framing helpers
# ---------------------------------------------------------------------------------------------


def to_q24(value: float, what: str = "value") -> int:
    """Nearest Q24 integer of ``value``; the range is [-128, 128) so out-of-range values raise."""
    raw = round(float(value) * Q24_SCALE)
    if not _INT32_MIN <= raw <= _INT32_MAX:
        raise ProtocolError(f"{what} = {value} does not fit in Q24 (range [-128, 128))")
    return raw


def from_q24(raw: int) -> float:
    return raw / Q24_SCALE


def _pair_frame(frame_id: FrameId, first: float, second: float) -> can.Message:
    name = frame_id.name.lower()
    return _frame(frame_id, struct.pack(">ii", to_q24(first, f"{name}[0]"), to_q24(second, f"{name}[1]")))


def _unpack_pair(msg: can.Message, name: str) -> tuple[float, float]:
    _require_length(msg, 8, name)
    first, second = struct.unpack_from(">ii", msg.data)
    return from_q24(first), from_q24(second)


def _require_length(msg: can.Message, length: int, name: str) -> None:
    if len(msg.data) < length:
        raise ProtocolError(
            f"{name} frame 0x{msg.arbitration_id:03X} has {len(msg.data)} data bytes, needs {length}"
        )


# ---------------------------------------------------------------------------------------------
# Encoders
# ---------------------------------------------------------------------------------------------


def encode_command(code: int, value: int) -> can.Message:
    if not _INT32_MIN <= int(value) <= _INT32_MAX:
        raise ProtocolError(f"command {code} value {value} does not fit in int32")
    if not 0 <= int(code) < (1 << 32):
        raise ProtocolError(f"command code {code} does not fit in uint32")
    return _frame(FrameId.COMMAND, struct.pack(">iI", int(value), int(code)))


def encode_current_references(motor1: float, motor2: float) -> can.Message:
    return _pair_frame(FrameId.CURRENT_REFERENCES, motor1, motor2)


def encode_status(status: Status) -> can.Message:
    # The bus carries 8-byte data frames; the status occupies byte 0.
    return _frame(FrameId.STATUS, bytes((status.to_byte(),)) + bytes(7))


def encode_measured_current(motor1: float, motor2: float) -> can.Message:
    return _pair_frame(FrameId.MEASURED_CURRENT, motor1, motor2)


def encode_position(motor1: float, motor2: float) -> can.Message:
    return _pair_frame(FrameId.POSITION, motor1, motor2)


def encode_velocity(motor1: float, motor2: float) -> can.Message:
    return _pair_frame(FrameId.VELOCITY, motor1, motor2)


def encode_adc(a: float, b: float) -> can.Message:
    return _pair_frame(FrameId.ADC, a, b)


def encode_encoder_index(position: float, motor: int) -> can.Message:
    if motor not in (0, 1):
        raise ProtocolError(f"encoder index motor must be 0 (motor 1) or 1 (motor 2), not {motor}")
    data = struct.pack(">iB", to_q24(position, "encoder index position"), motor) + bytes(3)
    return _frame(FrameId.ENCODER_INDEX, data)


# ---------------------------------------------------------------------------------------------
# Decoders
# ---------------------------------------------------------------------------------------------

BOARD_FRAME_IDS: Final = frozenset(
    (
        FrameId.COMMAND,
        FrameId.CURRENT_REFERENCES,
        FrameId.STATUS,
        FrameId.MEASURED_CURRENT,
        FrameId.POSITION,
        FrameId.VELOCITY,
        FrameId.ADC,
        FrameId.ENCODER_INDEX,
    )
)


def decode_board_frame(msg: can.Message) -> BoardFrame:
    """The record carried by one BLMC board frame (either direction)."""
    if msg.is_extended_id:
        raise ProtocolError(f"frame 0x{msg.arbitration_id:X} has an extended identifier; the bus uses 11-bit ids")
    fid = msg.arbitration_id
    if fid == FrameId.COMMAND:
        _require_length(msg, 8, "command")
        value, code = struct.unpack_from(">iI", msg.data)
        return Command(code=code, value=value)
    if fid == FrameId.CURRENT_REFERENCES:
        return CurrentReferences(*_unpack_pair(msg, "current references"))
    if fid == FrameId.STATUS:
        _require_length(msg, 1, "status")
        return Status.from_byte(msg.data[0])
    if fid == FrameId.MEASURED_CURRENT:
        return MeasuredCurrent(*_unpack_pair(msg, "measured current"))
    if fid == FrameId.POSITION:
        return Position(*_unpack_pair(msg, "position"))
    if fid == FrameId.VELOCITY:
        return Velocity(*_unpack_pair(msg, "velocity"))
    if fid == FrameId.ADC:
        return Adc(*_unpack_pair(msg, "ADC"))
    if fid == FrameId.ENCODER_INDEX:
        _require_length(msg, 5, "encoder index")
        raw, motor = struct.unpack_from(">iB", msg.data)
        if motor not in (0, 1):
            raise ProtocolError(f"encoder index frame names motor byte {motor}; expected 0 or 1")
        return EncoderIndex(position=from_q24(raw), motor=motor)
    raise ProtocolError(f"frame id 0x{fid:03X} is not a BLMC board frame")


def encode(record: BoardFrame) -> can.Message:
    """The frame carrying one board record (inverse of :func:`decode_board_frame`)."""
    if isinstance(record, Command):
        return encode_command(record.code, record.value)
    if isinstance(record, CurrentReferences):
        return encode_current_references(record.motor1, record.motor2)
    if isinstance(record, Status):
        return encode_status(record)
    if isinstance(record, MeasuredCurrent):
        return encode_measured_current(record.motor1, record.motor2)
    if isinstance(record, Position):
        return encode_position(record.motor1, record.motor2)
    if isinstance(record, Velocity):
        return encode_velocity(record.motor1, record.motor2)
    if isinstance(record, Adc):
        return encode_adc(record.a, record.b)
    if isinstance(record, EncoderIndex):
        return encode_encoder_index(record.position, record.motor)
    raise TypeError(f"no CAN frame for {type(record).__name__}")
