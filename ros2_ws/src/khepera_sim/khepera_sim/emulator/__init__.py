"""A virtual Khepera II behind a pseudo-terminal (pure core of `serial_emulator`).

robot.py   the protocol server over the reference Simulator (EmulatedKhepera)
faults.py  injected faults: dropped, corrupted, mis-echoed, refused, late replies
wire.py    byte-rate pacing at a given baud
pty_port.py the pty pair under a stable device link, pulled and plugged back on demand
server.py  SerialEmulator: ties them together with a serving and a clock thread
"""

from .faults import FaultConfig, FaultInjector
from .robot import EmulatedKhepera
from .server import SerialEmulator

__all__ = ["EmulatedKhepera", "FaultConfig", "FaultInjector", "SerialEmulator"]
