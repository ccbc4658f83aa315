"""Connection strings for the MAVLink link (pure parsing, no I/O).

Grammar::

    serial:DEVICE:BAUD[:rtscts]     e.g. serial:/dev/ttyAMA0:921600:rtscts (a Pi's UART)
    udpout:HOST:PORT                we send to HOST:PORT (SITL, mavlink-router's UDP server)
    udpin:HOST:PORT                 we listen on HOST:PORT and answer whoever sent last
    tcp:HOST:PORT                   we connect to HOST:PORT (SITL's TCP port)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

LinkKind = Literal["serial", "udpout", "udpin", "tcp"]

_STANDARD_BAUDS = (
    9600,
    19200,
    38400,
    57600,
    115200,
    230400,
    460800,
    500000,
    576000,
    921600,
    1000000,
    1500000,
    2000000,
    3000000,
)


class UrlError(ValueError):
    """A connection string that does not follow the grammar (the message says what is wrong)."""


@dataclass(frozen=True)
class LinkUrl:
    kind: LinkKind
    target: str  # serial device path, or host
    number: int  # baud rate (serial) or port
    rtscts: bool = False

    def __str__(self) -> str:
        tail = ":rtscts" if self.rtscts else ""
        return f"{self.kind}:{self.target}:{self.number}{tail}"


def parse_url(url: str) -> LinkUrl:
    kind, sep, rest = url.partition(":")
    if not sep or kind not in ("serial", "udpout", "udpin", "tcp"):
        raise UrlError(
            f"{url!r}: expected serial:DEVICE:BAUD[:rtscts], udpout:HOST:PORT, "
            "udpin:HOST:PORT or tcp:HOST:PORT"
        )
    if kind == "serial":
        rtscts = False
        if rest.endswith(":rtscts"):
            rest, rtscts = rest[: -len(":rtscts")], True
        device, sep, baud_s = rest.rpartition(":")
        if not sep or not device:
            raise UrlError(f"{url!r}: expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyAMA0:921600")
        if not baud_s.isdigit() or int(baud_s) not in _STANDARD_BAUDS:
            raise UrlError(f"{url!r}: baud {baud_s!r} is not one of {', '.join(map(str, _STANDARD_BAUDS))}")
        return LinkUrl("serial", device, int(baud_s), rtscts)
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host:
        raise UrlError(f"{url!r}: expected {kind}:HOST:PORT, e.g. {kind}:127.0.0.1:14550")
    if not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
        raise UrlError(f"{url!r}: port {port_s!r} must be an integer in [1, 65535]")
    return LinkUrl(kind, host, int(port_s))  # type: ignore[arg-type]
