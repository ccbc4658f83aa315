"""Byte links for MAVLink: serial (pyserial), UDP out/in and TCP, plus reconnection.

Every low-level failure (OSError, serial.SerialException, socket errors) is turned into
:class:`~landing_target.errors.LinkError` here, once; :class:`Link` catches that, marks the link
down, logs the change once and reopens it with exponential back-off (capped at 1 s, so sending
resumes well within 2 s of the port or peer coming back).

``udpin`` answers whoever sent last until an autopilot is chosen, then only that autopilot's
address (:meth:`Link.prefer_peer`); once it is verified (it answered our parameter reads) the
link is locked to that address (:meth:`Link.lock_peer`) and datagrams from any other sender are
dropped and counted (``foreign_datagrams``). Bound to 0.0.0.0 (any address but loopback), it
warns at open that any host on the network can reach it.

All reads and writes are non-blocking (a serial write may wait at most ``write_timeout_s``, for
hardware flow control), so the pipeline thread never stalls on the link.
"""

from __future__ import annotations

import errno
import logging
import os
import select
import socket
import time
from typing import Any, Protocol

from landing_target.errors import LinkError
from landing_target.model.link_url import LinkUrl, parse_url

log = logging.getLogger(__name__)

_READ_CHUNK = 4096


Source = tuple[str, int] | None  # where a datagram came from (None: a stream, one peer)


class Transport(Protocol):
    def open(self) -> None: ...
    def close(self) -> None: ...
    def read(self) -> bytes: ...
    def write(self, data: bytes) -> bool: ...


def read_sources(transport: Transport) -> list[tuple[Source, bytes]]:
    """What arrived, cut by sender where the transport knows senders (UDP), else one chunk."""
    reader = getattr(transport, "read_datagrams", None)
    if reader is not None:
        chunks: list[tuple[Source, bytes]] = reader()
        return chunks
    data = transport.read()
    return [(None, data)] if data else []


class SerialTransport:
    """A serial port through pyserial (a UART, a USB CDC device, a pseudo-terminal)."""

    def __init__(self, device: str, baud: int, rtscts: bool = False, write_timeout_s: float = 0.05) -> None:
        self.device, self.baud, self.rtscts = device, baud, rtscts
        self.write_timeout_s = write_timeout_s
        self._port: Any = None

    def open(self) -> None:
        import serial  # lazily: only serial links need pyserial

        try:
            self._port = serial.Serial(
                self.device,
                self.baud,
                rtscts=self.rtscts,
                timeout=0,
                write_timeout=self.write_timeout_s,
                exclusive=True,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.device}: {exc}") from exc

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except Exception:  # closing a vanished device may fail; it is gone either way
                log.debug("closing %s failed", self.device, exc_info=True)

    def read(self) -> bytes:
        import serial

        if self._port is None:
            raise LinkError(f"{self.device} is not open")
        try:
            waiting = self._port.in_waiting
            data: bytes = self._port.read(max(waiting, 1))
            return data
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"{self.device}: read failed: {exc}") from exc

    def write(self, data: bytes) -> bool:
        import serial

        if self._port is None:
            raise LinkError(f"{self.device} is not open")
        try:
            self._port.write(data)
            return True
        except serial.SerialTimeoutException as exc:
            raise LinkError(f"{self.device}: write timed out (flow control holding?)") from exc
        except (serial.SerialException, OSError) as exc:
            raise LinkError(f"{self.device}: write failed: {exc}") from exc


class UdpTransport:
    """UDP: ``udpout`` sends to a fixed peer, ``udpin`` binds and answers the last sender."""

    def __init__(self, host: str, port: int, listen: bool) -> None:
        self.host, self.port, self.listen = host, port, listen
        self._sock: socket.socket | None = None
        self._peer: tuple[str, int] | None = None if listen else (host, port)
        self._preferred = False  # udpin: the peer is the chosen autopilot's address
        self.locked = False  # udpin: only the peer's datagrams are read
        self.foreign_datagrams = 0
        self._warned_open = False

    def open(self) -> None:
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            if self.listen:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.bind((self.host, self.port))
            self._sock = sock
            loopback = self.host.startswith("127.") or self.host == "localhost"
            if self.listen and not self._warned_open and not loopback:
                self._warned_open = True
                log.warning(
                    "udpin:%s:%d takes datagrams from any host that can reach it: until the autopilot "
                    "answers our parameter reads a stranger could speak first; then only the autopilot's "
                    "address is heard (bind to 127.0.0.1 or a specific address where possible)",
                    self.host,
                    self.port,
                )
        except OSError as exc:
            raise LinkError(f"udp {self.host}:{self.port}: {exc}") from exc

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def read(self) -> bytes:
        return b"".join(data for _, data in self.read_datagrams())

    def read_datagrams(self) -> list[tuple[Source, bytes]]:
        if self._sock is None:
            raise LinkError("udp socket is not open")
        chunks: list[tuple[Source, bytes]] = []
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                # ICMP port unreachable from an earlier send: the peer is not there (yet). UDP has
                # no connection to lose, so this is "silent peer", not a broken link.
                continue
            except OSError as exc:
                raise LinkError(f"udp {self.host}:{self.port}: read failed: {exc}") from exc
            source = (addr[0], addr[1])
            if self.listen and not self.locked:
                if not self._preferred:
                    self._peer = source  # nobody chosen yet: answer whoever spoke last
            elif source != self._peer:
                self.foreign_datagrams += 1
                continue  # only our peer's datagrams
            chunks.append((source, data))
        return chunks

    def prefer_peer(self, source: Source) -> None:
        """udpin: answer ``source`` (the chosen autopilot's address), not whoever spoke last."""
        if self.listen and source is not None and not self.locked:
            self._peer, self._preferred = source, True

    def lock_peer(self, source: Source) -> None:
        """udpin: from now on hear and answer only ``source`` (the verified autopilot)."""
        if self.listen and source is not None:
            self._peer, self._preferred, self.locked = source, True, True

    def unlock_peer(self) -> None:
        if self.listen:
            self._preferred = self.locked = False

    def write(self, data: bytes) -> bool:
        if self._sock is None:
            raise LinkError("udp socket is not open")
        if self._peer is None:
            return False  # udpin: nobody has spoken to us yet
        try:
            self._sock.sendto(data, self._peer)
            return True
        except (BlockingIOError, ConnectionRefusedError):
            return False  # a full buffer or an absent peer: this datagram is lost, the link is not
        except OSError as exc:
            raise LinkError(f"udp {self._peer[0]}:{self._peer[1]}: send failed: {exc}") from exc


class TcpTransport:
    """A TCP client. The connect is non-blocking (a far or dead host must not stall the
    pipeline); reads and writes wait for it, and it fails after ``connect_timeout_s``."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 2.0) -> None:
        self.host, self.port, self.connect_timeout_s = host, port, connect_timeout_s
        self._sock: socket.socket | None = None
        self._connect_deadline: float | None = None

    def open(self) -> None:
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            err = sock.connect_ex((self.host, self.port))
        except OSError as exc:
            raise LinkError(f"tcp {self.host}:{self.port}: {exc}") from exc
        if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            sock.close()
            raise LinkError(f"tcp {self.host}:{self.port}: {os.strerror(err)}")
        self._sock = sock
        self._connect_deadline = None if err == 0 else time.monotonic() + self.connect_timeout_s

    def _connected(self) -> bool:
        if self._sock is None:
            raise LinkError("tcp socket is not open")
        if self._connect_deadline is None:
            return True
        _, writable, _ = select.select([], [self._sock], [], 0)
        if not writable:
            if time.monotonic() > self._connect_deadline:
                raise LinkError(f"tcp {self.host}:{self.port}: connect timed out")
            return False
        err = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            raise LinkError(f"tcp {self.host}:{self.port}: {os.strerror(err)}")
        self._connect_deadline = None
        return True

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def read(self) -> bytes:
        if not self._connected():
            return b""
        assert self._sock is not None
        chunks = []
        while True:
            try:
                data = self._sock.recv(_READ_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                raise LinkError(f"tcp {self.host}:{self.port}: read failed: {exc}") from exc
            if not data:
                raise LinkError(f"tcp {self.host}:{self.port}: closed by the peer")
            chunks.append(data)
        return b"".join(chunks)

    def write(self, data: bytes) -> bool:
        if not self._connected():
            return False
        assert self._sock is not None
        try:
            self._sock.sendall(data)
            return True
        except BlockingIOError:
            return False
        except OSError as exc:
            raise LinkError(f"tcp {self.host}:{self.port}: send failed: {exc}") from exc


def make_transport(url: LinkUrl) -> Transport:
    if url.kind == "serial":
        return SerialTransport(url.target, url.number, url.rtscts)
    if url.kind in ("udpout", "udpin"):
        return UdpTransport(url.target, url.number, listen=url.kind == "udpin")
    return TcpTransport(url.target, url.number)


class Link:
    """A transport that survives its port or peer going away.

    :meth:`poll` reads what has arrived (and reopens a closed link when its back-off has
    passed); :meth:`write` sends. Neither raises: failures mark the link down, are logged once
    per change and counted in ``failures``.
    """

    def __init__(
        self,
        url: str | LinkUrl,
        transport: Transport | None = None,
        min_backoff_s: float = 0.1,
        max_backoff_s: float = 1.0,
    ) -> None:
        self.url = parse_url(url) if isinstance(url, str) else url
        self._transport = transport if transport is not None else make_transport(self.url)
        self.min_backoff_ns = int(min_backoff_s * 1e9)
        self.max_backoff_ns = int(max_backoff_s * 1e9)
        self._backoff_ns = self.min_backoff_ns
        self._retry_at_ns = 0
        self.is_up = False
        self.ups = 0
        self.failures = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self._last_error: str | None = None
        self._closed = False

    def _down(self, exc: LinkError, now_ns: int) -> None:
        self._transport.close()
        self.failures += 1
        if self.is_up or self._last_error != str(exc):
            log.warning("MAVLink link %s down: %s", self.url, exc)
        self.is_up = False
        self._last_error = str(exc)
        self._retry_at_ns = now_ns + self._backoff_ns
        self._backoff_ns = min(self._backoff_ns * 2, self.max_backoff_ns)

    def ensure_open(self, now_ns: int) -> bool:
        if self.is_up:
            return True
        if self._closed or now_ns < self._retry_at_ns:
            return False
        try:
            self._transport.open()
        except LinkError as exc:
            self._down(exc, now_ns)
            return False
        self.is_up = True
        self.ups += 1
        self._backoff_ns = self.min_backoff_ns
        self._last_error = None
        if self.ups > 1:
            log.warning("MAVLink link %s up again", self.url)
        else:
            log.info("MAVLink link %s up", self.url)
        return True

    def poll(self, now_ns: int) -> bytes:
        if not self.ensure_open(now_ns):
            return b""
        try:
            data = self._transport.read()
        except LinkError as exc:
            self._down(exc, now_ns)
            return b""
        self.bytes_in += len(data)
        return data

    def poll_sources(self, now_ns: int) -> list[tuple[Source, bytes]]:
        """As :meth:`poll`, cut by sender (UDP datagrams keep theirs)."""
        if not self.ensure_open(now_ns):
            return []
        try:
            chunks = read_sources(self._transport)
        except LinkError as exc:
            self._down(exc, now_ns)
            return []
        self.bytes_in += sum(len(d) for _, d in chunks)
        return chunks

    def _peer_call(self, name: str, *args: object) -> None:
        fn = getattr(self._transport, name, None)
        if fn is not None:
            fn(*args)

    def prefer_peer(self, source: Source) -> None:
        self._peer_call("prefer_peer", source)

    def lock_peer(self, source: Source) -> None:
        if source is not None and not self.peer_locked:
            log.info("MAVLink link %s locked to the autopilot at %s:%d", self.url, source[0], source[1])
        self._peer_call("lock_peer", source)

    def unlock_peer(self) -> None:
        self._peer_call("unlock_peer")

    @property
    def peer_locked(self) -> bool:
        return bool(getattr(self._transport, "locked", False))

    @property
    def foreign_datagrams(self) -> int:
        return int(getattr(self._transport, "foreign_datagrams", 0))

    def write(self, data: bytes, now_ns: int) -> bool:
        if not self.ensure_open(now_ns):
            return False
        try:
            ok = self._transport.write(data)
        except LinkError as exc:
            self._down(exc, now_ns)
            return False
        if ok:
            self.bytes_out += len(data)
        return ok

    def close(self) -> None:
        self._closed = True
        self.is_up = False
        self._transport.close()
