"""Sim node, then driver + serial emulator, under the same downstream node with the same
parameters: the pipeline moves from simulation to the (emulated) robot by swapping one node.

The downstream node is `ros2 run anticipation controller` (Braitenberg: khepera/proximity
in, khepera/wheel_cmd out). The robot side gets the parameters the sim node and the driver
share, with the same values; nothing else differs between the two runs but the node."""

import math


from ros_harness import SENSOR_QOS, NodeProcess, Probe
from test_driver_ros import START_POSE, driver_process, emulator_process

from khepera_msgs.msg import Proximity, WheelSpeeds  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from khepera_common.ros_msgs import COMMAND_QOS, STATE_QOS  # noqa: E402

CONTROLLER = dict(base_speed=5.0, turn_gain=12.0)  # identical in both runs
SHARED = dict(
    robot_names=["khepera"], control_period_s=0.1, speed_limit=20.0, command_timeout_s=1.0, ir_floor=100.0
)  # names both robot nodes declare


def run_pipeline():
    """Start the robot side, then the controller; check the closed loop works. Returns what was seen."""
    controller = NodeProcess("anticipation", "controller", params=CONTROLLER)
    with Probe("swap") as probe:
        prox = probe.subscribe(Proximity, "/khepera/proximity", SENSOR_QOS)
        cmd = probe.subscribe(WheelSpeeds, "/khepera/wheel_cmd", COMMAND_QOS)
        executed = probe.subscribe(WheelSpeeds, "/khepera/wheel_speeds", STATE_QOS)
        odom = probe.subscribe(Odometry, "/khepera/odom", STATE_QOS)
        with controller:
            for sub in (prox, cmd, executed, odom):
                probe.wait_for_publishers(sub)
            # The controller reacts to the robot's readings ...
            probe.wait_for(cmd, lambda m: m.left > 0 and m.right > 0)

            # ... the robot executes its commands (rounded to integers) ...
            def executed_a_command(m):
                sent = {(float(round(c.left)), float(round(c.right))) for c in probe.messages(cmd)}
                return m.left > 0 and m.right > 0 and (m.left, m.right) in sent

            probe.wait_for(executed, executed_a_command)
            # ... and moves: wheel odometry from the encoders advances.
            probe.wait_for(odom, lambda m: math.hypot(m.pose.pose.position.x, m.pose.pose.position.y) > 0.01)
            last = probe.messages(prox)[-1]
        assert controller.proc.returncode == 0
    return last


def test_same_controller_drives_the_sim_then_the_serial_robot(tmp_path):
    sim = NodeProcess(
        "khepera_sim",
        "sim",
        params=dict(SHARED, world="arena", start_poses=START_POSE, camera_enabled=False, top_view_rate_hz=0.0),
    )
    with sim:
        seen_sim = run_pipeline()
    assert sim.stop() == 0

    emu, link, log = emulator_process(tmp_path)
    with emu:
        emu.wait_for_log("virtual Khepera II on")
        drv = driver_process(link, **SHARED)
        with drv:
            seen_real = run_pipeline()
        assert drv.proc.returncode == 0
    # Same message type and layout from both robot nodes
    assert len(seen_sim.raw) == len(seen_real.raw) == 8
    assert seen_sim.header.frame_id == seen_real.header.frame_id == "khepera/base_link"
    # the controller's commands reached the emulated robot over the serial line
    assert any(rx.startswith("D,") and rx != "D,0,0" for rx in log.received())
