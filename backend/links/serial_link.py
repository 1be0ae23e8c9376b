"""`serial://` — a robot on a serial port: USB adapter, HC-05 Bluetooth (rfcomm) or COM port.

    serial:///dev/ttyUSB0?baud=115200
    serial:///dev/rfcomm0            an HC-05 bound with `rfcomm bind 0 <address>`
    serial://COM5                    Windows (a bare "COM5" or "/dev/ttyUSB0" works too)
    options: baud=N (default 115200)

Reads use a 5 ms timeout so the session is ticked well inside every 10 ms. Loss and
reconnect behaviour: `base.StreamLink` (a vanished port → LOST → RECONNECTING → CONNECTED).

The port is held exclusively, as strongly as the OS allows: on POSIX pyserial's `flock` (which
only programs that ask for it honour) and the tty's TIOCEXCL flag, with which the kernel
refuses every further open() with EBUSY — except to root (CAP_SYS_ADMIN). Windows opens COM
ports exclusively anyway. A program that opened the port *before* the terminal keeps it;
`backend.loss_bursts` then warns when frames vanish in bursts.
On POSIX the link can also run on a shared `LinkHub` (non-blocking reads and writes on the
port's file descriptor, which pyserial opens with O_NONBLOCK).
"""
from __future__ import annotations

import errno
import logging
import os
import time

import serial

if os.name == "posix":
    import fcntl
    import termios

from .base import LinkError, StreamLink

DEFAULT_BAUD = 115200
READ_TIMEOUT_S = 0.005
READ_MAX = 4096
WRITE_TIMEOUT_S = 0.5  # a write the port has not taken by then: the port is stuck (LOST)

log = logging.getLogger(__name__)


def serial_port_reason(exc: BaseException) -> str:
    """One line saying why a serial port failed, in the user's terms."""
    text = StreamLink.reason(exc)
    # EIO, or pyserial's wording for EOF on a tty: the other end is gone (USB unplugged,
    # Bluetooth dropped, pty closed)
    if getattr(exc, "errno", None) == errno.EIO or "returned no data" in text:
        return f"device disconnected ({text})"
    busy = ("exclusively lock" in text                      # pyserial: the flock was refused
            or getattr(exc, "errno", None) == errno.EBUSY   # the kernel: TIOCEXCL
            # Windows: another program has the COM port
            or "Access is denied" in text)
    if busy:
        return "the port is in use by another program"
    return text


def baud_from_options(uri: str, options: dict) -> int:
    """The ``baud=`` option (default 115200) as a positive int, or a one-line LinkError."""
    value = options.get("baud", DEFAULT_BAUD)
    try:
        baud = int(value)
    except (TypeError, ValueError):
        baud = 0
    if baud <= 0:
        raise LinkError(f"bad baud rate {value!r} in {uri!r}")
    return baud


def port_from_uri(parts) -> str:
    """The device path or name from a split serial:// URI."""
    # serial:///dev/ttyUSB0 → path; serial://COM5 → netloc; serial://dev/ttyUSB0 is forgiven.
    if parts.netloc == "dev":
        return "/dev" + parts.path
    return parts.netloc + parts.path


class SerialLink(StreamLink):
    scheme = "serial"
    # pyserial raises SerialException for EIO on a vanished device, OSError from ioctls.
    stream_errors = (serial.SerialException, OSError)
    # selectors can wait on a POSIX tty; not on a Windows COM handle
    hub_capable = os.name == "posix"
    waits_until_due = os.name == "posix"   # select() on the tty fd; _read is then immediate

    def __init__(self, uri: str, port: str, baud: int = DEFAULT_BAUD, **kwargs):
        super().__init__(uri, **kwargs)
        self.port = port
        self.baud = baud
        self._tiocexcl_warned = False

    @classmethod
    def from_uri(cls, uri, parts, options) -> SerialLink:
        port = port_from_uri(parts)
        if not port:
            raise LinkError(f"no serial port in {uri!r} (expected e.g. serial:///dev/ttyUSB0 or serial://COM5)")
        baud = baud_from_options(uri, options)
        return cls(uri, port, baud)

    def describe(self) -> str:
        return f"{self.port} at {self.baud} baud"

    @staticmethod
    def reason(exc: BaseException) -> str:
        return serial_port_reason(exc)

    def _connect(self):
        if self.port.startswith("/") and not os.path.exists(self.port):
            raise LinkError(f"serial port {self.port} does not exist")
        # exclusive: a second program (or a second link) on the same port would steal bytes
        # from the first; flock makes it fail at open instead (POSIX; Windows ports are
        # exclusive anyway).
        exclusive = {"exclusive": True} if os.name == "posix" else {}
        try:
            ser = serial.Serial(
                self.port, self.baud, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S,
                **exclusive,
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open serial port {self.port}: {self.reason(exc)}") from None
        if os.name == "posix":
            self._set_tiocexcl(ser)
        return ser

    def _set_tiocexcl(self, ser) -> None:
        """TIOCEXCL on the open tty: the kernel itself refuses any further open() (EBUSY) while
        we hold it — flock binds only programs that ask for it. If the driver refuses, say so
        once and go on with the lock alone."""
        try:
            fcntl.ioctl(ser.fileno(), termios.TIOCEXCL)
        except (OSError, AttributeError) as exc:  # AttributeError: no TIOCEXCL on this OS
            if not self._tiocexcl_warned:
                self._tiocexcl_warned = True
                log.warning("serial port %s: cannot make it exclusive (TIOCEXCL: %s); "
                            "only the advisory lock guards it", self.port, self.reason(exc))

    def _read(self, ser) -> bytes:
        waiting = ser.in_waiting
        if waiting:
            return ser.read(min(waiting, READ_MAX))
        first = ser.read(1)  # waits up to READ_TIMEOUT_S for the next byte
        # … and whatever came with it: a chunk reaches the session in one call, not two
        waiting = ser.in_waiting if first else 0
        return first + ser.read(min(waiting, READ_MAX)) if waiting else first

    def _send(self, ser, data: bytes) -> None:
        started = time.monotonic()
        try:
            ser.write(data)
        except serial.SerialTimeoutException:
            # pyserial checks its deadline after each os.write(), so a process stopped inside
            # the call (SIGSTOP, a debugger, a paused VM) comes back "Write timeout" with the
            # bytes written. A port that is really stuck raises at the deadline, not seconds
            # past it: only that one is a lost link.
            if time.monotonic() - started < 2 * WRITE_TIMEOUT_S:
                raise
            log.info("serial port %s: the process was stopped during a write (%.1f s); "
                     "carrying on", self.port, time.monotonic() - started)

    def _disconnect(self, ser) -> None:
        if os.name == "posix":
            try:  # TIOCEXCL belongs to the tty, not to our fd: clear it for the next opener
                fcntl.ioctl(ser.fileno(), termios.TIOCNXCL)
            except (OSError, AttributeError, ValueError):  # a vanished port: gone either way
                pass
        ser.close()

    def _hub_read(self, ser) -> bytes:
        try:
            data = os.read(ser.fileno(), READ_MAX)
        except BlockingIOError:
            return b""
        if not data:  # readable yet empty: the other end hung up (same wording as pyserial)
            raise serial.SerialException("device reports readiness to read but returned no data")
        return data

    def _hub_send(self, ser, data: bytes) -> int:
        try:
            return os.write(ser.fileno(), data)
        except BlockingIOError:
            return 0
