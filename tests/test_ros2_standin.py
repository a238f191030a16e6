"""The `ros2` stand-in: resolution through the ament index, errors, exit codes, args."""

import subprocess


def ros2(*args, timeout=30):
    return subprocess.run(["ros2", *args], capture_output=True, text=True, timeout=timeout)


def test_unknown_package_lists_the_known_ones():
    r = ros2("run", "no_such_pkg", "x")
    assert r.returncode == 1
    assert "Package 'no_such_pkg' not found" in r.stderr and "khepera_sim" in r.stderr


def test_unknown_executable_lists_the_package_executables():
    r = ros2("run", "khepera_sim", "nope")
    assert r.returncode == 1
    assert "No executable 'nope' in package 'khepera_sim'" in r.stderr and "sim" in r.stderr


def test_ros_args_pass_through_and_the_exit_code_is_the_nodes():
    r = ros2("run", "khepera_sim", "sim", "--ros-args", "-p", "no_such_param:=3")
    assert r.returncode == 2
    assert "unknown parameter(s) ['no_such_param']" in r.stderr


def test_pkg_executables():
    r = ros2("pkg", "executables", "khepera_sim")
    assert r.returncode == 0 and "khepera_sim sim" in r.stdout.splitlines()


def test_lbd_recorder_is_a_bare_command_too():
    r = subprocess.run(["lbd_recorder"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "usage: lbd_recorder COMMAND" in r.stderr and "recover" in r.stderr
    r = subprocess.run(["lbd_recorder", "nope"], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "recover" in r.stdout + r.stderr  # ros2 run lists the executables
