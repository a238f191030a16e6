"""The anticipation package's nodes through `ros2 run`: bad model files stop them with one
line naming the file (exit 2); the controller drives from a model file, the predictor
stamps its prediction with the step it predicts, and the correction node applies
Algorithm 3.1 to the inputs of one step, all over DDS between separate processes."""

import math
import subprocess

import numpy as np
import pytest
from khepera_msgs.msg import AnticipationState, HeadingChange, Proximity, WheelSpeeds

from anticipation.correction import CorrectionParams, CorrectionState, correction_step, unit_heading_rad
from anticipation.predictor import save_anticipation
from khepera_common.ros_msgs import STATE_QOS, stamp
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import save_ffnn, save_model
from ros_harness import SENSOR_QOS, NodeProcess, Probe

R = "/khepera"


def controller_file(path):
    net = FFNN(8, 2, 2)
    genome = net.init_genome(3)
    save_ffnn(path, net, genome, in_scale=1 / 1023, out_scale=20.0, integer_outputs=True)
    return net, genome


def anticipation_file(path):
    net = FFNN(2, 0, 1)
    genome = np.array([-0.3, 0.3, 0.0])
    save_anticipation(path, net, genome, out_scale=1.0, control_period_s=0.1)
    return net, genome


def run_exit(pkg, exe, params, timeout=60):
    args = ["ros2", "run", pkg, exe, "--ros-args"] + sum((["-p", f"{k}:={v}"] for k, v in params.items()), [])
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


def truncated(path):
    controller_file(path)
    path.write_bytes(path.read_bytes()[:300])


@pytest.mark.parametrize(
    "exe,make,match",
    [
        ("controller", lambda p: None, "no such model file"),
        ("controller", truncated, "truncated or corrupt"),
        (
            "controller",
            lambda p: save_model(p, "ffnn", {"genome": np.zeros(5)}, {"n_inputs": 8, "hidden": [2], "n_outputs": 2}),
            "wrong shape",
        ),
        ("controller", lambda p: save_ffnn(p, FFNN(5, 0, 2), np.zeros(12)), "wrong input count"),
        ("predictor", lambda p: controller_file(p), "wrong input count"),
        ("predictor", lambda p: p.write_text("not a model"), "not an npz"),
    ],
)
def test_a_bad_model_file_is_one_line_naming_it_and_exit_2(tmp_path, exe, make, match):
    path = tmp_path / "model.npz"
    make(path)
    r = run_exit("anticipation", exe, {"model_path": str(path)})
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if ln.strip()]
    assert r.returncode == 2, r.stdout + r.stderr
    assert len(lines) == 1 and str(path) in lines[0] and match in lines[0], lines


def at(t, offset=0.0):
    return lambda m: abs(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - t - offset) < 1e-6


def stamped(msg, t):
    msg.header.stamp = stamp(t)
    return msg


def test_controller_predictor_and_correction_nodes_over_dds(tmp_path):
    ctl_net, ctl_genome = controller_file(tmp_path / "ctl.npz")
    am_net, am_genome = anticipation_file(tmp_path / "am.npz")
    nodes = [
        NodeProcess(
            "anticipation",
            "controller",
            params={"model_path": str(tmp_path / "ctl.npz"), "output": "wheel_cmd_desired"},
        ),
        NodeProcess("anticipation", "predictor", params={"model_path": str(tmp_path / "am.npz")}),
        NodeProcess("anticipation", "correction", params={"a_s": 0.5, "sync_timeout_s": 1.0}),
    ]
    for n in nodes:
        n.start()
    probe = Probe()
    try:
        # The probe stands in for the robot and for the predictor's input in turn.
        prox = probe.publisher(Proximity, f"{R}/proximity", qos=SENSOR_QOS)
        observed = probe.publisher(HeadingChange, f"{R}/heading_change", qos=STATE_QOS)
        desired = probe.subscribe(WheelSpeeds, f"{R}/wheel_cmd_desired", qos=STATE_QOS)
        predicted = probe.subscribe(HeadingChange, f"{R}/heading_change_predicted", qos=STATE_QOS)
        executed = probe.subscribe(WheelSpeeds, f"{R}/wheel_cmd", qos=STATE_QOS)
        states = probe.subscribe(AnticipationState, f"{R}/anticipation_state", qos=STATE_QOS)
        for sub in (desired, predicted, executed, states):
            probe.wait_for_publishers(sub)
        probe.wait_for_subscribers(prox)
        probe.wait_for_subscribers(observed)
        probe.wait_until(
            lambda: probe.node.count_subscribers(f"{R}/wheel_cmd_desired") >= 3
            and probe.node.count_subscribers(f"{R}/heading_change_predicted") >= 2,
            what="the nodes' subscriptions",
        )

        raw = [100, 130, 700, 650, 120, 100, 100, 100]
        expected = np.clip(np.rint(20 * ctl_net.forward(ctl_genome, np.array(raw) / 1023)), -20, 20)
        g = unit_heading_rad()
        params = CorrectionParams(a_s=0.5)
        pred = math.tanh(0.3 * (expected[1] - expected[0]) / 20)  # the anticipation model's output

        def one_step(t, heading):
            msg = stamped(Proximity(), t)
            msg.raw = raw
            # Until the nodes have matched the probe's writers a message can be lost (the
            # first ones, best-effort sensor QoS): publish again until it is answered.
            for _ in range(100):
                observed.publish(stamped(HeadingChange(delta_rad=heading, period_s=0.1), t))
                prox.publish(msg)
                try:
                    return probe.wait_for(desired, at(t), timeout=0.3)
                except AssertionError:
                    pass
            raise AssertionError(f"no desired command for t = {t}")

        # Warm-up until one step is complete end to end (every link matched both ways);
        # observed = predicted, so alpha must stay 0. The first step has no prediction.
        k = 0
        while True:
            k += 1
            assert k < 40, "the pipeline never completed a step:\n" + "\n".join(n.log for n in nodes)
            t = round(0.1 * k, 6)
            one_step(t, pred if k > 1 else 0.0)
            try:  # a warm-up step can go without a state while the links still match (seen under load)
                s = probe.wait_for(states, at(t), timeout=3.0)
            except AssertionError:
                continue
            assert (s.alpha_left, s.alpha_right) == (0.0, 0.0) and not s.updated
            if k == 1:
                assert math.isnan(s.predicted_heading_change) and math.isnan(s.error)
            if math.isfinite(s.error) and any(at(t, 0.1)(m) for m in probe.messages(predicted)):
                assert abs(s.error) < 1e-12
                break

        state = CorrectionState()
        # observed over the step ending at t: the left wheel slow, then the right one
        observations = ((t + 0.1, pred + 0.6 * g), (t + 0.2, pred - 0.3 * g))
        for t, heading in observations:
            t = round(t, 6)
            d = one_step(t, heading)
            assert (d.left, d.right) == tuple(expected)
            cmd = probe.wait_for(executed, at(t))
            # the prediction for the desired command of t is stamped t + one period
            p = probe.wait_for(predicted, at(t, 0.1))
            assert p.delta_rad == pytest.approx(pred, rel=1e-12)
            # the correction of step t: its observation and the prediction made one step before
            state, want = correction_step(state, expected, heading, pred, params)
            assert (cmd.left, cmd.right) == pytest.approx(want, abs=1e-12), (t, state)
            s = probe.wait_for(states, at(t))
            assert (s.alpha_left, s.alpha_right) == pytest.approx((state.alpha_left, state.alpha_right), abs=1e-12)
            assert (s.desired_left, s.desired_right) == tuple(expected)
            assert (s.corrected_left, s.corrected_right) == pytest.approx(want, abs=1e-12)
            assert s.updated and s.error == pytest.approx(heading - pred, abs=1e-15)
        assert (state.alpha_left, state.alpha_right) == pytest.approx((0.3, 0.15))  # both branches ran
    finally:
        probe.close()
        for n in nodes:
            n.stop()


@pytest.mark.parametrize(
    "exe,words",
    [
        ("controller", ["go_forward", "wheel_cmd_desired"]),
        ("predictor", ["heading_change_predicted", "desired"]),
        ("correction", ["Algorithm 3.1", "a_s", "anticipation_state"]),
    ],
)
def test_help_lists_parameters_and_topics_without_starting(exe, words):
    r = subprocess.run(["ros2", "run", "anticipation", exe, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"ros2 run anticipation {exe}" in r.stdout and "Topics" in r.stdout
    for w in words:
        assert w in r.stdout
