"""An ESN controller's reservoir starts warm (it holds its first input for warmup steps
before its first command), so there is no start jolt: the first command on a constant
input is the steady one; from a zero state it is not. In the pure controller, in the
controller node over DDS (parameter warmup_steps), and in lbd_training evaluate's closed
loop."""

import numpy as np
import pytest
from khepera_msgs.msg import Proximity, WheelSpeeds

from anticipation.models import load_controller
from khepera_common.ros_msgs import STATE_QOS, stamp
from khepera_learning.esn import WARMUP_STEPS, ESNModel, Reservoir
from khepera_learning.model_io import save_model
from ros_harness import SENSOR_QOS, NodeProcess, Probe

RAW = np.array([100, 150, 900, 300, 100, 100, 120, 100], dtype=float)


def esn_file(path, warmup, integer=False):
    """An ESN whose readout leans on the units that a zero state gets most wrong."""
    res = Reservoir.random(30, density=0.2, spectral_radius=0.9, n_inputs=8, seed=21)
    w_out = np.random.default_rng(22).uniform(-1, 1, (2, 31))
    model = ESNModel(res, w_out, "tanh", warmup=warmup)
    model.save(path, in_scale=1 / 1023, out_scale=20.0, integer_outputs=integer)
    return model


def steady_command(model):
    """The command after the reservoir has seen RAW for 300 steps from zero."""
    y = ESNModel(model.reservoir, model.w_out, "tanh").run(np.tile(RAW / 1023, (300, 1)))[-1]
    return np.clip(20 * y, -20, 20)


def first_commands(ctl, n=3):
    x, out = ctl.initial_state(), []
    for _ in range(n):
        x, cmd = ctl.step(x, RAW)
        out.append(cmd)
    return np.array(out)


def test_the_first_command_of_a_warm_esn_is_its_steady_command(tmp_path):
    model = esn_file(tmp_path / "e.npz", WARMUP_STEPS)
    steady = steady_command(model)
    warm = first_commands(load_controller(tmp_path / "e.npz"))
    assert np.abs(warm - steady).max() < 1e-6  # from the first command on
    cold = first_commands(load_controller(tmp_path / "e.npz", warmup_steps=0))
    assert np.abs(cold[0] - steady).max() > 1.0  # the jolt a zero state gives
    # the offline run (what the trainer's errors are computed with) starts the same way
    assert np.abs(20 * model.run(np.tile(RAW / 1023, (3, 1))) - steady).max() < 1e-6


def test_a_file_without_warmup_steps_starts_warm_in_the_controller(tmp_path):
    esn_file(tmp_path / "e.npz", 0)
    from khepera_learning.model_io import load_model

    kind, arrays, meta = load_model(tmp_path / "e.npz")
    del meta["warmup_steps"]  # as the files written before it
    save_model(tmp_path / "old.npz", kind, arrays, meta)
    model, _ = ESNModel.load(tmp_path / "old.npz")
    assert model.warmup == 0  # run as it was fitted ...
    steady = steady_command(model)
    warm = first_commands(load_controller(tmp_path / "old.npz"))  # ... but a controller starts warm
    assert np.abs(warm - steady).max() < 1e-6
    # a file saying 0 starts from zero
    cold = first_commands(load_controller(tmp_path / "e.npz"))
    assert np.abs(cold[0] - steady).max() > 1.0
    with pytest.raises(ValueError, match="warmup_steps"):
        load_controller(tmp_path / "e.npz", warmup_steps=-2)


def node_first_command(model_path, params):
    node = NodeProcess("anticipation", "controller", params={"model_path": str(model_path), **params})
    node.start()
    probe = Probe()
    try:
        prox = probe.publisher(Proximity, "/khepera/proximity", qos=SENSOR_QOS)
        cmd = probe.subscribe(WheelSpeeds, "/khepera/wheel_cmd", qos=STATE_QOS)
        probe.wait_for_publishers(cmd)
        probe.wait_for_subscribers(prox)
        msg = Proximity()
        msg.raw = [int(v) for v in RAW]
        for k in range(200):  # until answered (best-effort sensor QoS)
            msg.header.stamp = stamp(0.1 * (k + 1))
            prox.publish(msg)
            try:
                probe.wait_until(lambda: probe.messages(cmd), timeout=0.3, what="a command")
                break
            except AssertionError:
                pass
        first = probe.messages(cmd)[0]
        return np.array([first.left, first.right])
    finally:
        probe.close()
        node.stop()


def test_the_controller_node_starts_warm_and_warmup_steps_0_starts_cold(tmp_path):
    model = esn_file(tmp_path / "e.npz", WARMUP_STEPS, integer=True)
    steady = np.clip(np.rint(steady_command(model)), -20, 20)
    assert np.array_equal(node_first_command(tmp_path / "e.npz", {}), steady)
    cold = node_first_command(tmp_path / "e.npz", {"warmup_steps": 0})
    assert np.abs(cold - steady).max() >= 1.0


def test_a_bad_warmup_steps_is_one_line_and_exit_2(tmp_path):
    import subprocess

    esn_file(tmp_path / "e.npz", 0)
    done = subprocess.run(
        [
            "ros2",
            "run",
            "anticipation",
            "controller",
            "--ros-args",
            "-p",
            f"model_path:={tmp_path / 'e.npz'}",
            "-p",
            "warmup_steps:=-5",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "parameter 'warmup_steps' must be an integer in [-1, 100000], got -5" in done.stderr.strip().splitlines()[-1]
