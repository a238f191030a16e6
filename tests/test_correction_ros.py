"""Thesis §3.6.1, Figs. 3.8-3.9, between separate processes over DDS: the go-forward
controller in the go_forward world with -1 speed unit on one wheel hits a side wall long
before the far corner; with the anticipation (predictor) and correction nodes in the loop
(a_s = 1) it arrives within one body diameter of the straight path's end, and alpha settles.

Processes: `ros2 run khepera_sim sim` (world go_forward; the khepera_ii profile's 0.1 s
step with near noise-free wheels, see WHEEL_NOISE_SD), `ros2 run anticipation controller`
(kind go_forward), and for the corrected runs `predictor` and `correction`.
The anticipation model is trained here from simulator samples (anticipation.training).
The test steps the paused sim one control step at a time (sim/step) and waits for the
command of each step before the next, so the outcome never depends on the machine's load.
"""

import math

import numpy as np
import pytest
from khepera_msgs.msg import AnticipationState, WheelSpeeds
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger

from anticipation.training import make_anticipation_model
from khepera_common.model import DEFAULT_MODEL
from khepera_common.profiles import get_profile
from khepera_common.world import load_world
from khepera_common.ros_msgs import STATE_QOS
from ros_harness import NodeProcess, Probe

# The robot's own 0.1 s control period with near noise-free wheels, 0.002 unit/step: the
# heading noise (4e-5 rad/step) then stays under eps = 1e-4 as in the thesis' simulator
# (Fig. 3.10: "when the error becomes lower than eps, it barely raises again"). With the
# default 0.1 unit/step it is 20x eps and, since alpha only grows, both alphas run to 1;
# with 0.005 (1.1e-4 rad/step) the other wheel's alpha creeps to ~0.5 over
# the run. Under the thesis profile's 0.25 s step the one step it takes to see the
# disturbance turns the robot 2.2 deg, a ~9 cm miss at the corner (package README).
PROFILE = "khepera_ii"
WHEEL_NOISE_SD = 0.002
R = "/khepera"
BODY = 2 * DEFAULT_MODEL.body_radius_m  # 70 mm
MAX_STEPS = 400  # the straight path is ~240 steps at 10 units


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    profile = get_profile(PROFILE).with_changes(wheel_sd_units=WHEEL_NOISE_SD)
    path, test_mse = make_anticipation_model(
        tmp_path_factory.mktemp("am") / "anticipation.npz", n=600, seed=1, profile=profile
    )
    assert test_mse < 1e-6, test_mse  # near noise-free heading data (thesis: 2.5e-8)
    return path


def inner_bounds():
    """(x_lo, x_hi, y_lo, y_hi): where the robot's centre is when its body touches one of
    the go_forward world's four walls (a closed square)."""
    world = load_world("go_forward")
    x0, y0, _ = world.start
    r = DEFAULT_MODEL.body_radius_m
    lo, hi = world.quads.min(axis=1), world.quads.max(axis=1)  # (N, 2) per wall
    vertical = (hi[:, 0] - lo[:, 0]) < (hi[:, 1] - lo[:, 1])
    return (
        hi[vertical & (hi[:, 0] < x0), 0].max() + r,
        lo[vertical & (lo[:, 0] > x0), 0].min() - r,
        hi[~vertical & (hi[:, 1] < y0), 1].max() + r,
        lo[~vertical & (lo[:, 1] > y0), 1].min() - r,
    )


def straight_path_end():
    """Where the robot's centre meets a wall going straight from the world's start."""
    x0, y0, th = load_world("go_forward").start
    x_lo, x_hi, y_lo, y_hi = inner_bounds()
    dx, dy = math.cos(th), math.sin(th)
    s = min((x_hi - x0) / dx if dx > 0 else (x_lo - x0) / dx, (y_hi - y0) / dy if dy > 0 else (y_lo - y0) / dy)
    return np.array([x0 + s * dx, y0 + s * dy])


def at_wall(xy, bounds, tol=2e-3) -> bool:
    """The body touches a wall (from the true pose; the sim then lets it slide along)."""
    x_lo, x_hi, y_lo, y_hi = bounds
    return min(xy[0] - x_lo, x_hi - xy[0], xy[1] - y_lo, y_hi - xy[1]) < tol


def stamp_s(header):
    return header.stamp.sec + 1e-9 * header.stamp.nanosec


def set_sim_parameters(probe, **values):
    request = SetParameters.Request()
    request.parameters = [
        Parameter(name=k, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(v)))
        for k, v in values.items()
    ]
    reply = probe.call(SetParameters, "/khepera_sim/set_parameters", request)
    assert all(r.successful for r in reply.results), reply


def run_go_forward(
    model_path, offset_left=0.0, offset_right=0.0, corrected=False, a_s=1.0, correction=None, disturbance=None
):
    """Step the robot until its body first touches a wall; returns (poses (T, 2) from the
    moment the disturbance is switched on, anticipation states of those steps, lagged steps).

    The disturbance is switched on (sim parameters offset_left/right, changeable while it
    runs) once the pipeline has shown that every link carries data: the sim executes the
    commands sent, and (corrected) a step had both an observation and a prediction. Until
    then the robot goes straight undisturbed, so the straight path's end stays the same.
    correction: more correction node parameters (e.g. mode); disturbance: more sim
    parameters switched on with the offsets (e.g. wear_left, wear_tau_s)."""
    bounds = inner_bounds()
    sim_params = {
        "world": "go_forward",
        "profile": PROFILE,
        "wheel_noise_sd": WHEEL_NOISE_SD,
        "start_paused": True,
        "camera_enabled": False,
        "top_view_rate_hz": 0.0,
    }
    ctl_params = {"kind": "go_forward", "output": "wheel_cmd_desired" if corrected else "wheel_cmd"}
    procs = [
        NodeProcess("khepera_sim", "sim", params=sim_params),
        NodeProcess("anticipation", "controller", params=ctl_params),
    ]
    if corrected:
        procs += [
            NodeProcess("anticipation", "predictor", params={"model_path": str(model_path), "profile": PROFILE}),
            NodeProcess("anticipation", "correction", params={"a_s": a_s, "profile": PROFILE, **(correction or {})}),
        ]
    for p in procs:
        p.start()
    probe = Probe()
    logs = lambda: "\n".join(p.log for p in procs)  # noqa: E731
    try:
        truth = probe.subscribe(Odometry, f"{R}/ground_truth", qos=STATE_QOS)
        cmd = probe.subscribe(WheelSpeeds, f"{R}/wheel_cmd", qos=STATE_QOS)
        executed = probe.subscribe(WheelSpeeds, f"{R}/wheel_speeds", qos=STATE_QOS)
        state = probe.subscribe(AnticipationState, f"{R}/anticipation_state", qos=STATE_QOS)
        node = probe.node
        needed = {f"{R}/proximity": 1, f"{R}/wheel_cmd": 1}
        if corrected:
            needed.update({f"{R}/wheel_cmd_desired": 2, f"{R}/heading_change": 1, f"{R}/heading_change_predicted": 1})
        probe.wait_until(
            lambda: all(node.count_subscribers(t) >= n for t, n in needed.items())
            and cmd.get_publisher_count() >= 1
            and truth.get_publisher_count() >= 1,
            timeout=60,
            what="the pipeline's endpoints",
        )
        step = node.create_client(Trigger, "/sim/step")
        assert step.wait_for_service(timeout_sec=30)

        def one_step():
            future = step.call_async(Trigger.Request())
            probe.wait_until(future.done, 20, "sim/step")
            return float(future.result().message.split("=")[1].split()[0])

        def first(sub, t, timeout):
            try:
                return probe.wait_for(sub, lambda m: abs(stamp_s(m.header) - t) < 1e-6, timeout=timeout)
            except AssertionError:
                return None

        # Warm-up, undisturbed: until the sim executes what was sent and, with correction,
        # a step had both an observation and a prediction (discovery can take a few steps).
        sent = None
        for _ in range(40):
            t = one_step()
            ran = first(executed, t, 10.0)
            ok = sent is not None and ran is not None and (ran.left, ran.right) == sent
            if corrected:
                s = first(state, t, 3.0)
                ok = ok and s is not None and math.isfinite(s.error)
            if ok:
                break
            c = first(cmd, t, 3.0)
            sent = (float(np.rint(c.left)), float(np.rint(c.right))) if c is not None else None
        else:
            raise AssertionError("the pipeline never closed the loop:\n" + logs())
        assert first(cmd, t, 20.0) is not None, logs()
        set_sim_parameters(probe, offset_left=offset_left, offset_right=offset_right, **(disturbance or {}))
        t_on = t
        for _ in range(MAX_STEPS):
            t = one_step()
            assert first(cmd, t, 20.0) is not None, f"no command for t = {t}:\n" + logs()
            m = first(truth, t, 20.0)
            if at_wall((m.pose.pose.position.x, m.pose.pose.position.y), bounds):
                break
        poses = np.array(
            [
                [m.pose.pose.position.x, m.pose.pose.position.y]
                for m in probe.messages(truth)
                if stamp_s(m.header) >= t_on - 1e-6
            ]
        )
        # A command that reached the sim after its step ran shows as an executed command
        # other than the one sent for the step before: counted, not asserted.
        sent = {round(stamp_s(m.header), 6): np.rint([m.left, m.right]) for m in probe.messages(cmd)}
        period = get_profile(PROFILE).control_period_s
        lagged = sum(
            1
            for m in probe.messages(executed)
            if stamp_s(m.header) > t_on + 1e-6
            and (k := round(stamp_s(m.header) - period, 6)) in sent
            and not np.array_equal(sent[k], [m.left, m.right])
        )
        states = [m for m in probe.messages(state) if stamp_s(m.header) > t_on + 1e-6]
        return poses, states, lagged
    finally:
        probe.close()
        for p in reversed(procs):
            p.stop()


def check_uncorrected(poses, end):
    # It turns away from the diagonal and stops at a side wall far from the corner.
    closest = np.min(np.linalg.norm(poses - end, axis=1))
    assert closest > 0.3, closest
    return closest


@pytest.mark.parametrize("wheel", ["left", "right"])
def test_go_forward_with_a_wheel_disturbance_is_corrected(model_path, wheel):
    end = straight_path_end()
    offsets = {"offset_left": -1.0} if wheel == "left" else {"offset_right": -1.0}
    poses, _, _ = run_go_forward(model_path, **offsets)
    closest = check_uncorrected(poses, end)
    # A slow left wheel turns the robot left (CCW): the top wall; a slow right one, the left wall.
    final = poses[-1]
    if wheel == "left":
        assert final[1] > 1.3 and final[0] < end[0] - 0.3, final
    else:
        assert final[0] < 0.3 and final[1] > end[1] + 0.3, final

    poses, states, lagged = run_go_forward(model_path, corrected=True, a_s=1.0, **offsets)
    assert lagged <= 5, lagged
    miss = np.linalg.norm(poses[-1] - end)
    assert miss < BODY, (miss, poses[-1], end)
    # alpha: the slow wheel's is raised in the first steps and then stays; the other one
    # only sees the noise above eps and stays small (below 0.5 it never even changes the
    # integer command the robot executes).
    own, other = ("alpha_left", "alpha_right") if wheel == "left" else ("alpha_right", "alpha_left")
    a_own = np.array([getattr(s, own) for s in states])
    a_other = np.array([getattr(s, other) for s in states])
    assert len(states) > 150
    assert a_own[5] >= 0.9 and np.ptp(a_own[5:]) < 0.01, a_own[:12]  # settled within 5 steps
    assert a_other.max() < 0.1, a_other.max()
    err = np.array([s.error for s in states[5:]])
    print(
        f"{wheel}: uncorrected closest {closest:.3f} m; corrected miss {miss * 1000:.1f} mm, "
        f"{own} {a_own[-1]:.3f}, {other} {a_other[-1]:.3f}, median |error| {np.nanmedian(np.abs(err)):.2e} rad, "
        f"{len(states)} steps, {lagged} lagged"
    )
