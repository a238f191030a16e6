"""The in-process emulated Khepera II on a real pty that the protocol and driver-core
tests talk to: noise-free, the arena world, 115200 baud, not paced in real time.

A test module takes the fixture `emulator` with `from emulator_rig import emulator_fixture`:
the function has its own name so that the test arguments named `emulator` do not shadow an
imported name (pyflakes' F811)."""

import pytest

from khepera_sim.emulator import EmulatedKhepera, SerialEmulator
from khepera_common.model import NoiseModel
from khepera_sim.simulator import Simulator
from khepera_common.world import load_world

EXACT = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)


@pytest.fixture(name="emulator")
def emulator_fixture(tmp_path):
    sim = Simulator(load_world("arena"), seed=0, noise=EXACT, speed_limit_units=127)
    emu = SerialEmulator(
        EmulatedKhepera(sim),
        str(tmp_path / "ttyKH0"),
        baud=115200,
        real_time=False,
        event_log=str(tmp_path / "events.jsonl"),
    )
    emu.start()
    yield emu
    emu.stop()
