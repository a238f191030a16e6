"""The README's main job, shortened: the chapter-3 pipeline (sim, controller, predictor,
correction, recorder as separate processes) and the run without correction, bags read
back by a second reader."""

import subprocess
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from khepera_common.profiles import get_profile

PERIOD = get_profile("thesis").control_period_s  # the main job runs the chapter's profile


def read(bag, topics):
    out = {t: [] for t in topics}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(topics=topics):
            out[channel.topic].append(msg)
    return out


def stamp(m):
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


def test_main_job_records_the_pipeline_and_mcap_reads_it_back(tmp_path):
    out = tmp_path / "demo"
    seconds = 8.0
    r = subprocess.run(
        [
            sys.executable,
            "scripts/main_job.py",
            "--out",
            str(out),
            "--sim-seconds",
            str(seconds),
            "--real-time-factor",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "trajectory.png").stat().st_size > 1000
    for bag in ("bag", "bag_without_correction"):
        assert (out / bag / "metadata.yaml").exists()
    # A second, independent reader: mcap's own, with its ROS 2 decoder.
    got = read(
        out / "bag",
        ["/khepera/ground_truth", "/khepera/wheel_cmd", "/khepera/anticipation_state", "/khepera/wheel_speeds"],
    )
    stamps = [stamp(m) for m in got["/khepera/ground_truth"]]
    n = int(seconds / PERIOD)
    # every step recorded (the sim waits for the recorder and the pipeline before it runs)
    assert len(stamps) >= n - 2 and stamps == sorted(stamps)
    assert {round(b - a, 6) for a, b in zip(stamps, stamps[1:])} == {PERIOD}
    commands = [(m.left, m.right) for m in got["/khepera/wheel_cmd"]]
    assert len(commands) >= n - 3 and any(left != 0 or right != 0 for left, right in commands)
    # the correction raised alpha_left against the -1 unit on the left wheel
    states = got["/khepera/anticipation_state"]
    assert len(states) >= n - 3 and states[-1].alpha_left >= 0.5, [s.alpha_left for s in states]
    plain = read(
        out / "bag_without_correction",
        ["/khepera/ground_truth", "/khepera/anticipation_state", "/khepera/wheel_cmd", "/khepera/wheel_speeds"],
    )
    assert len(plain["/khepera/ground_truth"]) >= n - 2 and not plain["/khepera/anticipation_state"]
    for run in (got, plain):
        first_step_runs_the_first_command(run["/khepera/wheel_cmd"], run["/khepera/wheel_speeds"])


def first_step_runs_the_first_command(commands, executed):
    """No step lost at the start: the loop answered the start state (t = 0) before the sim
    ran, and the sim's first step executed that command (wheel_speeds at t = one period
    is what the step ending there ran), not (0, 0) while the command was in flight."""
    assert commands and stamp(commands[0]) == 0.0, [stamp(m) for m in commands[:5]]
    ran = {round(stamp(m), 6): (m.left, m.right) for m in executed}
    first = (float(round(commands[0].left)), float(round(commands[0].right)))
    assert first != (0.0, 0.0) and ran[round(PERIOD, 6)] == first, (first, sorted(ran.items())[:4])
