"""Codec of the BLMC board and OptoForce frames against byte vectors worked out by hand from the spec."""

from __future__ import annotations

import can
import numpy as np
import pytest

from hopper_driver import protocol as p


def frame(frame_id: int, hex_bytes: str) -> can.Message:
    data = bytes.fromhex(hex_bytes)
    return can.Message(arbitration_id=frame_id, data=data, dlc=len(data), is_extended_id=False)


def data_of(msg: can.Message) -> str:
    return bytes(msg.data).hex(" ").upper()


# ----- host -> board ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("code", "value", "expected"),
    [
        (p.CommandCode.ENABLE_SYSTEM, 1, "00 00 00 01 00 00 00 01"),
        (p.CommandCode.ENABLE_SYSTEM, 0, "00 00 00 00 00 00 00 01"),
        (p.CommandCode.SEND_ALL, 1, "00 00 00 01 00 00 00 14"),
        (p.CommandCode.ENABLE_MOTOR_1, 1, "00 00 00 01 00 00 00 02"),
        (p.CommandCode.ENABLE_MOTOR_2, 1, "00 00 00 01 00 00 00 03"),
        (p.CommandCode.SET_CAN_RECV_TIMEOUT, 100, "00 00 00 64 00 00 00 1E"),
        (p.CommandCode.ENABLE_POS_ROLLOVER_ERROR, 1, "00 00 00 01 00 00 00 1F"),
    ],
)
def test_command_frames_match_hand_vectors(code: int, value: int, expected: str) -> None:
    msg = p.encode_command(code, value)
    assert msg.arbitration_id == 0x000 and not msg.is_extended_id and msg.dlc == 8
    assert data_of(msg) == expected
    assert p.decode_board_frame(frame(0x000, expected)) == p.Command(code=int(code), value=value)


def test_current_references_are_big_endian_q24() -> None:
    # 1.5 A = 0x01800000, -2.25 A = -0x02400000 = 0xFDC00000 (two's complement)
    msg = p.encode_current_references(1.5, -2.25)
    assert msg.arbitration_id == 0x005
    assert data_of(msg) == "01 80 00 00 FD C0 00 00"
    assert p.decode_board_frame(frame(0x005, "01 80 00 00 FD C0 00 00")) == p.CurrentReferences(1.5, -2.25)


# ----- board -> host ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("byte", "expected"),
    [
        ("1F", p.Status(True, True, True, True, True, 0)),
        ("01", p.Status(True, False, False, False, False, 0)),
        ("41", p.Status(True, False, False, False, False, 2)),  # 2 << 5 | 1
        ("E0", p.Status(False, False, False, False, False, 7)),
        ("0B", p.Status(True, True, False, True, False, 0)),  # enabled, not ready
    ],
)
def test_status_bits(byte: str, expected: p.Status) -> None:
    decoded = p.decode_board_frame(frame(0x010, byte + " 00 00 00 00 00 00 00"))
    assert decoded == expected
    assert data_of(p.encode_status(expected))[:2] == byte
    # a one-byte status frame carries the same information
    assert p.decode_board_frame(frame(0x010, byte)) == expected


def test_status_error_texts_name_the_fault() -> None:
    assert "CAN receive timeout" in p.Status.from_byte(0x41).error_text
    assert p.Status.from_byte(0xA0).error_text == "position rollover"
    assert p.Status.from_byte(0x20).error_text == "encoder error"
    assert p.Status.from_byte(0x1F).motors_ready and not p.Status.from_byte(0x1B).motors_ready


def test_position_velocity_current_adc_frames() -> None:
    # 0.5 = 0x00800000, -0.25 = 0xFFC00000, 1.0 = 0x01000000, 2^-24 = 0x00000001
    assert p.decode_board_frame(frame(0x030, "00 80 00 00 FF C0 00 00")) == p.Position(0.5, -0.25)
    assert p.decode_board_frame(frame(0x040, "00 00 00 01 FF FF FF FF")) == p.Velocity(2**-24, -(2**-24))
    assert p.decode_board_frame(frame(0x020, "01 00 00 00 F8 00 00 00")) == p.MeasuredCurrent(1.0, -8.0)
    assert p.decode_board_frame(frame(0x050, "00 80 00 00 01 00 00 00")) == p.Adc(0.5, 1.0)
    assert data_of(p.encode_position(0.5, -0.25)) == "00 80 00 00 FF C0 00 00"
    assert data_of(p.encode_velocity(2**-24, -(2**-24))) == "00 00 00 01 FF FF FF FF"
    assert data_of(p.encode_measured_current(1.0, -8.0)) == "01 00 00 00 F8 00 00 00"
    assert data_of(p.encode_adc(0.5, 1.0)) == "00 80 00 00 01 00 00 00"


def test_encoder_index_frame() -> None:
    # 0.75 rev = 0x00C00000, byte 4 = 1 -> motor 2
    assert p.decode_board_frame(frame(0x060, "00 C0 00 00 01 00 00 00")) == p.EncoderIndex(0.75, 1)
    assert data_of(p.encode_encoder_index(0.75, 1))[:14] == "00 C0 00 00 01"
    with pytest.raises(p.ProtocolError, match="motor"):
        p.decode_board_frame(frame(0x060, "00 C0 00 00 02 00 00 00"))


def test_q24_round_trip_quantizes_to_half_an_lsb() -> None:
    rng = np.random.default_rng(4)
    for value in rng.uniform(-127.0, 127.0, size=200):
        (back, _) = p._unpack_pair(p.encode_position(value, 0.0), "position")
        assert abs(back - value) <= 2**-25
    assert p.from_q24(p.to_q24(-128.0)) == -128.0
    with pytest.raises(p.ProtocolError, match="Q24"):
        p.encode_position(128.0, 0.0)


def test_every_board_record_round_trips() -> None:
    records = [
        p.Command(code=30, value=100),
        p.CurrentReferences(-9.0, 4.5),
        p.Status(True, True, False, True, True, 5),
        p.MeasuredCurrent(0.125, -0.0625),
        p.Position(100.0, -3.0),
        p.Velocity(5.5, -0.75),
        p.Adc(3.25, 0.0),
        p.EncoderIndex(-12.5, 0),
    ]
    for record in records:
        assert p.decode_board_frame(p.encode(record)) == record


def test_malformed_board_frames_raise_clear_errors() -> None:
    with pytest.raises(p.ProtocolError, match="position frame 0x030 has 4 data bytes, needs 8"):
        p.decode_board_frame(frame(0x030, "00 00 00 00"))
    with pytest.raises(p.ProtocolError, match="0x0123 is not a BLMC|0x123 is not a BLMC"):
        p.decode_board_frame(frame(0x123, "00"))
    extended = can.Message(arbitration_id=0x030, data=bytes(8), is_extended_id=True)
    with pytest.raises(p.ProtocolError, match="extended"):
        p.decode_board_frame(extended)


# ----- OptoForce ----------------------------------------------------------------------------

# counter 0x0102, status 0, fx 100 (0x0064), fy -100 (0xFF9C), fz 16037 (0x3EA5).
# checksum = 0xAA+0x07+0x08+0x0A + 0x01+0x02 + 0 + 0x00+0x64 + 0xFF+0x9C + 0x3E+0xA5 = 936 = 0x03A8
SAMPLE_FRAMES = ("AA 07 08 0A 01 02 00 00", "00 64 FF 9C 3E A5 03 A8")
SAMPLE = p.OptoForceSample(counter=258, status=0, fx=100, fy=-100, fz=16037)


def test_optoforce_data_packet_encodes_to_hand_vector() -> None:
    first, second = p.encode_optoforce_sample(SAMPLE)
    assert first.arbitration_id == second.arbitration_id == 0x100
    assert (data_of(first), data_of(second)) == SAMPLE_FRAMES


def test_optoforce_data_packet_reassembles_from_two_frames() -> None:
    assembler = p.OptoForceDataAssembler()
    assert assembler.feed(frame(0x100, SAMPLE_FRAMES[0])) is None
    assert assembler.feed(frame(0x100, SAMPLE_FRAMES[1])) == SAMPLE


def test_optoforce_status_word_fields() -> None:
    # status 0x2C13: DAQ error 1 (bit 13), sensor error 3 (bits 10-11), overload fx (bit 4), sensor 3
    sample = p.OptoForceSample(counter=0, status=0x2C13, fx=0, fy=0, fz=0)
    assert (sample.daq_error, sample.sensor_error, sample.overload, sample.sensor_number) == (1, 3, 1, 3)


def test_optoforce_bad_checksum_is_reported() -> None:
    assembler = p.OptoForceDataAssembler()
    assembler.feed(frame(0x100, SAMPLE_FRAMES[0]))
    with pytest.raises(p.ChecksumError, match="checksum 0x03A9 != sum of bytes 0-13 0x03A8"):
        assembler.feed(frame(0x100, "00 64 FF 9C 3E A5 03 A9"))
    # the assembler is ready for the next packet
    assembler.feed(frame(0x100, SAMPLE_FRAMES[0]))
    assert assembler.feed(frame(0x100, SAMPLE_FRAMES[1])) == SAMPLE


def test_optoforce_lost_second_frame_resynchronises() -> None:
    assembler = p.OptoForceDataAssembler()
    assembler.feed(frame(0x100, SAMPLE_FRAMES[0]))
    with pytest.raises(p.ProtocolError, match="incomplete"):
        assembler.feed(frame(0x100, SAMPLE_FRAMES[0]))  # second half of the first packet was lost
    assert assembler.feed(frame(0x100, SAMPLE_FRAMES[1])) == SAMPLE


def test_optoforce_orphan_second_frame_is_reported() -> None:
    with pytest.raises(p.ProtocolError, match="first half missing"):
        p.OptoForceDataAssembler().feed(frame(0x100, SAMPLE_FRAMES[1]))


def test_optoforce_configuration_packet_hand_vectors() -> None:
    # 1000 Hz (1), 150 Hz filter (2), zero now (255): sum = 170+0+50+3+1+2+255 = 481 = 0x01E1
    first, second = p.encode_optoforce_config(p.OptoForceConfig(1, 2, 255))
    assert (first.arbitration_id, second.arbitration_id) == (0x101, 0x101)
    assert (first.dlc, second.dlc) == (8, 1)
    assert (data_of(first), data_of(second)) == ("AA 00 32 03 01 02 FF 01", "E1")
    # the sensor's defaults 100 Hz (10), 15 Hz (4), no zero: sum = 170+50+3+10+4 = 237 = 0x00ED
    first, second = p.encode_optoforce_config(p.OptoForceConfig())
    assert (data_of(first), data_of(second)) == ("AA 00 32 03 0A 04 00 00", "ED")

    assembler = p.OptoForceConfigAssembler()
    assert assembler.feed(frame(0x101, "AA 00 32 03 01 02 FF 01")) is None
    config = assembler.feed(frame(0x101, "E1"))
    assert config == p.OptoForceConfig(1, 2, 255)
    assert (config.sample_rate_hz, config.filter_hz) == (1000.0, 150.0)
    assembler.feed(frame(0x101, "AA 00 32 03 01 02 FF 01"))
    with pytest.raises(p.ChecksumError):
        assembler.feed(frame(0x101, "E2"))


def test_optoforce_codes() -> None:
    assert p.sample_rate_code(333.0) == 3 and p.filter_code(1.5) == 6
    with pytest.raises(p.ProtocolError, match="no sample rate 200"):
        p.sample_rate_code(200.0)
    with pytest.raises(p.ProtocolError, match="filter code 9"):
        p.OptoForceConfig(filter_code=9)
