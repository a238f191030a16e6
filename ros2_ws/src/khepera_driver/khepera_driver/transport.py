"""Serial transport for the Khepera II on pyserial: one port, line reads with a deadline.

pyserial opens and configures the port (baud, data bits, parity, stop bits, exclusive
lock); reads go through select() on its file descriptor with our own line buffer, so that
one reply costs one or two system calls (pyserial's read_until reads byte by byte, and
changing its timeout re-applies the whole termios configuration every time).

Every failure of the port itself (missing, unplugged, I/O error, end of file) is raised
as protocol.LinkError, so the driver core never sees a pyserial type.
"""

from __future__ import annotations

import errno
import os
import select
import time

import serial

from khepera_protocol.protocol import BAUDS, KHEPERA_BAUDS, MAX_LINE_BYTES, LinkError

PARITIES = {
    "N": serial.PARITY_NONE,
    "E": serial.PARITY_EVEN,
    "O": serial.PARITY_ODD,
    "M": serial.PARITY_MARK,
    "S": serial.PARITY_SPACE,
}


def check_line_settings(baud, data_bits, parity, stop_bits):
    """ValueError saying what is wrong with a serial line setting, or None."""
    if baud not in BAUDS:
        raise ValueError(f"baud must be one of {BAUDS} (the Khepera II speaks {KHEPERA_BAUDS}), got {baud!r}")
    if data_bits not in (5, 6, 7, 8):
        raise ValueError(f"data_bits must be 5, 6, 7 or 8, got {data_bits!r}")
    if parity not in PARITIES:
        raise ValueError(f"parity must be one of {'/'.join(PARITIES)}, got {parity!r}")
    if stop_bits not in (1, 2):
        raise ValueError(f"stop_bits must be 1 or 2, got {stop_bits!r}")


def bits_per_byte(data_bits=8, parity="N", stop_bits=2) -> int:
    """Bits one byte takes on the wire: start bit + data + parity + stop (8N2: 11)."""
    return 1 + data_bits + (0 if parity == "N" else 1) + stop_bits


class SerialTransport:
    """A Khepera II serial port. open() may be called again after close() (reconnect)."""

    def __init__(
        self,
        port: str,
        baud: int = 9600,
        data_bits: int = 8,
        parity: str = "N",
        stop_bits: int = 2,
        write_timeout_s: float = 1.0,
    ):
        if not isinstance(port, str) or not port:
            raise ValueError("port must be a device path such as /dev/ttyUSB0")
        check_line_settings(baud, data_bits, parity, stop_bits)
        self.port, self.baud, self.data_bits, self.parity, self.stop_bits = port, baud, data_bits, parity, stop_bits
        self.write_timeout_s = write_timeout_s
        self._ser = None
        self._fd = None
        self._buf = bytearray()

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    def describe(self) -> str:
        return f"{self.port} {self.baud} {self.data_bits}{self.parity}{self.stop_bits}"

    def open(self):
        self.close()
        try:
            self._ser = serial.Serial(
                port=self.port,
                baudrate=self.baud,
                bytesize=self.data_bits,
                parity=PARITIES[self.parity],
                stopbits=serial.STOPBITS_TWO if self.stop_bits == 2 else serial.STOPBITS_ONE,
                timeout=0,
                write_timeout=self.write_timeout_s,
                xonxoff=False,
                rtscts=False,
                exclusive=True,
            )
        except (serial.SerialException, OSError, ValueError) as e:
            self._ser = None
            raise LinkError(f"cannot open {self.describe()}: {e}") from None
        self._fd = self._ser.fileno()
        self._buf.clear()
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError) as e:
            self.close()
            raise LinkError(f"cannot flush {self.port}: {e}") from None

    def close(self):
        ser, self._ser, self._fd = self._ser, None, None
        self._buf.clear()
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def _require_open(self):
        if self._ser is None:
            raise LinkError(f"{self.port} is not open")

    def write(self, data: bytes):
        self._require_open()
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError) as e:
            raise LinkError(f"write to {self.port} failed: {e}") from None

    def _read_some(self, timeout_s: float) -> bool:
        """Read what is there within timeout_s into the buffer; False on timeout."""
        try:
            ready, _, _ = select.select([self._fd], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError) as e:
            raise LinkError(f"{self.port}: {e}") from None
        if not ready:
            return False
        try:
            chunk = os.read(self._fd, 4096)
        except BlockingIOError:
            return False
        except OSError as e:
            if e.errno == errno.EINTR:
                return False
            raise LinkError(f"read from {self.port} failed: {e}") from None
        if not chunk:
            raise LinkError(f"{self.port}: end of file (device disconnected)")
        self._buf += chunk
        return True

    def read_line(self, timeout_s: float) -> bytes | None:
        """The next line (with its terminator) within timeout_s, or None.

        A run of MAX_LINE_BYTES without LF is returned as one (garbage) line, so a
        babbling line can't grow the buffer without bound.
        """
        self._require_open()
        deadline = time.monotonic() + timeout_s
        while True:
            i = self._buf.find(b"\n", 0, MAX_LINE_BYTES)
            if i >= 0 or len(self._buf) >= MAX_LINE_BYTES:
                end = i + 1 if i >= 0 else MAX_LINE_BYTES
                line = bytes(self._buf[:end])
                del self._buf[:end]
                return line
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            self._read_some(remaining)

    def reset_input(self):
        """Drop buffered input (late replies, garbage) before a resend."""
        self._require_open()
        self._buf.clear()
        while self._read_some(0.0):
            self._buf.clear()
