"""Frames of the hopper's CAN bus: the BLMC dual-motor board and the OptoForce foot sensor.

Pure codec over :class:`can.Message` objects, restating the BLMC CAN protocol document (blmc_can_protocol.md):
classic CAN, 11-bit identifiers, big-endian fields, "Q24" = signed 32-bit integer / 2**24.
Every ``encode_*`` returns new messages; :func:`decode_board_frame` turns one board frame into a
typed record; the two OptoForce packets span two frames each and are reassembled by
:class:`OptoForceDataAssembler` and :class:`OptoForceConfigAssembler`. Malformed input raises a
:class:`ProtocolError` that names the frame and what is wrong with it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Final, Union

import can

Q24_SCALE: Final = 1 << 24
_INT32_MIN: Final = -(1 << 31)
_INT32_MAX: Final = (1 << 31) - 1


class FrameId(IntEnum):
    COMMAND = 0x000  # host -> board
    CURRENT_REFERENCES = 0x005  # host -> board
    STATUS = 0x010
    MEASURED_CURRENT = 0x020
    POSITION = 0x030
    VELOCITY = 0x040
    ADC = 0x050
    ENCODER_INDEX = 0x060
    OPTOFORCE_DATA = 0x100  # sensor -> host
    OPTOFORCE_CONFIG = 0x101  # host -> sensor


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

OPTOFORCE_DATA_HEADER: Final = bytes((0xAA, 0x07, 0x08, 0x0A))
OPTOFORCE_CONFIG_HEADER: Final = bytes((0xAA, 0x00, 0x32, 0x03))
OPTOFORCE_COUNTS_PER_FULL_SCALE: Final = 16037.0
OPTOFORCE_FULL_SCALE_N: Final = 40.0
OPTOFORCE_ZERO_NOW: Final = 255
OPTOFORCE_UNZERO: Final = 0
# Sample-rate and filter codes of the configuration packet -> Hz (0 means stopped / no filter).
OPTOFORCE_SAMPLE_RATE_HZ: Final = {0: 0.0, 1: 1000.0, 3: 333.0, 10: 100.0, 33: 30.0, 100: 10.0}
OPTOFORCE_FILTER_HZ: Final = {0: 0.0, 1: 500.0, 2: 150.0, 3: 50.0, 4: 15.0, 5: 5.0, 6: 1.5}


class ProtocolError(ValueError):
    """A frame or packet that does not follow the bus protocol."""


class ChecksumError(ProtocolError):
    """An OptoForce packet whose checksum does not match its bytes."""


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


@dataclass(frozen=True, slots=True)
class OptoForceSample:
    counter: int  # uint16 sample counter
    status: int  # uint16 status word
    fx: int  # int16 counts
    fy: int
    fz: int

    @property
    def sensor_number(self) -> int:
        return self.status & 0x7

    @property
    def overload(self) -> int:
        """Bits tz ty tx fz fy fx (bit 5 .. bit 0) of the status word's overload field."""
        return (self.status >> 4) & 0x3F

    @property
    def sensor_error(self) -> int:
        return (self.status >> 10) & 0x7

    @property
    def daq_error(self) -> int:
        return (self.status >> 13) & 0x7


@dataclass(frozen=True, slots=True)
class OptoForceConfig:
    sample_rate_code: int = 10  # 100 Hz, the sensor's default
    filter_code: int = 4  # 15 Hz, the sensor's default
    zero: int = OPTOFORCE_UNZERO  # 255 zeroes the sensor now, 0 removes the zero

    def __post_init__(self) -> None:
        if self.sample_rate_code not in OPTOFORCE_SAMPLE_RATE_HZ:
            raise ProtocolError(
                f"OptoForce sample rate code {self.sample_rate_code} unknown; "
                f"valid codes {sorted(OPTOFORCE_SAMPLE_RATE_HZ)}"
            )
        if self.filter_code not in OPTOFORCE_FILTER_HZ:
            raise ProtocolError(
                f"OptoForce filter code {self.filter_code} unknown; valid codes {sorted(OPTOFORCE_FILTER_HZ)}"
            )
        if not 0 <= self.zero <= 255:
            raise ProtocolError(f"OptoForce zero byte {self.zero} is not a byte")

    @property
    def sample_rate_hz(self) -> float:
        return OPTOFORCE_SAMPLE_RATE_HZ[self.sample_rate_code]

    @property
    def filter_hz(self) -> float:
        return OPTOFORCE_FILTER_HZ[self.filter_code]


BoardFrame = Union[
    Command, CurrentReferences, Status, MeasuredCurrent, Position, Velocity, Adc, EncoderIndex
]


def sample_rate_code(hz: float) -> int:
    """The configuration code for an OptoForce sample rate in Hz (one of the listed rates)."""
    for code, rate in OPTOFORCE_SAMPLE_RATE_HZ.items():
        if rate == hz:
            return code
    raise ProtocolError(f"OptoForce has no sample rate {hz} Hz; choose one of {sorted(OPTOFORCE_SAMPLE_RATE_HZ.values())}")


def filter_code(hz: float) -> int:
    """The configuration code for an OptoForce filter cut-off in Hz (0 = no filter)."""
    for code, cutoff in OPTOFORCE_FILTER_HZ.items():
        if cutoff == hz:
            return code
    raise ProtocolError(f"OptoForce has no filter {hz} Hz; choose one of {sorted(OPTOFORCE_FILTER_HZ.values())}")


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


def _frame(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, dlc=len(data))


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


def optoforce_data_checksum(packet: bytes) -> int:
    """Checksum of a 16-byte data packet: the sum of bytes 0-13 as uint16."""
    return sum(packet[:14]) & 0xFFFF


def optoforce_config_checksum(packet: bytes) -> int:
    """Checksum of a 9-byte configuration packet: the sum of its first 7 bytes as uint16."""
    return sum(packet[:7]) & 0xFFFF


def optoforce_data_packet(sample: OptoForceSample, checksum: int | None = None) -> bytes:
    """The 16 bytes of a data packet; ``checksum`` overrides the correct one (fault injection)."""
    for name in ("fx", "fy", "fz"):
        counts = getattr(sample, name)
        if not -32768 <= counts <= 32767:
            raise ProtocolError(f"OptoForce {name} = {counts} counts does not fit in int16")
    body = OPTOFORCE_DATA_HEADER + struct.pack(
        ">HHhhh", sample.counter & 0xFFFF, sample.status & 0xFFFF, sample.fx, sample.fy, sample.fz
    )
    value = optoforce_data_checksum(body) if checksum is None else checksum & 0xFFFF
    return body + struct.pack(">H", value)


def encode_optoforce_sample(
    sample: OptoForceSample, checksum: int | None = None
) -> tuple[can.Message, can.Message]:
    packet = optoforce_data_packet(sample, checksum)
    return _frame(FrameId.OPTOFORCE_DATA, packet[:8]), _frame(FrameId.OPTOFORCE_DATA, packet[8:])


def encode_optoforce_config(config: OptoForceConfig) -> tuple[can.Message, can.Message]:
    body = OPTOFORCE_CONFIG_HEADER + bytes((config.sample_rate_code, config.filter_code, config.zero))
    packet = body + struct.pack(">H", optoforce_config_checksum(body))
    return _frame(FrameId.OPTOFORCE_CONFIG, packet[:8]), _frame(FrameId.OPTOFORCE_CONFIG, packet[8:])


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


def decode_optoforce_data_packet(packet: bytes) -> OptoForceSample:
    if len(packet) != 16:
        raise ProtocolError(f"OptoForce data packet has {len(packet)} bytes, expected 16")
    if packet[:4] != OPTOFORCE_DATA_HEADER:
        raise ProtocolError(f"OptoForce data packet header {packet[:4].hex(' ')} is not aa 07 08 0a")
    counter, status, fx, fy, fz, checksum = struct.unpack_from(">HHhhhH", packet, 4)
    expected = optoforce_data_checksum(packet)
    if checksum != expected:
        raise ChecksumError(
            f"OptoForce packet {counter}: checksum 0x{checksum:04X} != sum of bytes 0-13 0x{expected:04X}"
        )
    return OptoForceSample(counter=counter, status=status, fx=fx, fy=fy, fz=fz)


def decode_optoforce_config_packet(packet: bytes) -> OptoForceConfig:
    if len(packet) != 9:
        raise ProtocolError(f"OptoForce configuration packet has {len(packet)} bytes, expected 9")
    if packet[:4] != OPTOFORCE_CONFIG_HEADER:
        raise ProtocolError(f"OptoForce configuration header {packet[:4].hex(' ')} is not aa 00 32 03")
    (checksum,) = struct.unpack_from(">H", packet, 7)
    expected = optoforce_config_checksum(packet)
    if checksum != expected:
        raise ChecksumError(
            f"OptoForce configuration checksum 0x{checksum:04X} != sum of bytes 0-6 0x{expected:04X}"
        )
    return OptoForceConfig(sample_rate_code=packet[4], filter_code=packet[5], zero=packet[6])


class OptoForceDataAssembler:
    """Rebuilds 16-byte data packets from pairs of 0x100 frames.

    Per the spec a frame starting with the header begins a packet and the next frame completes it.
    When the completing frame itself starts with the header and the checksum fails, the first half
    lost its partner: the assembler reports the broken packet and restarts from the new frame, so
    one lost frame costs one sample instead of desynchronising the stream.
    """

    def __init__(self) -> None:
        self._first: bytes | None = None

    def reset(self) -> None:
        self._first = None

    def feed(self, msg: can.Message) -> OptoForceSample | None:
        """A sample when ``msg`` completes one, None when it begins one; raises on broken packets."""
        data = bytes(msg.data)
        if self._first is None:
            if len(data) == 8 and data[:4] == OPTOFORCE_DATA_HEADER:
                self._first = data
                return None
            raise ProtocolError(f"OptoForce frame {data.hex(' ')} continues no packet (first half missing)")
        first, self._first = self._first, None
        if len(data) != 8:
            raise ProtocolError(f"OptoForce second frame has {len(data)} bytes, expected 8")
        try:
            return decode_optoforce_data_packet(first + data)
        except ChecksumError:
            if data[:4] == OPTOFORCE_DATA_HEADER:
                self._first = data
                raise ProtocolError("OptoForce packet incomplete: a new packet began before the second frame")
            raise


class OptoForceConfigAssembler:
    """Rebuilds the 9-byte configuration packet from its 8-byte and 1-byte 0x101 frames."""

    def __init__(self) -> None:
        self._first: bytes | None = None

    def feed(self, msg: can.Message) -> OptoForceConfig | None:
        data = bytes(msg.data)
        if len(data) == 8 and data[:4] == OPTOFORCE_CONFIG_HEADER:
            self._first = data
            return None
        if self._first is None:
            raise ProtocolError(f"OptoForce configuration frame {data.hex(' ')} continues no packet")
        first, self._first = self._first, None
        return decode_optoforce_config_packet(first + data)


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
