"""The `ros` marker's judgement (tests/ros_marking.py): a test file needs ROS when it imports
a ROS module, directly, inside a function or through workspace modules and test helpers,
when it runs `ros2`, or when ROS_FILES names it; the pure cores' tests stay unmarked."""

import pathlib

import pytest

from ros_marking import ROS_FILES, needs_ros, ros_tests

TESTS = pathlib.Path(__file__).resolve().parent


@pytest.mark.parametrize(
    "source",
    [
        "import rclpy\n",
        "def test_x():\n    from khepera_msgs.msg import Proximity\n",
        "from sensor_msgs.msg import Joy\n",
        "from ros_harness import NodeProcess\n",  # a helper that imports rclpy
        "from khepera_common.ros_msgs import SENSOR_QOS\n",  # a workspace module that imports khepera_msgs
        "from khepera_common import ros_msgs\n",  # ... named as a submodule
        "import subprocess\nsubprocess.run(['ros2', 'run', 'khepera_sim', 'sim'])\n",
    ],
)
def test_what_needs_ros_is_marked(tmp_path, source):
    f = tmp_path / "test_probe_ros.py"
    f.write_text(source)
    assert needs_ros(f)


@pytest.mark.parametrize(
    "source",
    [
        "import numpy as np\n",
        "from khepera_common.model import DEFAULT_MODEL\n",
        "from khepera_sim.simulator import Simulator\n",
        "from khepera_learning.esn import ESNModel\n",
        "text = 'see the ros2 docs'\n",
    ],
)
def test_the_cores_are_not(tmp_path, source):
    f = tmp_path / "test_probe_core.py"
    f.write_text(source)
    assert not needs_ros(f)


def test_the_files_of_the_suite():
    assert needs_ros(TESTS / "test_sim_ros.py") and needs_ros(TESTS / "test_cli_verbs.py")
    assert not needs_ros(TESTS / "test_sim_core.py") and not needs_ros(TESTS / "test_learning_esn.py")
    assert ros_tests(TESTS / "test_ray_backend.py") == {"test_main_job_and_local_campaigns_do_not_need_ray"}
    for key in ROS_FILES:  # every entry names a file and test that exist
        name, _, test = key.partition("::")
        assert (TESTS / name).is_file(), key
        assert not test or f"def {test}(" in (TESTS / name).read_text(), key
