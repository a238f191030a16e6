"""Byte-rate pacing: when bytes would have crossed a serial line at a given baud.

A pty moves bytes at once; a 9600 baud 8N2 line moves one byte per 11/9600 s. The
emulator holds to that rate on both directions (full duplex, each its own clock): a
command takes effect when its last byte would have arrived, and a reply is handed to
the pty when its last byte would have left. baud 0 means no pacing.
"""

from __future__ import annotations

import time


class WireClock:
    def __init__(self, baud: int = 0, bits_per_byte: int = 11):
        if baud < 0 or bits_per_byte < 2:
            raise ValueError(f"baud must be >= 0 (0 = unpaced) and bits_per_byte >= 2, got {baud}, {bits_per_byte}")
        self.byte_time_s = bits_per_byte / baud if baud else 0.0
        self.rx_until = 0.0
        self.tx_until = 0.0

    def received(self, n_bytes: int, seen_at: float) -> float:
        """Time the last of n bytes, written at seen_at, would have arrived."""
        start = max(seen_at, self.rx_until) if self.byte_time_s else seen_at
        self.rx_until = start + n_bytes * self.byte_time_s
        return self.rx_until

    def sent(self, n_bytes: int, ready_at: float) -> float:
        """Time the last of n bytes, ready to go at ready_at, would have left."""
        start = max(ready_at, self.tx_until) if self.byte_time_s else ready_at
        self.tx_until = start + n_bytes * self.byte_time_s
        return self.tx_until

    def reset(self):
        self.rx_until = self.tx_until = 0.0


SPIN_S = 0.0003  # busy-wait the last fraction of a wait: sleep() overshoots ~0.1 ms


def sleep_until(t: float, clock=time.monotonic):
    while True:
        remaining = t - clock()
        if remaining <= 0:
            return
        if remaining > SPIN_S:
            time.sleep(remaining - SPIN_S)
