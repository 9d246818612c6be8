"""The OptoForce foot sensor's packets on the hopper's CAN bus (blmc_can_protocol.md): the 16-byte data
packet (a sample counter, a status word, three int16 force counts, a checksum) in two 0x100 frames,
the 9-byte configuration packet (sample rate, filter, zero) in two 0x101 frames, and the assemblers
that rebuild them. Malformed input raises a :class:`~hopper_driver.frames.ProtocolError` naming what
is wrong. Users import these through :mod:`hopper_driver.protocol`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Final

import can

from .frames import ChecksumError, FrameId, ProtocolError, _frame

OPTOFORCE_DATA_HEADER: Final = bytes((0xAA, 0x07, 0x08, 0x0A))
OPTOFORCE_CONFIG_HEADER: Final = bytes((0xAA, 0x00, 0x32, 0x03))
OPTOFORCE_COUNTS_PER_FULL_SCALE: Final = 16037.0
OPTOFORCE_FULL_SCALE_N: Final = 40.0
OPTOFORCE_ZERO_NOW: Final = 255
OPTOFORCE_UNZERO: Final = 0
# Sample-rate and filter codes of the configuration packet -> Hz (0 means stopped / no filter).
OPTOFORCE_SAMPLE_RATE_HZ: Final = {0: 0.0, 1: 1000.0, 3: 333.0, 10: 100.0, 33: 30.0, 100: 10.0}
OPTOFORCE_FILTER_HZ: Final = {0: 0.0, 1: 500.0, 2: 150.0, 3: 50.0, 4: 15.0, 5: 5.0, 6: 1.5}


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
