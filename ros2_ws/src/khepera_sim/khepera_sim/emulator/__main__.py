"""`python -m khepera_sim.emulator --link /tmp/khepera/ttyKH0`: the virtual Khepera II without ROS.

The same core as `ros2 run khepera_sim serial_emulator` (fewer options): for machines
without ROS, for benchmarks, and for trying thesis-era serial clients. Stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from khepera_common.model import DEFAULT_NOISE, NoiseModel
from ..simulator import Simulator
from khepera_common.world import load_world
from . import EmulatedKhepera, FaultConfig, SerialEmulator


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m khepera_sim.emulator", description=__doc__.splitlines()[0])
    ap.add_argument("--link", required=True, help="device link to create")
    ap.add_argument("--world", default="arena")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--baud", type=int, default=9600)
    ap.add_argument("--stop-bits", type=int, choices=(1, 2), default=2)
    ap.add_argument("--no-pace", action="store_true", help="don't hold to the byte rate")
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--event-log", default=None)
    for name in ("drop_rate", "corrupt_rate", "garbage_rate", "wrong_echo_rate", "error_rate", "delay_rate"):
        ap.add_argument("--" + name.replace("_", "-"), type=float, default=0.0)
    a = ap.parse_args(argv)
    try:
        noise = DEFAULT_NOISE if not a.no_noise else NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)
        sim = Simulator(load_world(a.world), seed=a.seed, noise=noise, speed_limit_units=127)
        faults = FaultConfig(a.drop_rate, a.corrupt_rate, a.garbage_rate, a.wrong_echo_rate, a.error_rate, a.delay_rate)
        emu = SerialEmulator(
            EmulatedKhepera(sim, seed=a.seed),
            a.link,
            baud=a.baud,
            stop_bits=a.stop_bits,
            pace=not a.no_pace,
            faults=faults,
            event_log=a.event_log,
        )
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    with emu:
        print(f"virtual Khepera II on {emu.link_path} (-> {emu.device}), {a.baud} 8N{a.stop_bits}", flush=True)
        done.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
