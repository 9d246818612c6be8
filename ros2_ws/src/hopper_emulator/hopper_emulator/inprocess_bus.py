"""A CAN link between two ends in one process, as a python-can bus: what one end sends the other
receives, the same frame object with its time stamp.

For the stepped emulation, where the emulated board and the driver share a process (and mostly a
thread): python-can's ``virtual`` interface deep-copies every frame for every reader and passes it
through a locked queue, which was a third of the emulated board's cost per cycle. Frames are not
copied here, so neither end may change a frame after sending it. No third bus can listen in; tests
that sniff the bus use the ``virtual`` transport of :class:`hopper_emulator.lockstep.LockstepRig`.
"""

from __future__ import annotations

import threading
from collections import deque

import can


class InProcessBus(can.BusABC):
    """One end of a pair made by :meth:`pair`. Thread-safe: either end may send from any thread."""

    def __init__(self, channel: str, inbox: deque[can.Message], outbox: deque[can.Message],
                 inbox_ready: threading.Condition, outbox_ready: threading.Condition) -> None:
        self._inbox, self._outbox = inbox, outbox
        self._inbox_ready, self._outbox_ready = inbox_ready, outbox_ready
        self.channel_info = f"in-process pair {channel!r}"
        super().__init__(channel=channel)

    @classmethod
    def pair(cls, channel: str) -> tuple["InProcessBus", "InProcessBus"]:
        a_to_b: deque[can.Message] = deque()
        b_to_a: deque[can.Message] = deque()
        a_ready, b_ready = threading.Condition(), threading.Condition()
        return (cls(channel, b_to_a, a_to_b, a_ready, b_ready),
                cls(channel, a_to_b, b_to_a, b_ready, a_ready))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._outbox_ready:
            self._outbox.append(msg)
            self._outbox_ready.notify()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return self._inbox.popleft(), False  # the common case, without taking the lock
        except IndexError:
            if timeout is not None and timeout <= 0:
                return None, False
        with self._inbox_ready:
            if not self._inbox_ready.wait_for(lambda: self._inbox, timeout):
                return None, False
            return self._inbox.popleft(), False
