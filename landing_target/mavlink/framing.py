"""MAVLink framing that resynchronises at once after garbage.

pymavlink's (and the C library's) byte parser trusts the length byte after any start marker: a
random 0xFD in line noise that claims 250 bytes swallows the next 250 bytes, real packets
included, before its CRC fails. On a quiet link (1 Hz heartbeats) that silences the autopilot
for seconds. :class:`Framer` instead tries every start marker: a complete frame whose CRC
(with the message's CRC_EXTRA) checks out is taken, even if an earlier marker is still waiting
for bytes - that earlier marker was noise. The bytes skipped are counted.

Frames of message ids the dialect does not know cannot be CRC-checked (no CRC_EXTRA); they are
treated as noise, so line noise never turns into phantom messages.
"""

from __future__ import annotations

from typing import Any

_V1, _V2 = 0xFE, 0xFD
_MAX_BUFFER = 8192


def _frame_len(buf: bytearray, i: int) -> int | None:
    """Total length of the frame starting at ``buf[i]``, or None if its header is incomplete."""
    magic = buf[i]
    if magic == _V2:
        if len(buf) - i < 3:
            return None
        signed = buf[i + 2] & 0x01
        return 10 + buf[i + 1] + 2 + (13 if signed else 0)
    if len(buf) - i < 2:
        return None
    return 6 + buf[i + 1] + 2


class Framer:
    def __init__(self, mav: Any) -> None:
        self._mav = mav
        self._buf = bytearray()
        self.bad_bytes = 0
        self.bad_frames = 0
        self.frames = 0

    def _try(self, i: int, n: int) -> Any | None:
        frame = self._buf[i : i + n]
        try:
            msg = self._mav.decode(frame)
        except Exception:  # MAVError for a bad CRC, struct errors from a mangled payload
            return None
        if msg.get_type().startswith("UNKNOWN"):
            return None
        return msg

    def feed(self, data: bytes) -> list[Any]:
        buf = self._buf
        buf.extend(data)
        out: list[Any] = []
        start = 0
        while True:
            i = self._next_marker(start)
            if i < 0:
                self._skip(len(buf))
                break
            n = _frame_len(buf, i)
            if n is None or i + n > len(buf):
                # Incomplete: either a real frame still arriving or noise claiming a long length.
                # A complete valid frame at a later marker settles it.
                j, msg, m = self._later_valid(i + 1)
                if msg is None:
                    self._skip(i)
                    break
                self._skip(j)
                out.append(msg)
                self._consume(m)
                start = 0
                continue
            msg = self._try(i, n)
            if msg is None:
                self._skip(i + 1)
                self.bad_frames += 1
                start = 0
                continue
            self._skip(i)
            out.append(msg)
            self._consume(n)
            start = 0
        if len(buf) > _MAX_BUFFER:  # cannot happen with valid lengths; a bound all the same
            self._skip(len(buf) - _MAX_BUFFER)
        self.frames += len(out)
        return out

    def _next_marker(self, start: int) -> int:
        buf = self._buf
        a = buf.find(_V2, start)
        b = buf.find(_V1, start)
        if a < 0:
            return b
        if b < 0:
            return a
        return min(a, b)

    def _later_valid(self, start: int) -> tuple[int, Any | None, int]:
        i = self._next_marker(start)
        while i >= 0:
            n = _frame_len(self._buf, i)
            if n is not None and i + n <= len(self._buf):
                msg = self._try(i, n)
                if msg is not None:
                    return i, msg, n
            i = self._next_marker(i + 1)
        return -1, None, 0

    def _skip(self, n: int) -> None:
        """Drop ``n`` leading bytes that were not part of any frame."""
        if n > 0:
            self.bad_bytes += n
            del self._buf[:n]

    def _consume(self, n: int) -> None:
        del self._buf[:n]
