"""Faults on the serial line, injected by the emulator node while the driver node runs.

For each: the driver keeps running, reports the fault on /diagnostics, recovers, and the
robot is told to stop while the link is bad (checked in the emulator's exchange log)."""

from __future__ import annotations

import pytest

from ros_harness import SENSOR_QOS, Probe
from test_driver_ros import Commander, diag_values, driver_process, emulator_process, set_remote_params

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from khepera_msgs.msg import Proximity  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402

from khepera_common.ros_msgs import STATE_QOS  # noqa: E402

CLEAR = dict(drop_rate=0.0, corrupt_rate=0.0, garbage_rate=0.0, wrong_echo_rate=0.0, error_rate=0.0, delay_rate=0.0)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("driver_faults")
    emu, link, log = emulator_process(tmp, start_pose=[0.5, 0.3, 0.0])
    emu.start()
    emu.wait_for_log("virtual Khepera II on")
    drv = driver_process(link, reply_timeout_s=0.1, diagnostics_period_s=0.2, reconnect_backoff_max_s=0.5)
    drv.start()
    probe = Probe("driver_faults")
    prox = probe.subscribe(Proximity, "/khepera/proximity", SENSOR_QOS)
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", STATE_QOS)
    cmd = Commander(probe)
    probe.wait_for_publishers(prox)
    probe.wait_for_publishers(diag)
    probe.wait_for_subscribers(cmd.pub)
    drv.wait_for_log("connected to")
    yield dict(emu=emu, drv=drv, log=log, probe=probe, cmd=cmd, prox=prox, diag=diag)
    cmd.close()
    probe.close()
    drv.stop()
    emu.stop()


def faults(rig, **rates):
    results = set_remote_params(rig["probe"], "serial_emulator", **dict(CLEAR, **rates))
    assert all(r.successful for r in results), [r.reason for r in results]


def wait_diag(rig, predicate, timeout=30):
    """The oldest diagnostics message received so far or later that satisfies predicate
    (clear the inbox before the action whose effect is awaited)."""
    return diag_values(rig["probe"].wait_for(rig["diag"], lambda m: predicate(diag_values(m)), timeout=timeout))


def counters(rig, *keys):
    """The latest reported values of some counters (from a fresh diagnostics message)."""
    rig["probe"].clear(rig["diag"])
    v = wait_diag(rig, lambda v: True)
    return {k: int(v[k]) for k in keys}


def grew(before, v):
    return all(int(v[k]) > n for k, n in before.items())


def driving(rig, command=(5, 5)):
    rig["cmd"].set(command)
    return rig["log"].wait_rx("D,%d,%d" % command)


def test_garbage_lines_and_wrong_echo_letters_are_survived_and_reported(rig):
    log, probe = rig["log"], rig["probe"]
    driving(rig)
    before = counters(rig, "garbage_lines", "echo_mismatches", "retries")
    faults(rig, garbage_rate=0.2, corrupt_rate=0.1, wrong_echo_rate=0.1)
    wait_diag(rig, lambda v: grew(before, v))
    # Data keeps flowing and every proximity value published is one the robot really sent.
    probe.clear(rig["prox"])
    n = len(log.exchanges())
    log.wait_for(lambda e, i, _: i > n and e["fault"] == "garbage line", what="another garbage line")
    faults(rig)
    probe.wait_for(rig["prox"])
    sent = {tuple(map(int, e["reply"].split(",")[1:])) for e in log.exchanges() if e["rx"] == "N" and "reply" in e}
    assert all(tuple(m.raw) in sent for m in probe.messages(rig["prox"]))
    assert rig["drv"].proc.poll() is None


def test_error_lines_are_counted_and_retried(rig):
    driving(rig)
    before = counters(rig, "error_lines", "retries")
    faults(rig, error_rate=0.3)
    wait_diag(rig, lambda v: grew(before, v))
    faults(rig)
    rig["probe"].clear(rig["diag"])
    wait_diag(rig, lambda v: v["state"] == "ok")


def test_late_replies_are_skipped(rig):
    driving(rig)
    before = counters(rig, "timeouts", "echo_mismatches")
    faults(rig, delay_rate=0.3, delay_s=0.15)  # later than reply_timeout_s = 0.1
    # A late reply times its request out, then arrives during the next one (other letter).
    wait_diag(rig, lambda v: grew(before, v))
    faults(rig)
    rig["probe"].clear(rig["diag"])
    wait_diag(rig, lambda v: v["state"] == "ok")


def test_a_robot_that_stops_answering_is_stopped_reported_and_recovered(rig):
    log, drv = rig["log"], rig["drv"]
    n = driving(rig, (6, 6))
    rig["probe"].clear(rig["diag"])
    faults(rig, drop_rate=1.0)
    # Told to stop while it doesn't answer (the robot hears D,0,0 even if its reply is lost) ...
    i_stop = log.wait_rx("D,0,0", after=n)
    assert log.exchanges()[i_stop]["fault"] == "dropped"
    wait_diag(rig, lambda v: v["level"] == 1 and v["state"] == "degraded")
    # ... then the port is closed and reopened with backoff, reported as an error.
    wait_diag(rig, lambda v: v["level"] == 2 and v["state"] == "disconnected")
    assert "failed cycles in a row (last: no reply" in drv.wait_for_log("link lost")
    faults(rig)
    rig["probe"].clear(rig["diag"])
    v = wait_diag(rig, lambda v: v["state"] == "ok")
    assert int(v["link_losses"]) >= 1
    i_b = log.wait_rx("B", after=i_stop)
    i_d = next(i for i, e in enumerate(log.exchanges()) if i > i_b and e["rx"].startswith("D,"))
    assert log.exchanges()[i_d]["rx"] == "D,0,0"  # reconnect: stop first ...
    log.wait_rx("D,6,6", after=i_d)  # ... then the command again
    assert drv.proc.poll() is None


def test_cable_pulled_during_a_run_and_plugged_back(rig):
    log, probe, drv = rig["log"], rig["probe"], rig["drv"]
    driving(rig, (4, 4))
    probe.clear(rig["diag"])
    resp = probe.call(SetBool, "/serial_emulator/set_connected", SetBool.Request(data=False))
    assert resp.success and "disconnected" in resp.message
    v = wait_diag(rig, lambda v: v["state"] == "disconnected")
    assert v["level"] == 2 and (
        "end of file" in v["message"] or "failed" in v["message"] or "cannot open" in v["message"]
    )
    n = len(log.exchanges())
    resp = probe.call(SetBool, "/serial_emulator/set_connected", SetBool.Request(data=True))
    assert resp.success
    probe.clear(rig["diag"])
    wait_diag(rig, lambda v: v["state"] == "ok")
    i_b = log.wait_rx("B", after=n)
    assert log.exchanges()[i_b + 1]["rx"] == "D,0,0"
    log.wait_rx("D,4,4", after=i_b)
    assert drv.proc.poll() is None and "link lost" in drv.log


def test_invalid_fault_parameters_are_refused_by_the_emulator(rig):
    bad = set_remote_params(rig["probe"], "serial_emulator", drop_rate=2.0)
    assert not bad[0].successful and "drop_rate" in bad[0].reason
    assert rig["emu"].proc.poll() is None


def test_watchdog_after_faults_still_stops_the_motors(rig):
    log = rig["log"]
    n = driving(rig, (3, 3))
    rig["cmd"].set(None)
    log.wait_rx("D,0,0", after=n, timeout=10)
