"""What the BLMC board's and the OptoForce sensor's codecs share: the bus's frame identifiers, the
protocol errors and the classic-CAN frame (11-bit identifier, up to 8 data bytes).

Users import these through :mod:`hopper_driver.protocol`.
"""

from __future__ import annotations

from enum import IntEnum

import can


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


class ProtocolError(ValueError):
    """A frame or packet that does not follow the bus protocol."""


class ChecksumError(ProtocolError):
    """An OptoForce packet whose checksum does not match its bytes."""


def _frame(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, dlc=len(data))
