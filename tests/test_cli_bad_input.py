"""Bad input from the command line, as a user types it: separate processes, real files,
real ptys. Nothing of the user's is destroyed, every configuration error is one line and
exit code 2, a too-fast Twist keeps its curvature, floods of bad commands are throttled."""

import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from geometry_msgs.msg import Twist
from khepera_msgs.msg import Contact, WheelSpeeds
from ros_harness import COMMAND_QOS, NodeProcess, Probe
from std_srvs.srv import Trigger

ROOT = pathlib.Path(__file__).resolve().parents[1]
STATE_QOS = 10
# twist_to_units(0.5 m/s, 1.0 rad/s) = (59.19, 65.81) units; scaled together to the limit 20:
# (17.99, 20) -> the robot executes (18, 20), still turning left. Clipped wheel by wheel it was (20, 20).
TELEOP_TWIST = (0.5, 1.0)
TELEOP_WHEELS = (18.0, 20.0)


def run(cmd, timeout=60, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def one_line_error(r, words):
    """Exit code 2, no traceback, the words on one line of stderr."""
    text = r.stdout + r.stderr
    assert r.returncode == 2, text
    assert "Traceback" not in text, text
    assert any(words in line for line in r.stderr.splitlines()), text


def twist(v, w):
    msg = Twist()
    msg.linear.x, msg.angular.z = float(v), float(w)
    return msg


# --- configuration errors: one line, exit 2 ----------------------------------------------------
def test_malformed_ros_args_and_params_files_are_one_line_errors(tmp_path):
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("x: [\n")
    flat = tmp_path / "flat.yaml"
    flat.write_text("speed_limit: 10\n")
    cases = [
        (["-p", "seed:=[1,"], "parameter 'seed': value '[1,' is not valid YAML"),
        (["-p", "seed"], "expected -p NAME:=VALUE"),
        (["--params-file", str(tmp_path / "missing.yaml")], f"params file {tmp_path / 'missing.yaml'}: no such file"),
        (["--params-file", str(bad_yaml)], f"params file {bad_yaml}: not valid YAML at line"),
        (["--params-file", str(flat)], "ros__parameters"),
        (["--params-file", str(tmp_path)], "is a directory"),
    ]
    for ros_args, words in cases:
        one_line_error(run(["ros2", "run", "khepera_sim", "sim", "--ros-args", *ros_args]), words)


def test_a_namespaced_params_file_is_still_accepted(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/lab:\n  khepera_sim:\n    ros__parameters:\n      speed_limit: 500.0\n")
    r = run(["ros2", "run", "khepera_sim", "sim", "--ros-args", "-r", "__ns:=/lab", "--params-file", str(f)])
    one_line_error(r, "parameter 'speed_limit' must be in")  # the file's value reached the node


def test_bad_worlds_and_robot_lists_name_the_problem(tmp_path):
    huge = tmp_path / "huge.yaml"
    huge.write_text("boxes: [[0, 0, 1" + "0" * 400 + ", 1, 0]]\n")
    big = tmp_path / "big.yaml"
    big.write_text("boxes: [[0, 0, 1.0e+300, 1, 0]]\n")
    folder = tmp_path / "worlds.yaml"
    folder.mkdir()
    cases = [
        ({"world": str(huge)}, f"world file {huge}: boxes[0][2]: number too large"),
        ({"world": str(big)}, f"world file {big}: boxes[0][2]: expected a finite number of magnitude"),
        ({"world": str(folder)}, f"world file {folder}: is a directory"),
        ({"robot_names": "[]"}, "must name at least one robot"),
    ]
    for params, words in cases:
        args = [a for k, v in params.items() for a in ("-p", f"{k}:={v}")]
        r = run(["ros2", "run", "khepera_sim", "sim", "--ros-args", *args])
        one_line_error(r, words)
        assert "got None" not in r.stderr and "no such file" not in r.stderr


def test_an_empty_list_override_is_an_empty_list_not_none():
    r = run(["ros2", "run", "khepera_driver", "driver", "--ros-args", "-p", "robot_names:=[]"])
    one_line_error(r, "'robot_names' must name exactly one robot")
    assert "got []" in r.stderr and "None" not in r.stderr


# --- the serial emulator never replaces what it did not make --------------------------------------
def test_emulator_refuses_to_replace_a_file_a_foreign_link_or_use_an_impossible_folder(tmp_path):
    precious = tmp_path / "notes.txt"
    precious.write_text("my notes\n")
    foreign = tmp_path / "link"
    foreign.symlink_to(precious)
    blocker = tmp_path / "plain_file"
    blocker.write_text("")
    for link, words in [
        (precious, "exists and is a file"),
        (foreign, "is a link to"),
        (tmp_path, "is a directory"),
        (blocker / "sub" / "ttyKH0", "does not exist and can't be created"),
    ]:
        r = run(["ros2", "run", "khepera_sim", "serial_emulator", "--ros-args", "-p", f"link_path:={link}"])
        one_line_error(r, words)
    assert precious.read_text() == "my notes\n"
    assert foreign.is_symlink() and os.readlink(foreign) == str(precious)


def test_emulator_reuses_its_own_stale_link(tmp_path):
    link = tmp_path / "ttyKH0"
    link.symlink_to("/dev/pts/999")  # left behind by an emulator that was killed
    with NodeProcess("khepera_sim", "serial_emulator", params={"link_path": str(link)}) as emu:
        emu.wait_for_log("virtual Khepera II on")
        assert os.readlink(link).startswith("/dev/pts/") and os.readlink(link) != "/dev/pts/999"
        assert emu.stop() == 0
    assert not os.path.lexists(link)


# --- the sim node: commands -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    proc = NodeProcess(
        "khepera_sim",
        "sim",
        params={"start_paused": True, "camera_enabled": False, "world": "arena", "command_timeout_s": 0.0},
    )
    proc.start()
    probe = Probe("bad_input")
    subs = dict(
        wheels=probe.subscribe(WheelSpeeds, "/khepera/wheel_speeds", STATE_QOS),
        contact=probe.subscribe(Contact, "/khepera/contact", STATE_QOS),
    )
    pubs = dict(
        twist=probe.publisher(Twist, "/khepera/cmd_vel", COMMAND_QOS),
        teleop=probe.publisher(Twist, "/cmd_vel", COMMAND_QOS),
        wheels=probe.publisher(WheelSpeeds, "/khepera/wheel_cmd", COMMAND_QOS),
    )
    for sub in subs.values():
        probe.wait_for_publishers(sub)
    for pub in pubs.values():
        probe.wait_for_subscribers(pub)
    yield dict(proc=proc, probe=probe, **subs, pub=pubs)
    probe.close()
    proc.stop()


def executed_after(s, publish, expected, tries=50):
    """Publish, step the paused sim until wheel_speeds shows `expected`; return what it showed."""
    probe = s["probe"]
    seen = None
    for _ in range(tries):
        publish()
        r = probe.call(Trigger, "/sim/step")
        t = float(r.message.split("=")[1].split()[0])
        msg = probe.wait_for(s["wheels"], lambda m: abs(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - t) < 1e-6)
        seen = (msg.left, msg.right)
        if seen == expected:
            break
    return seen


def test_a_twist_beyond_the_limit_keeps_its_curvature(sim):
    pub = sim["pub"]["twist"]
    assert executed_after(sim, lambda: pub.publish(twist(*TELEOP_TWIST)), TELEOP_WHEELS) == TELEOP_WHEELS
    sim["proc"].wait_for_log("both wheels scaled by")


def test_stock_teleop_on_the_global_cmd_vel_drives_the_single_robot(sim):
    pub = sim["pub"]["teleop"]
    # 0.04 m/s, -0.5 rad/s -> (6.66, 3.34) units -> executed (7, 3)
    assert executed_after(sim, lambda: pub.publish(twist(0.04, -0.5)), (7.0, 3.0)) == (7.0, 3.0)


def test_clamp_messages_show_plain_numbers(sim):
    pub = sim["pub"]["wheels"]
    assert executed_after(sim, lambda: pub.publish(WheelSpeeds(left=30.0, right=-25.0)), (20.0, -20.0)) == (20, -20)
    line = sim["proc"].wait_for_log("clamped to")
    assert "(30, -25) clamped to +-20 units -> (20, -20)" in line and "np." not in sim["proc"].log


def test_a_flood_of_nan_commands_logs_about_one_line_a_second(sim):
    pub = sim["pub"]["twist"]
    sent = 400
    for _ in range(sent):
        pub.publish(twist(math.nan, 0.0))
        time.sleep(0.001)  # pace the flood so that the node takes most of it in
    # A valid command after the flood: once it is executed, the flood has been handled.
    wheel_pub = sim["pub"]["wheels"]
    assert executed_after(sim, lambda: wheel_pub.publish(WheelSpeeds(left=3.0, right=4.0)), (3.0, 4.0)) == (3, 4)
    lines = [ln for ln in sim["proc"].log.splitlines() if "rejected non-finite twist" in ln]
    assert 1 <= len(lines) <= 5, "\n".join(lines)


def test_contact_is_stamped_with_the_sim_time(sim):
    r = sim["probe"].call(Trigger, "/sim/step")
    t = float(r.message.split("=")[1].split()[0])
    msg = sim["probe"].wait_for(
        sim["contact"], lambda m: abs(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - t) < 1e-6
    )
    assert msg.header.frame_id == "khepera/base_link" and isinstance(msg.in_contact, bool)


# --- a big world does not take gigabytes -----------------------------------------------------------
def rss_mb(pid):
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_a_100_m_world_starts_small_and_its_top_view_is_bounded(tmp_path):
    world = tmp_path / "big.yaml"
    world.write_text(
        "unit_m: 1.0\nboxes: [[0, 0, 100, 0.5, 0], [0, 99.5, 100, 100, 0], [0, 0, 0.5, 100, 0],"
        " [99.5, 0, 100, 100, 0]]\nstart: {x: 50, y: 50}\n"
    )
    png = tmp_path / "top.png"
    with NodeProcess(
        "khepera_sim",
        "sim",
        params={"world": str(world), "camera_enabled": False, "top_view_path": str(png), "start_paused": True},
        ros_args=["-r", "__ns:=/big"],
    ) as proc:  # apart from the module's other sim
        proc.wait_for_log("simulating 1 robot")
        assert rss_mb(proc.proc.pid) < 500  # was 2.7 GB: a 30000 x 30000 image up front
        with Probe("big_world") as probe:
            assert probe.call(Trigger, "/big/sim/save_top_view").success
        import cv2

        h, w = cv2.imread(str(png)).shape[:2]
        assert max(h, w) <= 4096 and min(h, w) > 1000
        assert rss_mb(proc.proc.pid) < 600


# --- the driver ---------------------------------------------------------------------------------------
def test_a_driver_that_never_connected_does_not_claim_a_failed_stop(tmp_path):
    drv = NodeProcess("khepera_driver", "driver", params={"port": str(tmp_path / "no_such_tty")}).start()
    drv.wait_for_log("Khepera II driver for")
    assert drv.stop(signal.SIGINT) == 0
    assert "never answered, nothing to stop" in drv.log and "not acknowledged" not in drv.log


def test_the_driver_scales_a_fast_twist_and_takes_the_global_cmd_vel(tmp_path):
    link = tmp_path / "emu" / "ttyKH0"
    emu = NodeProcess(
        "khepera_sim", "serial_emulator", params={"link_path": str(link), "baud": 115200, "noise": False}
    ).start()
    drv = None
    try:
        emu.wait_for_log("virtual Khepera II on")
        drv = NodeProcess("khepera_driver", "driver", params={"port": str(link), "baud": 115200}).start()
        with Probe("driver_twist") as probe:
            speeds = probe.subscribe(WheelSpeeds, "/khepera/wheel_speeds", STATE_QOS)
            own = probe.publisher(Twist, "/khepera/cmd_vel", COMMAND_QOS)
            teleop = probe.publisher(Twist, "/cmd_vel", COMMAND_QOS)
            probe.wait_for_publishers(speeds)
            probe.wait_for_subscribers(own)
            probe.wait_for_subscribers(teleop)
            drv.wait_for_log("connected to")
            for pub, tw, want in [(own, TELEOP_TWIST, TELEOP_WHEELS), (teleop, (0.04, -0.5), (7.0, 3.0))]:

                def seen(m, want=want):
                    return (m.left, m.right) == want

                deadline = time.monotonic() + 20
                while time.monotonic() < deadline and not any(seen(m) for m in probe.messages(speeds)):
                    pub.publish(twist(*tw))  # commands are latest-wins: repeat until executed
                    time.sleep(0.1)
                assert probe.wait_for(speeds, seen, timeout=5)
    finally:
        if drv is not None:
            drv.stop()
        emu.stop()


# --- the main job ----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args,words",
    [
        (["--world", "nope"], "--world: world 'nope': neither a file nor a bundled world"),
        (["--sim-seconds", "-5"], "--sim-seconds must be a finite number > 0, got -5"),
        (["--sim-seconds", "nan"], "--sim-seconds must be a finite number > 0, got nan"),
        (["--real-time-factor", "inf"], "--real-time-factor must be in [0, 1000]"),
    ],
)
def test_main_job_checks_its_arguments_before_starting_anything(tmp_path, args, words):
    out = tmp_path / "job"
    r = run([sys.executable, "scripts/main_job.py", "--out", str(out), *args], cwd=ROOT)
    one_line_error(r, words)
    assert not list(out.glob("*.log"))  # no node was started


def test_main_job_refuses_an_unwritable_output(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = run([sys.executable, "scripts/main_job.py", "--out", str(blocker / "out")], cwd=ROOT)
    one_line_error(r, f"--out {blocker / 'out'}: can't write there")


def children(pid):
    kids = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append((int(stat.parent.name), cmdline))
    return kids


def test_main_job_ends_at_once_when_a_node_dies(tmp_path):
    out = tmp_path / "job"
    job = subprocess.Popen(
        [sys.executable, "scripts/main_job.py", "--out", str(out), "--sim-seconds", "600"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        sim = []
        while time.monotonic() < deadline and not sim:
            log = out / "sim.log"
            if log.exists() and "simulating" in log.read_text():
                sim = [pid for pid, cmd in children(job.pid) if "khepera_sim" in cmd]
            time.sleep(0.1)
        assert sim, "the sim never started"
        os.kill(sim[0], signal.SIGKILL)
        _, err = job.communicate(timeout=40)  # it used to wait out its 2.5 min timeout
    finally:
        if job.poll() is None:
            job.kill()
            job.wait()
    assert job.returncode == 1, err
    assert "main_job: sim exited with code -9; the job stopped at once" in err
    assert "simulating 1 robot" in err  # the sim's own log tail
    assert not [pid for pid, _ in children(job.pid)]
