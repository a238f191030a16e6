"""`ros2 run khepera_sim sim`: the simulated Khepera II(s) as a ROS 2 node.

The node only converts: messages in -> Simulator.set_command, Simulator.step() on a
timer, state -> messages out. Topics, parameters and services: see the README.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from geometry_msgs.msg import PointStamped, Twist
from khepera_msgs.msg import Contact, HeadingChange, Proximity, WheelSpeeds
from nav_msgs.msg import Odometry
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_srvs.srv import SetBool, Trigger

from khepera_common import ros_msgs as rm
from .camera import render_camera
from khepera_common.disturbances import Disturbance
from khepera_common.model import DEG, CameraModel, NoiseModel
from khepera_common.kinematics import scale_to_limit
from khepera_common.node_main import LogThrottle, run_node
from khepera_common.node_params import ParameterError, declare_all
from khepera_common.odometry import OdometryState, odometry_step
from .render import TopView
from .sim_params import DISTURBANCE_PARAMS, SIM_PARAMS, apply_profile
from .simulator import Simulator
from khepera_common.world import load_world
from .world_markers import world_markers

AFAP_SLICE_S = 0.01  # as-fast-as-possible: step for this long, then serve callbacks
MAX_CATCH_UP_STEPS = 50  # real-time mode never runs more steps than this in one go


class RobotIO:
    """Publishers, subscriptions and per-robot state of one simulated robot."""

    def __init__(self, node: Node, index: int, name: str, on_wheels, on_twist, global_cmd_vel=False):
        self.index, self.name = index, name
        self.odom_frame, self.frame = rm.robot_frames(name)
        self.pub_prox = node.create_publisher(Proximity, f"{name}/proximity", rm.SENSOR_QOS)
        self.pub_image = node.create_publisher(Image, f"{name}/camera/image_raw", rm.SENSOR_QOS)
        self.pub_odom = node.create_publisher(Odometry, f"{name}/odom", rm.STATE_QOS)
        self.pub_truth = node.create_publisher(Odometry, f"{name}/ground_truth", rm.STATE_QOS)
        self.pub_wheels = node.create_publisher(WheelSpeeds, f"{name}/wheel_speeds", rm.STATE_QOS)
        self.pub_heading = node.create_publisher(HeadingChange, f"{name}/heading_change", rm.STATE_QOS)
        self.pub_contact = node.create_publisher(Contact, f"{name}/contact", rm.STATE_QOS)
        self.pub_ir_marker = None
        if node.p["publish_markers"]:
            from visualization_msgs.msg import Marker

            self.pub_ir_marker = node.create_publisher(Marker, f"{name}/ir_markers", rm.STATE_QOS)
            self.ir_marker = rm.IrMarker(self.frame, node.sim.model)

        node.create_subscription(WheelSpeeds, f"{name}/wheel_cmd", lambda m: on_wheels(index, m), rm.COMMAND_QOS)
        node.create_subscription(Twist, f"{name}/cmd_vel", lambda m: on_twist(index, m), rm.COMMAND_QOS)
        if global_cmd_vel:  # stock teleop tools publish /cmd_vel; one robot can take it unremapped
            node.create_subscription(Twist, "/cmd_vel", lambda m: on_twist(index, m, "/cmd_vel"), rm.COMMAND_QOS)
        self.reset()

    def reset(self):
        self.odom = OdometryState()
        self.last_command_time = 0.0
        self.last_heading = None


class SimNode(Node):
    def __init__(self):
        super().__init__("khepera_sim")
        self.p = declare_all(self, SIM_PARAMS, self._on_params)
        self.profile, self.p = apply_profile(self.p, getattr(self, "_parameter_overrides", {}))
        self.world = load_world(self.p["world"])
        names = list(self.p["robot_names"])
        poses = self._start_poses(names)
        self.sim = Simulator(
            self.world,
            poses=poses,
            seed=self.p["seed"],
            noise=self._noise(self.p),
            disturbance=self._disturbance(self.p),
            speed_limit_units=self.p["speed_limit"],
            control_period_s=self.p["control_period_s"],
            substeps=self.p["physics_substeps"],
            profile=self.profile,
        )
        self.camera = CameraModel(self.p["camera_width"], self.p["camera_height"], self.p["camera_hfov_deg"] * DEG)
        self.top_view = TopView(self.world, self.p["top_view_px_per_m"])
        self._throttle = LogThrottle(1.0)
        teleop = bool(self.p["global_cmd_vel"]) and len(names) == 1 and self._resolves_elsewhere(names[0])
        self.robots = [RobotIO(self, i, n, self._on_wheels, self._on_twist, teleop) for i, n in enumerate(names)]
        self.pub_clock = self.create_publisher(Clock, "/clock", rm.CLOCK_QOS)
        self.pub_top = self.create_publisher(Image, "sim/top_view", rm.SENSOR_QOS)
        self.pub_ball = self.create_publisher(PointStamped, "sim/ball", rm.STATE_QOS) if self.world.ball else None
        self.pub_tf = None
        if self.p["publish_tf"]:
            from tf2_msgs.msg import TFMessage

            self.pub_tf = self.create_publisher(TFMessage, "/tf", rm.TF_QOS)
            self.tf = rm.TfChain(
                [pair for r in self.robots for pair in (("world", r.odom_frame), (r.odom_frame, r.frame))]
            )
        if self.p["publish_markers"]:
            from visualization_msgs.msg import MarkerArray

            self.pub_world = self.create_publisher(MarkerArray, "sim/world_markers", rm.LATCHED_QOS)
            self.pub_world.publish(world_markers(self.world, names, self.sim.model))
        self.create_service(Trigger, "sim/reset", self._srv_reset)
        self.create_service(SetBool, "sim/pause", self._srv_pause)
        self.create_service(Trigger, "sim/step", self._srv_step)
        self.create_service(Trigger, "sim/save_top_view", self._srv_save)
        self.paused = bool(self.p["start_paused"])
        self._views_wall, self._view_tokens = time.monotonic(), 1.0
        self._rebase_clock()
        # The sim makes the time, so its timers pace wall time on the steady clock. On the node's
        # clock, use_sim_time:=true (a shared params file gives it to every node) would have them
        # wait for the /clock that only these timers publish: the sim stood still.
        self._wall_clock = RosClock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(self._timer_period(), self._on_timer, clock=self._wall_clock)
        self._top_timer = None
        self._set_top_view_rate(self.p["top_view_rate_hz"])
        self._publish()
        self.get_logger().info(
            f"simulating {len(names)} robot(s) {names} in world '{self.world.name}' ({self.world.source}), "
            f"step {self.sim.control_period_s} s, real-time factor {self.p['real_time_factor'] or 'max'}"
        )

    # --- parameters -------------------------------------------------------------
    def _resolves_elsewhere(self, name):
        """False when R/cmd_vel already is /cmd_vel (a remap), so nothing is received twice."""
        return self.resolve_topic_name(f"{name}/cmd_vel") != "/cmd_vel"

    def _start_poses(self, names):
        flat = list(self.p["start_poses"])
        if not flat:
            return [self.world.start] * len(names)
        if len(flat) != 3 * len(names):
            raise ParameterError(
                f"parameter 'start_poses' has {len(flat)} numbers for {len(names)} robots (needs {3 * len(names)})"
            )
        return np.array(flat).reshape(-1, 3)

    @staticmethod
    def _noise(p):
        return NoiseModel(ir_sd=p["ir_noise_sd"], wheel_sd_units=p["wheel_noise_sd"], ir_floor=p["ir_floor"])

    @staticmethod
    def _disturbance(p):
        return Disturbance(**{field: float(p[name]) for name, field in DISTURBANCE_PARAMS.items()})

    def _on_params(self, changes: dict):
        """Apply validated runtime changes; returns an error text to refuse them."""
        merged = dict(self.p, **changes)
        try:
            noise, disturbance = self._noise(merged), self._disturbance(merged)
        except ValueError as exc:
            return str(exc)
        self.p = merged
        if not hasattr(self, "sim"):
            return None
        self.sim.noise = noise
        for i in range(self.sim.n_robots):
            self.sim.set_disturbance(i, disturbance)
        self.sim.set_speed_limit(merged["speed_limit"])
        if "real_time_factor" in changes:
            self._rebase_clock()
            self._timer.timer_period_ns = int(self._timer_period() * 1e9)
        if "top_view_rate_hz" in changes:
            self._set_top_view_rate(merged["top_view_rate_hz"])
        return None

    # --- commands ---------------------------------------------------------------
    def _reject(self, index, source, text):
        where = source if source.startswith("/") else f"{self.robots[index].name}/{source}"
        held = self._throttle(where)
        if held is not None:
            more = f" ({held} more since the last report)" if held else ""
            self.get_logger().error(f"{where}: rejected {text}; keeping the last command{more}")

    def _accept(self, index, left, right, source):
        try:
            kept = self.sim.set_command(index, left, right)
        except ValueError as exc:
            self._reject(index, source, f"({exc})")
            return
        kept = tuple(float(k) for k in kept)
        if kept != (left, right):
            self.get_logger().warning(
                f"{self.robots[index].name}/{source}: ({left:g}, {right:g}) clamped to +-{self.sim.speed_limit_units:g} "
                f"units -> ({kept[0]:g}, {kept[1]:g})",
                throttle_duration_sec=2.0,
            )
        self.robots[index].last_command_time = self.sim.time_s

    def _on_wheels(self, index, msg: WheelSpeeds):
        self._accept(index, msg.left, msg.right, "wheel_cmd")

    def _on_twist(self, index, msg: Twist, source="cmd_vel"):
        v, w = msg.linear.x, msg.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self._reject(index, source, f"non-finite twist (linear.x={v}, angular.z={w})")
            return
        # Beyond the limit both wheels shrink by one factor: the curvature is kept (README).
        left, right, factor = scale_to_limit(*self.sim.model.twist_to_units(v, w), self.sim.speed_limit_units)
        if factor < 1.0:
            self.get_logger().info(
                f"{source} (linear.x={v:g}, angular.z={w:g}) exceeds +-{self.sim.speed_limit_units:g} units: both "
                f"wheels scaled by {factor:.3g} -> ({left:g}, {right:g}), same curvature",
                throttle_duration_sec=2.0,
            )
        self._accept(index, left, right, source)

    def _watchdog(self):
        timeout = self.p["command_timeout_s"]
        if timeout <= 0:
            return
        for r in self.robots:
            stale = self.sim.time_s - r.last_command_time >= timeout
            if stale and np.any(self.sim.robots[r.index].command_units != 0):
                self.sim.set_command(r.index, 0.0, 0.0)
                self.get_logger().warning(f"{r.name}: no command for {timeout:g} s (sim time): wheels stopped")

    # --- stepping ---------------------------------------------------------------
    def _timer_period(self):
        rtf = self.p["real_time_factor"]
        return 0.001 if rtf == 0 else min(0.01, self.sim.control_period_s / rtf)

    def _rebase_clock(self):
        self._wall0, self._steps0 = time.monotonic(), self.sim.step_count

    def _on_timer(self):
        if self.paused:
            return
        rtf = self.p["real_time_factor"]
        if rtf == 0:
            end = time.monotonic() + AFAP_SLICE_S
            while time.monotonic() < end and self.context.ok():
                self._step_once()
            return
        due = self._steps0 + int((time.monotonic() - self._wall0) * rtf / self.sim.control_period_s)
        n = due - self.sim.step_count
        if n > MAX_CATCH_UP_STEPS:  # fell behind (slow machine): don't burst, re-anchor
            self.get_logger().warning(
                f"{n} steps behind real time x{rtf:g}: dropping the backlog", throttle_duration_sec=10.0
            )
            self._rebase_clock()
            n = 1
        for _ in range(max(n, 0)):
            self._step_once()

    def _step_once(self):
        if not self.context.ok():  # shutting down (SIGINT/SIGTERM) mid-callback
            return
        self._watchdog()
        self.sim.step()
        try:
            self._publish()
        except Exception:  # a publisher torn down by a shutdown signal
            if self.context.ok():
                raise

    def _views_due(self) -> bool:
        """The views (/tf, IR markers) are for eyes and viewers, which need no more than a screen's
        rate: faster than real time they are thinned by wall clock, since two more DDS messages
        per step cost the as-fast-as-possible sim ~15 % of its rate (bench/bench_sim_rtf.py)."""
        rate = self.p["views_max_rate_hz"]
        if rate == 0:
            return True
        # A token bucket holding up to one second's worth: below the cap every step goes, bursts
        # of catch-up steps included; above it, the views come at the cap.
        now = time.monotonic()
        self._view_tokens = min(max(rate, 1.0), self._view_tokens + (now - self._views_wall) * rate)
        self._views_wall = now
        if self._view_tokens < 1.0:
            return False
        self._view_tokens -= 1.0
        return True

    def _publish(self):
        t = self.sim.time_s
        self.pub_clock.publish(Clock(clock=rm.stamp(t)))
        if self.pub_ball is not None:
            ball = PointStamped()
            ball.header.stamp, ball.header.frame_id = rm.stamp(t), "world"
            ball.point.x, ball.point.y = (float(v) for v in self.sim.ball_position)
            self.pub_ball.publish(ball)
        transforms = []
        views_due = self._views_due()
        tf_wanted = views_due and self.pub_tf is not None and self.pub_tf.get_subscription_count() > 0
        for r in self.robots:
            s = self.sim.robots[r.index]
            ranges = self.sim.proximity_range_m(r.index)
            r.pub_prox.publish(rm.proximity_msg(t, r.frame, s.proximity, ranges))
            r.pub_wheels.publish(rm.wheel_speeds_msg(t, r.frame, *np.rint(s.command_units)))
            if self.sim.step_count > 0:
                r.odom = odometry_step(r.odom, s.encoders, self.sim.control_period_s, self.sim.model)
            else:
                r.odom = odometry_step(OdometryState(), s.encoders, 1.0, self.sim.model)
            r.pub_odom.publish(rm.odometry_msg(t, r.odom_frame, r.frame, r.odom.pose, *r.odom.twist))
            v, w = self.sim.model.units_to_twist(*s.executed_units)
            r.pub_truth.publish(rm.odometry_msg(t, "world", r.frame, s.pose, v, w))
            if tf_wanted:
                # world -> R/odom is where the odometry's origin must be for base_link to sit at the
                # true pose (what a perfect localiser would publish): odometry drift shows as its motion.
                transforms += (rm.compose_inverse(s.pose, r.odom.pose), r.odom.pose)
            # Views cost only while someone looks (as the camera): no subscriber, no message built.
            if views_due and r.pub_ir_marker is not None and r.pub_ir_marker.get_subscription_count() > 0:
                r.pub_ir_marker.publish(r.ir_marker.update(t, ranges))
            if r.last_heading is not None:
                r.pub_heading.publish(
                    rm.heading_change_msg(t, r.frame, s.pose[2] - r.last_heading, self.sim.control_period_s)
                )
            r.last_heading = s.pose[2]
            contact = Contact(in_contact=bool(s.contact))
            contact.header.stamp, contact.header.frame_id = rm.stamp(t), r.frame
            r.pub_contact.publish(contact)
            if self.p["camera_enabled"] and r.pub_image.get_subscription_count() > 0:
                img = render_camera(s.pose, self.world.segments, self.sim.scene_circles(), self.camera, self.sim.model)
                r.pub_image.publish(rm.image_msg(t, f"{r.name}/camera", img))
        if tf_wanted:
            self.pub_tf.publish(self.tf.update(t, transforms))

    # --- top view ---------------------------------------------------------------
    def _set_top_view_rate(self, hz):
        if self._top_timer is not None:
            self.destroy_timer(self._top_timer)
            self._top_timer = None
        if hz > 0:
            self._top_timer = self.create_timer(1.0 / hz, self._publish_top_view, clock=self._wall_clock)

    def _top_view_image(self):
        return self.top_view.draw(
            [r.pose for r in self.sim.robots],
            self.sim.trajectories,
            self.sim.scene_circles(),
            self.sim.model.body_radius_m,
        )

    def _publish_top_view(self):
        if self.pub_top.get_subscription_count() > 0:
            self.pub_top.publish(rm.image_msg(self.sim.time_s, "world", self._top_view_image()))

    # --- services ---------------------------------------------------------------
    def _srv_reset(self, _req, resp):
        self.sim.reset(seed=self.p["seed"])
        for r in self.robots:
            r.reset()
        self._rebase_clock()
        self._publish()
        resp.success, resp.message = True, f"reset to the start poses, seed {self.p['seed']}"
        return resp

    def _srv_pause(self, req, resp):
        self.paused = bool(req.data)
        if not self.paused:
            self._rebase_clock()
        resp.success, resp.message = True, "paused" if self.paused else "running"
        return resp

    def _srv_step(self, _req, resp):
        if not self.paused:
            resp.success, resp.message = False, "single steps only while paused (call sim/pause true first)"
            return resp
        self._step_once()
        resp.success, resp.message = True, f"t = {self.sim.time_s:.3f} s"
        return resp

    def _srv_save(self, _req, resp):
        try:
            path = self.top_view.save_png(self.p["top_view_path"], self._top_view_image())
        except OSError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        resp.success, resp.message = True, str(path.resolve())
        return resp


TOPICS = [  # for --help; R = each name in robot_names
    "pub R/proximity          khepera_msgs/Proximity     8 raw IR readings 0..1023, calibrated range m",
    "pub R/odom               nav_msgs/Odometry          wheel odometry (m, rad, m/s), frame R/odom -> R/base_link",
    "pub R/ground_truth       nav_msgs/Odometry          true pose, frame world",
    "pub R/wheel_speeds       khepera_msgs/WheelSpeeds   the command being executed, speed units (8 mm/s)",
    "pub R/heading_change     khepera_msgs/HeadingChange heading change per step, rad CCW",
    "pub R/contact            khepera_msgs/Contact       stopped by an obstacle this step",
    "pub R/camera/image_raw   sensor_msgs/Image          rgb8, while subscribed and camera_enabled",
    "pub /clock               rosgraph_msgs/Clock        simulated time",
    "pub /tf                  tf2_msgs/TFMessage         world -> R/odom -> R/base_link, each step, <= views_max_rate_hz (publish_tf)",
    "pub sim/world_markers    visualization_msgs/MarkerArray  walls, landmarks, robot bodies; latched",
    "pub R/ir_markers         visualization_msgs/Marker  IR readings as segments in R/base_link",
    "pub sim/top_view         sensor_msgs/Image          top-down view, while subscribed",
    "sub R/wheel_cmd          khepera_msgs/WheelSpeeds   wheel command, speed units",
    "sub R/cmd_vel, /cmd_vel  geometry_msgs/Twist        m/s, rad/s (/cmd_vel: one robot, global_cmd_vel)",
    "srv sim/reset, sim/step  std_srvs/Trigger; sim/pause std_srvs/SetBool; sim/save_top_view std_srvs/Trigger",
]


def main(args=None):
    # A world or pose that can't be used raises ValueError from the core: a config error too.
    return run_node(SimNode, "khepera_sim", args, config_errors=(ParameterError, ValueError), topics=TOPICS)


if __name__ == "__main__":
    sys.exit(main())
