"""The simulator node through real DDS, from a separate process started by `ros2 run`.

The sim starts paused and is advanced with its sim/step service, so every assertion is
about simulated time and none depends on how fast this machine is.
"""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, Twist
from khepera_msgs.msg import Proximity, WheelSpeeds
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from khepera_msgs.msg import Contact
from std_srvs.srv import SetBool, Trigger

from khepera_sim.render import MARGIN_PX
from ros_harness import COMMAND_QOS, SENSOR_QOS, NodeProcess, Probe

UNIT = 0.008  # m/s per speed unit (doc/khepera_ii.md)
WHEEL_BASE = 0.053
WALL_X = 1.0  # inner face of the +x wall of the test world
MANUAL_CURVE_MM = [
    (1023, 8),
    (1000, 10),
    (450, 20),
    (275, 30),
    (190, 40),
    (150, 50),
    (125, 60),
    (110, 70),
    (100, 80),
    (90, 90),
    (80, 100),
]
SQUARE = """
name: test_square
unit_m: 1.0
boxes: [[-0.05, -0.05, 1.05, 0.0, 0], [-0.05, 1.0, 1.05, 1.05, 0], [-0.05, -0.05, 0.0, 1.05, 0], [1.0, -0.05, 1.05, 1.05, 0]]
"""
STATE_QOS = 10


def t_of(msg):
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def yaw(msg):
    q = msg.pose.pose.orientation
    return 2 * math.atan2(q.z, q.w)


class SimSession:
    """A probe wired to one sim process: step it, read what it published for a step."""

    def __init__(self, probe: Probe, prefix="", robot="khepera"):
        self.probe, self.prefix = probe, prefix
        ns = f"{prefix}/{robot}".lstrip("/")
        self.truth = probe.subscribe(Odometry, f"/{ns}/ground_truth", STATE_QOS)
        self.wheels = probe.subscribe(WheelSpeeds, f"/{ns}/wheel_speeds", STATE_QOS)
        self.prox = probe.subscribe(Proximity, f"/{ns}/proximity", SENSOR_QOS)
        self.contact = probe.subscribe(Contact, f"/{ns}/contact", STATE_QOS)
        self.cmd = probe.publisher(WheelSpeeds, f"/{ns}/wheel_cmd", COMMAND_QOS)
        self.twist = probe.publisher(Twist, f"/{ns}/cmd_vel", COMMAND_QOS)
        for sub in (self.truth, self.wheels, self.prox):
            probe.wait_for_publishers(sub)
        probe.wait_for_subscribers(self.cmd)
        probe.wait_for_subscribers(self.twist)
        self.reset()  # republishes t = 0, which came before we subscribed

    def step(self):
        r = self.probe.call(Trigger, f"{self.prefix}/sim/step")
        assert r.success, r.message
        self.time = float(r.message.split("=")[1].split()[0])
        return self.at(self.time)

    def at(self, t):
        """(ground truth, wheel_speeds) published at sim time t."""
        match = lambda m: abs(t_of(m) - t) < 1e-6  # noqa: E731
        return self.probe.wait_for(self.truth, match), self.probe.wait_for(self.wheels, match)

    def prox_at(self, t):
        return self.probe.wait_for(self.prox, lambda m: abs(t_of(m) - t) < 1e-6)

    def reset(self):
        """Back to t = 0; old messages go, since the stamps start again from 0."""
        for sub in (self.truth, self.wheels, self.prox, self.contact):
            self.probe.clear(sub)
        assert self.probe.call(Trigger, f"{self.prefix}/sim/reset").success
        self.time = 0.0

    def start_command(self, publish, accepted):
        """Publish a command, step until a step ran with it; returns the pose before that step."""
        publish()
        before = self.at(self.time)[0]
        for _ in range(50):
            truth, wheels = self.step()
            if accepted(wheels):
                return before
            before = truth
        raise AssertionError("the sim never executed the command")

    def set_params(self, **values):
        req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        return self.probe.call(SetParameters, "/khepera_sim/set_parameters", req).results


@pytest.fixture(scope="module")
def square(tmp_path_factory):
    world = tmp_path_factory.mktemp("world") / "square.yaml"
    world.write_text(SQUARE)
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={
            "world": str(world),
            "start_poses": [0.5, 0.5, 0.0],
            "start_paused": True,
            "command_timeout_s": 30.0,
            "camera_enabled": False,
            "top_view_rate_hz": 0.0,
        },
    )
    sim.start()
    probe = Probe()
    try:
        yield SimSession(probe), sim
    finally:
        probe.close()
        assert sim.stop() == 0, sim.log


def test_ten_units_for_one_second_move_80_mm(square):
    s, _ = square
    s.reset()
    before = s.start_command(
        lambda: s.cmd.publish(WheelSpeeds(left=10.0, right=10.0)), lambda w: w.left == 10 and w.right == 10
    )
    for _ in range(9):
        after, _ = s.step()
    d = math.hypot(
        after.pose.pose.position.x - before.pose.pose.position.x,
        after.pose.pose.position.y - before.pose.pose.position.y,
    )
    # wheel noise sd 0.1 unit per step: 10 steps give ~0.2 mm sd; 1 mm is 5 sd.
    assert d == pytest.approx(0.080, abs=0.001)


def test_cmd_vel_turns_in_place_at_the_commanded_rate(square):
    s, _ = square
    s.reset()
    omega = 2 * 5 * UNIT / WHEEL_BASE  # exactly 5 units per wheel
    msg = Twist()
    msg.angular.z = omega
    before = s.start_command(lambda: s.twist.publish(msg), lambda w: w.left == -5 and w.right == 5)
    for _ in range(9):
        after, _ = s.step()
    turned = yaw(after) - yaw(before)
    turned = (turned + math.pi) % (2 * math.pi) - math.pi
    assert turned == pytest.approx(omega * 1.0, abs=0.035)  # 5 sd of heading noise
    moved = math.hypot(
        after.pose.pose.position.x - before.pose.pose.position.x,
        after.pose.pose.position.y - before.pose.pose.position.y,
    )
    assert moved < 0.001


def expected_front_reading(x):
    """Sensor 2 (10 deg) facing the wall: its -5 deg ray is the shortest."""
    sx = x + 0.035 * math.cos(math.radians(10))
    d_mm = 1000 * (WALL_X - sx) / math.cos(math.radians(5))
    values, mms = zip(*MANUAL_CURVE_MM)
    reflected = np.interp(d_mm, mms, values, left=1023, right=0)
    return max(reflected, 100.0)


def test_approaching_a_wall_follows_the_curve_and_stops(square):
    s, _ = square
    s.reset()
    s.start_command(lambda: s.cmd.publish(WheelSpeeds(left=4.0, right=4.0)), lambda w: w.left == 4)
    seen = []
    for _ in range(160):  # 0.46 m to go at 3.2 mm per step
        truth, _ = s.step()
        prox = s.prox_at(s.time)
        seen.append((truth.pose.pose.position.x, prox.raw[2], prox.raw[3]))
    xs, r2, r3 = (np.array(c, dtype=float) for c in zip(*seen))
    expected = np.array([expected_front_reading(x) for x in xs])
    assert np.max(np.abs(r2 - expected)) <= 50 and np.max(np.abs(r3 - expected)) <= 50  # 5 sd
    far = xs < WALL_X - 0.035 - 0.12
    assert np.all(np.abs(r2[far] - 100) <= 50)  # out of range: the floor
    assert r2[-1] >= 1000  # touching: saturated
    # It stopped at the wall, to within pymunk's contact slop, and says so.
    assert WALL_X - 0.035 - 0.0003 <= xs[-1] <= WALL_X - 0.035 + 0.0002
    assert s.probe.wait_for(s.contact, lambda m: m.in_contact) is not None


def test_bad_commands_are_refused_and_the_node_lives_on(square):
    s, sim = square
    s.reset()
    s.start_command(lambda: s.cmd.publish(WheelSpeeds(left=3.0, right=3.0)), lambda w: w.left == 3)
    s.cmd.publish(WheelSpeeds(left=float("nan"), right=1.0))
    sim.wait_for_log("wheel_cmd: rejected")
    _, wheels = s.step()
    assert (wheels.left, wheels.right) == (3.0, 3.0)  # the last good command stays
    bad = Twist()
    bad.linear.x = float("inf")
    s.twist.publish(bad)
    sim.wait_for_log("cmd_vel: rejected non-finite twist")
    s.start_command(
        lambda: s.cmd.publish(WheelSpeeds(left=500.0, right=-500.0)), lambda w: (w.left, w.right) == (20.0, -20.0)
    )  # clamped to speed_limit
    sim.wait_for_log("clamped to +-20")


def test_parameters_are_validated_and_disturbances_change_while_running(square):
    s, _ = square
    bad = s.set_params(speed_limit=-5.0)
    assert not bad[0].successful and "speed_limit" in bad[0].reason and "-5.0" in bad[0].reason
    ro = s.set_params(world="arena")
    assert not ro[0].successful and "read-only" in ro[0].reason
    unknown = s.set_params(warp_speed=9.0)
    assert not unknown[0].successful
    s.reset()
    assert s.set_params(offset_left=-1.0)[0].successful
    try:
        before = s.start_command(lambda: s.cmd.publish(WheelSpeeds(left=10.0, right=10.0)), lambda w: w.left == 10)
        for _ in range(9):
            after, _ = s.step()
    finally:
        assert s.set_params(offset_left=0.0)[0].successful
    # Left wheel 1 unit slow: it turns left at 1 unit / L.
    assert yaw(after) - yaw(before) == pytest.approx(UNIT / WHEEL_BASE * 1.0, abs=0.035)


def test_watchdog_stops_the_wheels_when_commands_stop(square):
    s, sim = square
    s.reset()
    assert s.set_params(command_timeout_s=0.5)[0].successful
    try:
        s.start_command(lambda: s.cmd.publish(WheelSpeeds(left=5.0, right=5.0)), lambda w: w.left == 5)
        speeds = [s.step()[1].left for _ in range(8)]
    finally:
        assert s.set_params(command_timeout_s=30.0)[0].successful
    # Accepted before the step at t = 0.x; 0.5 s later the wheels are stopped.
    assert speeds[:3] == [5.0] * 3 and speeds[-1] == 0.0
    sim.wait_for_log("no command for 0.5 s")


def test_services_pause_step_reset_and_save(square, tmp_path):
    s, _ = square
    s.reset()
    truth, _ = s.at(0.0)
    assert (truth.pose.pose.position.x, truth.pose.pose.position.y) == pytest.approx((0.5, 0.5))
    png = tmp_path / "view.png"
    assert s.set_params(top_view_path=str(png))[0].successful
    r = s.probe.call(Trigger, "/sim/save_top_view")
    assert r.success and png.stat().st_size > 1000
    assert s.set_params(top_view_rate_hz=5.0)[0].successful
    top = s.probe.subscribe(Image, "/sim/top_view", SENSOR_QOS)
    view = s.probe.wait_for(top)
    assert (view.encoding, view.width, view.height) == (
        "rgb8",
        2 * MARGIN_PX + 330,
        2 * MARGIN_PX + 330,
    )  # 1.1 m at 300 px/m
    assert s.set_params(top_view_rate_hz=0.0)[0].successful
    assert s.probe.call(SetBool, "/sim/pause", SetBool.Request(data=False)).success
    refused = s.probe.call(Trigger, "/sim/step")
    assert not refused.success and "paused" in refused.message
    assert s.probe.call(SetBool, "/sim/pause", SetBool.Request(data=True)).success


@pytest.mark.parametrize(
    "params, message",
    [
        ({"start_poses": [0.0, 0.5, 0.0]}, "overlaps an obstacle"),
        ({"start_poses": [0.5, 0.5]}, "3 per robot"),
        ({"speed_limit": 400.0}, "parameter 'speed_limit' must be in"),
        ({"real_time_factor": "fast"}, "real_time_factor"),
    ],
)
def test_bad_start_up_parameters_exit_with_a_clear_message(tmp_path, params, message):
    world = tmp_path / "square.yaml"
    world.write_text(SQUARE)
    node = NodeProcess("khepera_sim", "sim", params={"world": str(world), **params}).start()
    assert node.wait_exit() == 2
    assert message in node.log


def test_malformed_world_file_names_the_file(tmp_path):
    world = tmp_path / "broken.yaml"
    world.write_text("boxes: [[0, 0, 1, 1, 0]]\nwals: []\n")
    node = NodeProcess("khepera_sim", "sim", params={"world": str(world)}).start()
    assert node.wait_exit() == 2
    assert str(world) in node.log and "unknown key(s) ['wals']" in node.log


def test_ball_moves_when_pushed_and_camera_publishes():
    # Its own namespace: the module's other sim is still running.
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={"world": "arena", "start_paused": True, "top_view_rate_hz": 0.0, "command_timeout_s": 30.0},
        ros_args=["-r", "__ns:=/balltest"],
    ).start()
    probe = Probe()
    try:
        s = SimSession(probe, prefix="/balltest")
        ball = probe.subscribe(PointStamped, "/balltest/sim/ball", STATE_QOS)
        image = probe.subscribe(Image, "/balltest/khepera/camera/image_raw", SENSOR_QOS)
        probe.wait_for_publishers(ball)
        probe.wait_for_publishers(image)
        s.start_command(lambda: s.cmd.publish(WheelSpeeds(left=10.0, right=10.0)), lambda w: w.left == 10)
        start = probe.wait_for(ball, lambda m: abs(t_of(m) - s.time) < 1e-6).point  # still 0.4 m ahead
        for _ in range(79):
            s.step()
        end = probe.wait_for(ball, lambda m: abs(t_of(m) - s.time) < 1e-6).point
        assert end.x - start.x > 0.05
        frame = probe.wait_for(image)
        assert (frame.width, frame.height, frame.encoding) == (320, 240, "rgb8")
        assert len(frame.data) == 320 * 240 * 3
    finally:
        probe.close()
        assert sim.stop() == 0, sim.log


def test_two_robots_each_get_their_namespace(tmp_path):
    world = tmp_path / "square.yaml"
    world.write_text(SQUARE)
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={
            "world": str(world),
            "robot_names": ["alpha", "beta"],
            "start_poses": [0.3, 0.5, 0.0, 0.7, 0.5, 3.14159],
            "start_paused": True,
            "camera_enabled": False,
            "top_view_rate_hz": 0.0,
        },
        ros_args=["-r", "__ns:=/pair"],
    ).start()
    probe = Probe()
    try:
        a = SimSession(probe, prefix="/pair", robot="alpha")
        b = SimSession(probe, prefix="/pair", robot="beta")
        a.cmd.publish(WheelSpeeds(left=10.0, right=10.0))
        b.cmd.publish(WheelSpeeds(left=-10.0, right=10.0))
        for _ in range(20):
            a.step()
        ta, _ = a.at(a.time)
        tb, _ = b.at(a.time)
        assert ta.pose.pose.position.x > 0.3 + 0.05 and abs(ta.pose.pose.position.y - 0.5) < 0.01
        assert math.hypot(tb.pose.pose.position.x - 0.7, tb.pose.pose.position.y - 0.5) < 0.002  # turning in place
    finally:
        probe.close()
        assert sim.stop() == 0, sim.log


def test_running_sim_changes_speed_and_keeps_publishing_clock(tmp_path):
    from rosgraph_msgs.msg import Clock

    world = tmp_path / "square.yaml"
    world.write_text(SQUARE)
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params={"world": str(world), "start_poses": [0.5, 0.5, 0.0], "camera_enabled": False, "real_time_factor": 1.0},
        ros_args=["-r", "__ns:=/rtf"],
    ).start()
    probe = Probe()
    try:
        clock = probe.subscribe(Clock, "/clock", 10)
        probe.wait_for_publishers(clock)
        probe.wait_for(clock, lambda m: m.clock.sec + 1e-9 * m.clock.nanosec >= 0.3)
        req = SetParameters.Request(parameters=[Parameter("real_time_factor", value=0.0).to_parameter_msg()])
        assert probe.call(SetParameters, "/rtf/khepera_sim/set_parameters", req).results[0].successful
        # As fast as possible from now on: simulated time runs on past 60 s (10 min at x1).
        probe.wait_for(clock, lambda m: m.clock.sec >= 60, timeout=60)
        sim.wait_for_log("real-time factor")
    finally:
        probe.close()
        assert sim.stop() == 0, sim.log
