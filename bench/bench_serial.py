#!/usr/bin/env python3
"""Command round trips per second over the emulated serial line, against the wire bound.

One round trip is what the driver does each cycle when the command changes: N (read the
proximity sensors) then D,l,r (set the speeds), each waiting for its reply. The bound is
what the line itself allows: every byte of the round trip (both commands, both replies)
takes start bit + 8 data bits + stop bits (11 bits with the vendor's 8N2) at `baud`:

    bound = baud / (bits_per_byte * bytes_per_round_trip)      round trips per second

The emulator runs in its own process (python -m khepera_sim.emulator, the node's core),
paced at the baud rate; the client is the driver's own protocol.Client on the driver's
SerialTransport. Prints medians; asserts nothing.

    source activate.sh && python bench/bench_serial.py [--round-trips 1000] [--baud 9600 115200]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
for pkg in ("khepera_sim", "khepera_driver"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

from khepera_protocol.protocol import Client  # noqa: E402
from khepera_driver.transport import SerialTransport, bits_per_byte  # noqa: E402


def start_emulator(link: str, baud: int, stop_bits: int):
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            [str(ROOT / "ros2_ws" / "src" / p) for p in ("khepera_sim", "khepera_driver")]
            + [os.environ.get("PYTHONPATH", "")]
        ),
    )
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "khepera_sim.emulator",
            "--link",
            link,
            "--baud",
            str(baud),
            "--stop-bits",
            str(stop_bits),
        ],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    line = proc.stdout.readline()
    if "virtual Khepera II" not in line:
        proc.kill()
        raise RuntimeError(f"emulator did not start: {line!r}")
    return proc


def measure(baud: int, round_trips: int, stop_bits: int, warmup: int = 20) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "ttyKH0")
        emu = start_emulator(link, baud, stop_bits)
        try:
            tr = SerialTransport(link, baud=baud, stop_bits=stop_bits)
            tr.open()
            client = Client(tr, retries=0, reply_timeout_s=1.0)
            times, sizes = [], []
            for i in range(warmup + round_trips):
                b0 = client.stats.bytes_out + client.stats.bytes_in
                t0 = time.perf_counter()
                client.request("N")
                client.request("D", 5, 5)
                dt = time.perf_counter() - t0
                if i >= warmup:
                    times.append(dt)
                    sizes.append(client.stats.bytes_out + client.stats.bytes_in - b0)
            tr.close()
        finally:
            emu.terminate()
            emu.wait(5)
    bits = bits_per_byte(8, "N", stop_bits)
    med_t = statistics.median(times)
    med_bytes = statistics.median(sizes)
    bound_t = med_bytes * bits / baud
    return dict(
        baud=baud,
        n=round_trips,
        median_ms=med_t * 1e3,
        p90_ms=sorted(times)[int(0.9 * len(times))] * 1e3,
        rate=1.0 / med_t,
        bytes=med_bytes,
        bound_ms=bound_t * 1e3,
        bound_rate=1.0 / bound_t,
        ratio=bound_t / med_t,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baud", type=int, nargs="+", default=[9600, 115200])
    ap.add_argument("--round-trips", type=int, default=0, help="per baud (default: about 5 s of line time)")
    ap.add_argument("--stop-bits", type=int, choices=(1, 2), default=2)
    a = ap.parse_args(argv)
    print(
        f"N then D round trips, emulator paced at the baud rate, 8N{a.stop_bits} "
        f"({bits_per_byte(8, 'N', a.stop_bits)} bits per byte); goal: >= 90 % of the wire bound"
    )
    print(
        f"{'baud':>7} {'n':>5} {'bytes':>6} {'median ms':>10} {'p90 ms':>8} {'rt/s':>8} "
        f"{'bound ms':>9} {'bound rt/s':>11} {'ratio':>7}"
    )
    for baud in a.baud:
        n = a.round_trips or max(50, int(5.0 * baud / (11 * 45)))
        r = measure(baud, n, a.stop_bits)
        print(
            f"{r['baud']:>7} {r['n']:>5} {r['bytes']:>6.0f} {r['median_ms']:>10.3f} {r['p90_ms']:>8.3f} "
            f"{r['rate']:>8.1f} {r['bound_ms']:>9.3f} {r['bound_rate']:>11.1f} {100 * r['ratio']:>6.1f}%"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
