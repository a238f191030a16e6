"""The driver side installs without the simulator: importing the driver, the camera node
and the shared package must not load khepera_sim, pymunk or numba (a lab that drives a real robot installs none of them)."""
import subprocess
import sys


def test_driver_imports_no_simulator():
    code = ("import sys, khepera_common.model, khepera_common.odometry, khepera_common.ros_msgs, "
            "khepera_driver.driver_node, khepera_driver.camera_node;"
            "bad = [m for m in ('khepera_sim', 'pymunk', 'numba') if m in sys.modules];"
            "print(','.join(bad)); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, f"driver side pulled in: {r.stdout.strip()} {r.stderr[-500:]}"
