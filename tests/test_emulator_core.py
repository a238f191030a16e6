"""The serial emulator's pure core: protocol answers from the simulator, pty, faults, pacing."""

import json
import os
import time

import pytest

from khepera_protocol.protocol import LinkError, parse_reply
from khepera_driver.transport import SerialTransport
from khepera_sim.emulator import EmulatedKhepera, FaultConfig, FaultInjector, SerialEmulator
from khepera_sim.emulator.wire import WireClock
from khepera_common.model import NoiseModel
from khepera_sim.simulator import Simulator
from khepera_common.world import load_world

EXACT = NoiseModel(ir_sd=0.0, wheel_sd_units=0.0)


def wait_until(predicate, timeout=10.0, what="condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def robot():
    return EmulatedKhepera(Simulator(load_world("arena"), seed=0, noise=EXACT, speed_limit_units=127))


def ask(robot, line, letter):
    return parse_reply(robot.handle(line), letter)


def test_speeds_drive_the_encoders_by_ten_pulses_per_unit_and_step(robot):
    assert ask(robot, b"D,5,-3\n", "D") == ()
    assert robot.command() == (5, -3)
    for _ in range(4):
        robot.step()
    # 1 unit = 1 pulse / 10 ms; a 0.1 s step counts 10 pulses per unit.
    assert ask(robot, b"H\n", "H") == (4 * 50, 4 * -30)
    assert ask(robot, b"E\n", "E") == (5, -3)
    assert ask(robot, b"G,0,0\n", "G") == ()
    assert ask(robot, b"H\n", "H") == (0, 0)


def test_counters_wrap_at_32_bits(robot):
    ask(robot, b"G,2147483600,0\n", "G")
    ask(robot, b"D,10,0\n", "D")
    robot.step()
    assert ask(robot, b"H\n", "H") == (2147483600 + 100 - 2**32, 0)


def test_proximity_is_the_simulator_reading(robot):
    assert ask(robot, b"N\n", "N") == tuple(int(v) for v in robot.sim.robots[0].proximity)
    ambient = ask(robot, b"O\n", "O")
    assert len(ambient) == 8 and all(480 <= v <= 520 for v in ambient)


def test_position_mode_reaches_its_target(robot):
    ask(robot, b"J,10,64,10,64\n", "J")
    ask(robot, b"C,300,-300\n", "C")
    for _ in range(20):
        robot.step()
    assert ask(robot, b"H\n", "H") == (300, -300)
    assert ask(robot, b"K\n", "K")[0:2] == (1, 1)
    ask(robot, b"D,0,0\n", "D")
    assert ask(robot, b"K\n", "K") == (0, 0, 0, 0, 0, 0)


def test_leds_bus_adc_pid_pwm_versions(robot):
    ask(robot, b"L,1,1\n", "L")
    ask(robot, b"L,0,2\n", "L")
    assert robot.leds == [1, 1]
    ask(robot, b"L,0,2\n", "L")
    assert robot.leds == [0, 1]
    ask(robot, b"W,42,7\n", "W")
    assert ask(robot, b"R,7\n", "R") == (42,)
    assert ask(robot, b"I,3\n", "I") == (512,)
    ask(robot, b"A,1,2,3\n", "A")
    ask(robot, b"F,4,5,6\n", "F")
    assert robot.speed_pid == (1, 2, 3) and robot.position_pid == (4, 5, 6)
    ask(robot, b"P,255,-255\n", "P")
    assert robot.command() == (127, -127)
    assert ask(robot, b"B\n", "B") == ("5.02", "5.01")


@pytest.mark.parametrize(
    "line,reply",
    [
        (b"X\n", b"z,Command not found\r\n"),
        (b"\xff\xfe\n", b"z,Command not found\r\n"),
        (b"D,5\n", b"z,Protocol error\r\n"),
        (b"D,200,0\n", b"z,Protocol error\r\n"),
        (b"I,9\n", b"z,Protocol error\r\n"),
        (b"T,1,B\n", b"z,No turret 1\r\n"),
    ],
)
def test_bad_commands_get_an_error_line_and_change_nothing(robot, line, reply):
    assert robot.handle(line) == reply
    assert robot.command() == (0, 0)


def test_blank_lines_get_no_reply(robot):
    assert robot.handle(b"\r\n") is None


# --- faults -----------------------------------------------------------------------------
def test_fault_draws_repeat_from_a_seed():
    cfg = FaultConfig(drop_rate=0.2, corrupt_rate=0.2, garbage_rate=0.2, wrong_echo_rate=0.2, delay_rate=0.3)
    inj1, inj2 = FaultInjector(cfg, seed=3), FaultInjector(cfg, seed=3)
    assert [inj1.plan(b"h,1,2\r\n") for _ in range(50)] == [inj2.plan(b"h,1,2\r\n") for _ in range(50)]
    faults = {inj1.plan(b"h,1,2\r\n")[2] for _ in range(200)}
    assert {"dropped", "corrupted", "garbage line", "wrong echo", ""} <= {f.split(",")[0] for f in faults}


def test_no_fault_passes_replies_through():
    assert FaultInjector().plan(b"d\r\n") == (0.0, [b"d\r\n"], "")


@pytest.mark.parametrize(
    "kwargs,words",
    [
        ({"drop_rate": 1.5}, "drop_rate must be a probability"),
        ({"delay_s": -1.0}, "delay_s must be in"),
        ({"error_rate": float("nan")}, "error_rate"),
    ],
)
def test_fault_config_says_what_is_wrong(kwargs, words):
    with pytest.raises(ValueError, match=words):
        FaultConfig(**kwargs)


# --- pty, pacing, line settings, cable ---------------------------------------------------
@pytest.fixture
def emulator(tmp_path, robot):
    emu = SerialEmulator(
        robot, str(tmp_path / "dev" / "ttyKH0"), baud=9600, real_time=False, event_log=str(tmp_path / "events.jsonl")
    )
    emu.start()
    yield emu
    emu.stop()


def events(tmp_path):
    path = tmp_path / "events.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_the_link_names_the_pty_and_exchanges_are_logged(emulator, tmp_path):
    assert os.path.islink(emulator.link_path) and os.readlink(emulator.link_path).startswith("/dev/pts/")
    tr = SerialTransport(emulator.link_path, 9600)
    tr.open()
    tr.write(b"D,3,4\n")
    assert tr.read_line(2.0) == b"d\r\n"
    tr.close()
    wait_until(lambda: any(e.get("rx") == "D,3,4" for e in events(tmp_path)), what="the logged exchange")
    entry = next(e for e in events(tmp_path) if e.get("rx") == "D,3,4")
    assert entry["tx"] == "d" and entry["reply"] == "d" and entry["fault"] == ""


def test_replies_take_at_least_the_wire_time_of_their_bytes(emulator):
    tr = SerialTransport(emulator.link_path, 9600)
    tr.open()
    t0 = time.monotonic()
    tr.write(b"N\n")
    line = tr.read_line(5.0)
    elapsed = time.monotonic() - t0
    tr.close()
    # 2 bytes out + the reply back, 11 bits each (8N2 + start bit) at 9600 baud: a lower bound.
    assert elapsed >= (2 + len(line)) * 11 / 9600 * 0.98


def test_wire_clock_serialises_bytes():
    w = WireClock(9600, 11)
    assert w.received(10, 0.0) == pytest.approx(10 * 11 / 9600)
    assert w.received(10, 0.0) == pytest.approx(20 * 11 / 9600)  # back to back: queued behind the first
    assert w.sent(5, 1.0) == pytest.approx(1.0 + 5 * 11 / 9600)
    assert WireClock(0).sent(1000, 2.0) == 2.0


def test_a_client_at_the_wrong_baud_hears_garbage(emulator, tmp_path):
    tr = SerialTransport(emulator.link_path, 115200, stop_bits=1)
    tr.open()
    tr.write(b"D,9,9\n")
    line = tr.read_line(2.0)
    tr.close()
    assert line is None or not line.startswith(b"d")
    assert emulator.robot.command() == (0, 0)
    wait_until(
        lambda: any(e.get("event") == "line settings mismatch" for e in events(tmp_path)), what="the mismatch event"
    )
    e = next(e for e in events(tmp_path) if e.get("event") == "line settings mismatch")
    assert e["client"] == "115200 8N1" and e["robot"] == "9600 8N2"


def test_pulling_the_cable_removes_the_link_and_plugging_makes_a_new_device(emulator, tmp_path):
    first = emulator.device
    tr = SerialTransport(emulator.link_path, 9600)
    tr.open()
    emulator.disconnect()
    assert not os.path.lexists(emulator.link_path)
    with pytest.raises(LinkError):
        tr.read_line(1.0)
    tr.close()
    emulator.connect()
    assert os.path.lexists(emulator.link_path)
    tr.open()
    tr.write(b"B\n")
    assert tr.read_line(2.0) == b"b,5.02,5.01\r\n"
    tr.close()
    kinds = [e.get("event") for e in events(tmp_path) if "event" in e]
    assert kinds.count("connected") == 2 and kinds.count("disconnected") == 1
    assert first.startswith("/dev/pts/")


def test_scheduled_cable_pulls(tmp_path, robot):
    emu = SerialEmulator(robot, str(tmp_path / "ttyS"), baud=0, real_time=False)
    emu.schedule = (0.2, 0.2)
    with emu:
        wait_until(lambda: not os.path.lexists(emu.link_path), what="the scheduled disconnect")
        wait_until(lambda: os.path.lexists(emu.link_path), what="the scheduled reconnect")
    assert emu.counters["disconnects"] >= 1


def test_the_robot_clock_steps_in_real_time(tmp_path, robot):
    with SerialEmulator(robot, str(tmp_path / "ttyR"), baud=0, real_time=True):
        wait_until(lambda: robot.sim.step_count >= 3, what="three steps")
