"""A pseudo-terminal pair standing in for the robot's serial port, under a stable name.

The emulator keeps the master side and one slave descriptor of its own (so the master
never sees a hang-up when a client closes the port); clients open `link_path`, a
symbolic link to the slave device (/dev/pts/N), like a udev name for a USB adapter.
close() pulls the cable: the link disappears and clients reading the old device get
end of file; open() plugs a new one in, under the same link_path.

The slave's termios starts at the robot's line settings (raw, baud, 8N2); clients that
configure the port (pyserial does) overwrite them, and line_settings() reads what they set.
"""

from __future__ import annotations

import os
import termios
import tty

BAUD_CONSTANTS = {b: getattr(termios, f"B{b}") for b in (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400)}
SPEED_NAMES = {v: k for k, v in BAUD_CONSTANTS.items()}
SIZE_BITS = {termios.CS5: 5, termios.CS6: 6, termios.CS7: 7, termios.CS8: 8}


class PtyPort:
    def __init__(self, link_path: str, baud: int = 9600, data_bits: int = 8, parity: str = "N", stop_bits: int = 2):
        if not link_path:
            raise ValueError("link_path must name the device link to create, e.g. /tmp/khepera/ttyKH0")
        if baud and baud not in BAUD_CONSTANTS:
            raise ValueError(f"baud must be one of {sorted(BAUD_CONSTANTS)}, got {baud!r}")
        self.link_path = os.path.abspath(link_path)
        self.settings = (baud or 9600, data_bits, parity, stop_bits)
        self.master = self._slave = None
        self.device = None

    @property
    def is_open(self) -> bool:
        return self.master is not None

    def open(self):
        self.close()
        master, slave = os.openpty()
        tty.setraw(slave)
        self._apply_settings(slave)
        self.master, self._slave, self.device = master, slave, os.ttyname(slave)
        os.makedirs(os.path.dirname(self.link_path), exist_ok=True)
        tmp = f"{self.link_path}.{os.getpid()}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(self.device, tmp)
        os.replace(tmp, self.link_path)  # atomic: clients never see a half-made link
        return self.device

    def _apply_settings(self, fd):
        baud, data_bits, parity, stop_bits = self.settings
        attr = termios.tcgetattr(fd)
        cflag = attr[2] & ~(termios.CSIZE | termios.PARENB | termios.PARODD | termios.CSTOPB)
        cflag |= {5: termios.CS5, 6: termios.CS6, 7: termios.CS7, 8: termios.CS8}[data_bits]
        if parity in ("E", "O"):
            cflag |= termios.PARENB | (termios.PARODD if parity == "O" else 0)
        if stop_bits == 2:
            cflag |= termios.CSTOPB
        attr[2] = cflag | termios.CLOCAL | termios.CREAD
        attr[4] = attr[5] = BAUD_CONSTANTS[baud]
        termios.tcsetattr(fd, termios.TCSANOW, attr)

    def line_settings(self) -> tuple:
        """(baud, data_bits, parity, stop_bits) the port is set to now (by whoever set it last)."""
        attr = termios.tcgetattr(self._slave)
        cflag = attr[2]
        parity = "N" if not cflag & termios.PARENB else ("O" if cflag & termios.PARODD else "E")
        return (
            SPEED_NAMES.get(attr[4], attr[4]),
            SIZE_BITS.get(cflag & termios.CSIZE, 0),
            parity,
            2 if cflag & termios.CSTOPB else 1,
        )

    def close(self):
        if self.master is None:
            return
        try:
            if os.path.islink(self.link_path) and os.readlink(self.link_path) == self.device:
                os.unlink(self.link_path)
        except OSError:
            pass
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self._slave = self.device = None
