"""The driver's state machine (pure) against the emulated robot over a real pty.

The emulator is stepped by the test (real_time=False) and the core is given its clock
readings (`now`), so watchdog and backoff are checked without waiting for them."""

import json
import math

import pytest

from khepera_driver.driver_core import DriverConfig, DriverCore, LinkState, clamp_command, executed_units
from khepera_driver.transport import SerialTransport
from khepera_sim.emulator import FaultConfig
from khepera_common.model import DEFAULT_MODEL

from emulator_rig import emulator_fixture  # noqa: F401  (the shared pty fixture `emulator`)

FAST = dict(reply_timeout_s=0.05, retries=2)


def received(tmp_path):
    lines = (tmp_path / "events.jsonl").read_text().splitlines()
    return [e["rx"] for e in map(json.loads, lines) if "rx" in e]


def make_core(emulator, **cfg):
    return DriverCore(DriverConfig(**cfg), SerialTransport(emulator.link_path, baud=115200))


@pytest.fixture
def core(emulator):
    c = make_core(emulator, **FAST)
    yield c
    c.shutdown()


def test_connect_handshake_stops_the_robot_and_baselines_the_encoders(core, emulator, tmp_path):
    r = core.cycle(now=0.0)
    assert r.state is LinkState.OK and core.versions == ("5.02", "5.01")
    assert received(tmp_path)[:3] == ["B", "D,0,0", "H"]
    assert r.events[-1][0] == "info" and "connected" in r.events[-1][1]
    r = core.cycle(now=0.1)
    assert r.ok and r.proximity == emulator.robot.proximity() and r.encoders == (0, 0)
    assert core.sent == (0, 0)  # no command yet: stopped, and no D resent


def test_commands_are_clamped_rounded_and_reach_the_robot(core, emulator):
    core.cycle(now=0.0)
    core.set_command(50.0, 4.6, now=0.0)
    r = core.cycle(now=0.1)
    assert r.executed == (20, 5) and emulator.robot.command() == (20, 5)
    with pytest.raises(ValueError, match="left must be a finite number"):
        core.set_command(math.nan, 0.0)
    with pytest.raises(ValueError, match="right must be a finite number"):
        core.set_command(0.0, math.inf)
    assert core.counters["rejected_commands"] == 2
    assert core.cycle(now=0.2).executed == (20, 5)  # the bad commands changed nothing


def test_odometry_integrates_the_encoder_counts(core, emulator):
    core.cycle(now=0.0)
    core.set_command(5, 5, now=0.0)
    core.cycle(now=0.05)
    for _ in range(10):
        emulator.robot.step()
    r = core.cycle(now=0.1)
    assert r.encoders == (500, 500)
    x, y, th = r.odometry.pose
    assert x == pytest.approx(500 * DEFAULT_MODEL.pulse_m, abs=1e-12) and y == 0 and th == 0
    core.set_command(-5, 5, now=0.1)
    core.cycle(now=0.15)
    for _ in range(10):
        emulator.robot.step()
    r = core.cycle(now=0.2)
    assert r.encoders == (0, 1000)
    assert r.odometry.pose[2] == pytest.approx(1000 * DEFAULT_MODEL.pulse_m / DEFAULT_MODEL.wheel_base_m, rel=1e-12)
    assert r.odometry.pose[0] == pytest.approx(x, abs=1e-12)  # turning on the spot


def test_watchdog_stops_the_motors_and_releases_on_the_next_command(core, emulator):
    core.cycle(now=0.0)
    core.set_command(8, 8, now=0.0)
    assert core.cycle(now=0.5).executed == (8, 8)
    r = core.cycle(now=1.2)  # command_timeout_s = 1.0
    assert r.executed == (0, 0) and emulator.robot.command() == (0, 0) and core.watchdog_stopped
    assert any("watchdog" in text for _, text in r.events)
    assert core.diagnostics()[1] == "connected; motors stopped by the command watchdog"
    core.set_command(3, 3, now=1.3)
    assert core.cycle(now=1.4).executed == (3, 3) and not core.watchdog_stopped


def test_watchdog_zero_disables_it(emulator):
    core = make_core(emulator, command_timeout_s=0.0, **FAST)
    core.cycle(now=0.0)
    core.set_command(8, 8, now=0.0)
    assert core.cycle(now=100.0).executed == (8, 8)
    core.shutdown()


def test_a_robot_that_stops_answering_is_told_to_stop_then_the_link_is_reopened(core, emulator, tmp_path):
    core.cycle(now=0.0)
    core.set_command(10, 10, now=0.0)
    core.cycle(now=0.1)
    assert emulator.robot.command() == (10, 10)
    emulator.set_faults(FaultConfig(drop_rate=1.0))  # the robot hears, never answers
    r = core.cycle(now=0.2)
    assert r.state is LinkState.DEGRADED and not r.ok
    assert emulator.robot.command() == (0, 0)  # the stop went through
    assert core.diagnostics()[0] == 1 and "degraded" in core.diagnostics()[1]
    core.cycle(now=0.3)
    r = core.cycle(now=0.4)  # link_lost_after = 3
    assert r.state is LinkState.DISCONNECTED and any("link lost" in t for _, t in r.events)
    assert core.diagnostics()[0] == 2
    emulator.set_faults(FaultConfig())
    core.set_command(10, 10, now=0.45)
    assert core.cycle(now=0.5).state is LinkState.DISCONNECTED  # backoff (0.2 s) not over yet
    assert core.cycle(now=0.7).state is LinkState.OK
    rx = received(tmp_path)
    assert rx[rx.index("B", 3) :][:2] == ["B", "D,0,0"]  # reconnect: stop first
    assert core.cycle(now=0.8).executed == (10, 10)  # then the commanded speeds again


def test_degraded_link_recovers_when_a_cycle_succeeds(core, emulator):
    core.cycle(now=0.0)
    core.set_command(6, 6, now=0.0)
    core.cycle(now=0.1)
    emulator.set_faults(FaultConfig(drop_rate=1.0))
    assert core.cycle(now=0.2).state is LinkState.DEGRADED
    emulator.set_faults(FaultConfig())
    core.set_command(6, 6, now=0.25)
    r = core.cycle(now=0.3)
    assert r.ok and r.state is LinkState.OK and r.executed == (0, 0)  # stopped while degraded
    assert core.cycle(now=0.4).executed == (6, 6)  # resumed


@pytest.mark.parametrize("fault", ["corrupt_rate", "garbage_rate", "wrong_echo_rate", "error_rate"])
def test_line_noise_is_survived_and_counted(emulator, fault):
    core = make_core(emulator, reply_timeout_s=0.05, retries=5)
    core.cycle(now=0.0)
    emulator.set_faults(FaultConfig(**{fault: 0.3}))
    for i in range(1, 21):
        core.set_command(4, -4, now=i * 0.1)
        r = core.cycle(now=i * 0.1)
        assert r.ok, r.events
        assert r.proximity == emulator.robot.proximity()
    _, _, values = core.diagnostics()
    assert values["garbage_lines"] + values["echo_mismatches"] + values["error_lines"] > 0
    assert emulator.robot.command() == (4, -4)
    core.shutdown()


def test_pulled_cable_then_reconnect_with_backoff(core, emulator, tmp_path):
    core.cycle(now=0.0)
    emulator.disconnect()
    r = core.cycle(now=1.0)
    assert r.state is LinkState.DISCONNECTED and "link lost" in r.events[-1][1]
    delays = []
    t = 1.0
    for _ in range(4):  # each failed attempt doubles the wait
        t = core.next_attempt
        core.cycle(now=t)
        delays.append(round(core.next_attempt - t, 6))
    assert delays == [0.2, 0.4, 0.8, 1.6]
    assert "cannot open" in core.diagnostics()[1]
    emulator.connect()
    assert core.cycle(now=core.next_attempt).state is LinkState.OK
    assert core.counters["connects"] == 2 and core.counters["link_losses"] == 1


def test_backoff_is_capped(emulator):
    emulator.disconnect()
    core = make_core(emulator, backoff_min_s=1.0, backoff_max_s=3.0, **FAST)
    t = 0.0
    for _ in range(5):
        core.cycle(now=t)
        last = core.next_attempt - t
        t = core.next_attempt
    assert last == 3.0


def test_encoder_reset_rebaselines_odometry_and_keeps_the_pose(core, emulator):
    core.cycle(now=0.0)
    core.set_command(5, 5, now=0.0)
    core.cycle(now=0.05)
    emulator.robot.handle(b"G,500000,500000\n")  # someone else reset the counters
    r = core.cycle(now=0.1)
    assert core.counters["encoder_jumps"] == 1 and r.odometry.pose == (0.0, 0.0, 0.0)
    emulator.robot.step()
    assert core.cycle(now=0.2).odometry.pose[0] == pytest.approx(50 * DEFAULT_MODEL.pulse_m)


def test_wrong_line_settings_fail_the_handshake_with_a_hint(emulator):
    core = DriverCore(DriverConfig(**FAST), SerialTransport(emulator.link_path, baud=9600, stop_bits=1))
    r = core.cycle(now=0.0)
    assert r.state is LinkState.DISCONNECTED
    assert "baud/stop bits" in r.events[-1][1] and r.events[-1][0] == "error"


def test_shutdown_sends_stop(core, emulator, tmp_path):
    core.cycle(now=0.0)
    core.set_command(9, 9, now=0.0)
    core.cycle(now=0.1)
    assert core.shutdown() is True
    assert received(tmp_path)[-1] == "D,0,0" and emulator.robot.command() == (0, 0)
    assert not core.transport.is_open


def test_shutdown_on_a_silent_robot_still_sends_stop(core, emulator, tmp_path):
    core.cycle(now=0.0)
    core.set_command(9, 9, now=0.0)
    core.cycle(now=0.1)
    emulator.set_faults(FaultConfig(drop_rate=1.0))
    assert core.shutdown() is False  # not acknowledged ...
    assert emulator.robot.command() == (0, 0)  # ... but heard


@pytest.mark.parametrize(
    "kwargs,words",
    [
        ({"speed_limit": 0.0}, "speed_limit must be"),
        ({"speed_limit": 200.0}, "speed_limit must be"),
        ({"command_timeout_s": -1.0}, "command_timeout_s must be >= 0"),
        ({"retries": -1}, "retries must be"),
        ({"retries": 1.5}, "retries must be"),
        ({"backoff_min_s": 2.0, "backoff_max_s": 1.0}, "backoff_max_s"),
        ({"control_period_s": math.nan}, "control_period_s"),
    ],
)
def test_config_says_what_is_wrong(kwargs, words):
    with pytest.raises(ValueError, match=words):
        DriverConfig(**kwargs)


def test_clamp_and_round():
    assert clamp_command(30, -30.5, 20.0) == (20.0, -20.0)
    assert executed_units((4.5, -4.5), 20.0) == (4, -4)  # round half to even, as np.rint
    assert executed_units((19.7, 0), 19.5) == (19, 0)  # never beyond the limit


def test_ambient_light_is_polled_when_asked(emulator):
    core = make_core(emulator, poll_ambient=True, **FAST)
    core.cycle(now=0.0)
    r = core.cycle(now=0.1)
    assert r.ok and len(r.ambient) == 8 and all(400 < v < 600 for v in r.ambient)
    core.shutdown()


def test_unchanged_speeds_are_refreshed_and_resent_after_a_robot_reset(core, emulator, tmp_path):
    core.cycle(now=0.0)
    core.set_command(5, 5, now=0.0)
    core.cycle(now=0.1)
    n = received(tmp_path).count("D,5,5")
    core.set_command(5, 5, now=0.5)
    core.cycle(now=0.5)
    assert received(tmp_path).count("D,5,5") == n  # unchanged: not resent ...
    core.set_command(5, 5, now=1.1)
    core.cycle(now=1.1)
    assert received(tmp_path).count("D,5,5") == n + 1  # ... until command_refresh_s (1 s)
    # The robot rebooted: counters back to 0 and its motors stopped.
    emulator.robot.handle(b"G,0,0\n")
    emulator.robot.handle(b"D,0,0\n")
    emulator.robot.handle(b"G,900000,900000\n")
    core.set_command(5, 5, now=1.2)
    core.cycle(now=1.2)  # sees the jump
    core.cycle(now=1.3)  # and sends the speeds again
    assert emulator.robot.command() == (5, 5)
