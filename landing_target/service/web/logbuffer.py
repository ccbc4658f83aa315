"""The last log lines, for the field page: a logging handler over a bounded deque."""

from __future__ import annotations

import collections
import logging

MAX_LINES = 200
MAX_LINE_CHARS = 500


class LogBuffer(logging.Handler):
    """Keeps the newest ``max_lines`` formatted records (each cut to ``MAX_LINE_CHARS``).

    ``emit`` runs on whichever thread logs (the processing thread among them): it formats and
    appends to a deque, which takes no lock of ours, and lines are few (state changes, the
    stats line every few seconds)."""

    def __init__(self, max_lines: int = MAX_LINES, level: int = logging.INFO) -> None:
        super().__init__(level)
        self._lines: collections.deque[str] = collections.deque(maxlen=max_lines)
        self.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
        except Exception:  # a bad format argument must not reach the caller
            text = f"{record.levelname} {record.name}: (unformattable) {record.msg!r}"
        self._lines.append(text[:MAX_LINE_CHARS])

    def lines(self, n: int = MAX_LINES) -> list[str]:
        got = list(self._lines)
        return got[-n:] if n > 0 else []
