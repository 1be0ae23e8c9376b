"""`tcp://host:port` — a robot, or a serial-to-TCP bridge (ser2net, an ESP32), on TCP.

The first connection is made when the link starts (LinkError if refused or unreachable);
after that a dropped connection behaves like a vanished serial port: LOST → RECONNECTING
with back-off → CONNECTED (see `base.StreamLink`). On a shared `LinkHub` the socket is
non-blocking and reconnects are non-blocking connects to the address resolved at the first
connection (so a slow DNS lookup never stalls the hub).
"""
from __future__ import annotations

import errno
import os
import socket

from .base import LinkError, StreamLink

CONNECT_TIMEOUT_S = 3.0
READ_TIMEOUT_S = 0.005
READ_MAX = 65536


class PeerClosed(ConnectionError):
    """The other end closed the connection (recv returned nothing)."""

    def __init__(self):
        super().__init__("connection closed by the robot")


class TcpLink(StreamLink):
    scheme = "tcp"
    stream_errors = (OSError,)  # includes ConnectionError, socket.timeout, PeerClosed
    hub_capable = True
    waits_until_due = True   # recv returns at once when select() says readable

    def __init__(self, uri: str, host: str, port: int, **kwargs):
        super().__init__(uri, **kwargs)
        self.host = host
        self.port = port
        self._peer: tuple[str, int] | None = None  # the address the first connection reached

    @classmethod
    def from_uri(cls, uri, parts, options) -> TcpLink:
        try:
            host, port = parts.hostname, parts.port
        except ValueError:
            host, port = None, None
        if not host or not port:
            raise LinkError(f"expected tcp://host:port, got {uri!r}")
        return cls(uri, host, port)

    def describe(self) -> str:
        return f"{self.host}:{self.port}"

    def _connect(self):
        try:
            sock = socket.create_connection((self.host, self.port), timeout=CONNECT_TIMEOUT_S)
        except OSError as exc:
            raise LinkError(f"cannot connect to {self.describe()}: {self.reason(exc)}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(READ_TIMEOUT_S)
        self._peer = sock.getpeername()[:2]
        return sock

    def _read(self, sock) -> bytes:
        try:
            data = sock.recv(READ_MAX)
        except (TimeoutError, BlockingIOError):
            return b""
        if not data:
            raise PeerClosed()
        return data

    def _send(self, sock, data: bytes) -> None:
        sock.settimeout(1.0)  # a send may wait a little for a slow peer, never for ever
        try:
            sock.sendall(data)
        finally:
            sock.settimeout(READ_TIMEOUT_S)

    def _disconnect(self, sock) -> None:
        sock.close()

    # -- on a shared hub ----------------------------------------------------------------
    def _hub_prepare(self, sock) -> None:
        sock.setblocking(False)

    def _hub_read(self, sock) -> bytes:
        try:
            data = sock.recv(READ_MAX)
        except BlockingIOError:
            return b""
        if not data:
            raise PeerClosed()
        return data

    def _hub_send(self, sock, data: bytes) -> int:
        try:
            return sock.send(data)
        except BlockingIOError:
            return 0

    def _hub_connect(self):
        host, port = self._peer or (self.host, self.port)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setblocking(False)
        code = sock.connect_ex((host, port))
        if code not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK):
            sock.close()
            raise LinkError(
                f"cannot connect to {self.describe()}: {os.strerror(code)} (errno {code})"
            )
        return sock, code != 0

    def _hub_connected(self, sock) -> None:
        code = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if code:
            sock.close()
            raise LinkError(
                f"cannot connect to {self.describe()}: {os.strerror(code)} (errno {code})"
            )
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
