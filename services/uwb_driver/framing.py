"""Line framing of the Qorvo UART byte stream, with a bounded buffer (pure: bytes in, lines out).

Lines end with LF (the firmware sends CR LF; a lone CR is also accepted as an end). A line longer than
``max_line_bytes`` is dropped whole (up to its next end) and counted in ``overlong``; the buffer never grows
beyond that bound, whatever arrives.
"""

from __future__ import annotations

import re

_ENDS = re.compile(rb"\r\n|\n|\r")


class LineFramer:
    """Splits chunks of bytes into lines (without their end), dropping and counting overlong ones."""

    def __init__(self, max_line_bytes: int = 4096) -> None:
        if max_line_bytes < 16:
            raise ValueError("max_line_bytes must be at least 16")
        self.max_line_bytes = max_line_bytes
        self._buf = bytearray()
        self._discarding = False  # inside an overlong line: drop everything up to its end
        self._pending_cr = False  # the previous chunk ended with CR: a leading LF belongs to it
        self.overlong = 0  # lines dropped for being too long
        self.lines = 0  # lines returned

    def feed(self, data: bytes) -> list[bytes]:
        """Returns the complete lines that ``data`` ends (empty lines are skipped)."""
        if not data:
            return []
        if self._pending_cr and data[:1] == b"\n":
            data = data[1:]
        self._pending_cr = data[-1:] == b"\r"
        out: list[bytes] = []
        pos = 0
        for m in _ENDS.finditer(data):
            piece = data[pos : m.start()]
            pos = m.end()
            if self._discarding:
                self._discarding = False
                self._buf.clear()
                continue
            if self._buf:
                self._buf += piece
                line = bytes(self._buf)
                self._buf.clear()
            else:
                line = bytes(piece)
            if len(line) > self.max_line_bytes:
                self.overlong += 1
                continue
            if line:
                out.append(line)
        rest = data[pos:]
        if rest and not self._discarding:
            if len(self._buf) + len(rest) > self.max_line_bytes:
                self.overlong += 1
                self._discarding = True
                self._buf.clear()
            else:
                self._buf += rest
        self.lines += len(out)
        return out

    def reset(self) -> None:
        """Forgets a partial line (after a reconnect)."""
        self._buf.clear()
        self._discarding = False
        self._pending_cr = False

    @property
    def buffered(self) -> int:
        """Bytes of the partial line held now (always <= max_line_bytes)."""
        return len(self._buf)
