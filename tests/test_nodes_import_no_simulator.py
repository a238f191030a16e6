"""The robot side installs without the simulator: importing the driver, the camera node,
the shared package, the anticipation pipeline's nodes (controller, predictor, correction)
and the demonstration nodes (teleop, recorder, replay) must not load khepera_sim, pymunk
or numba (a lab that drives a real robot installs none of them). Each set is imported in a
fresh interpreter, so one module's imports cannot hide another's."""

import subprocess
import sys

import pytest

SIMULATOR_SIDE = ("khepera_sim", "pymunk", "numba")
ROBOT_SIDE = {
    "driver": (
        "khepera_common.model",
        "khepera_common.odometry",
        "khepera_common.ros_msgs",
        "khepera_driver.driver_node",
        "khepera_driver.camera_node",
    ),
    "anticipation": ("anticipation.controller_node", "anticipation.predictor_node", "anticipation.correction_node"),
    "demonstrations": ("lbd_recorder.teleop_node", "lbd_recorder.record_node", "lbd_recorder.replay_node"),
}


def loaded_simulator_modules(modules) -> tuple:
    """(return code, the simulator-side modules loaded by importing `modules`, stderr)."""
    code = (
        f"import sys; import {', '.join(modules)};"
        f"bad = [m for m in {SIMULATOR_SIDE!r} if m in sys.modules];"
        "print(','.join(bad)); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return r.returncode, r.stdout.strip(), r.stderr[-500:]


@pytest.mark.parametrize("side", sorted(ROBOT_SIDE))
def test_robot_side_nodes_import_no_simulator(side):
    rc, bad, err = loaded_simulator_modules(ROBOT_SIDE[side])
    assert rc == 0, f"{side} pulled in: {bad} {err}"


def test_the_check_sees_a_module_that_loads_the_simulator():
    """The check itself: a module that needs the simulator is caught."""
    rc, bad, _ = loaded_simulator_modules(["khepera_sim.simulator"])
    assert rc == 1 and "khepera_sim" in bad.split(",") and "pymunk" in bad.split(",")
