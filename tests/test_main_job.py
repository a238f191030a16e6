"""The README's main job, shortened: three processes, a bag read back by a second reader."""
import subprocess
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def test_main_job_records_a_bag_that_mcap_reads_back(tmp_path):
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "scripts/main_job.py", "--out", str(out), "--sim-seconds", "3",
                        "--real-time-factor", "4"], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "trajectory.png").stat().st_size > 1000
    assert (out / "bag" / "metadata.yaml").exists()
    # A second, independent reader: mcap's own, with its ROS 2 decoder.
    mcap_file = next((out / "bag").glob("*.mcap"))
    stamps, commands = [], []
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, msg in reader.iter_decoded_messages(
                topics=["/khepera/ground_truth", "/khepera/wheel_cmd"]):
            if channel.topic == "/khepera/ground_truth":
                stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            else:
                commands.append((msg.left, msg.right))
    # 3 s at 10 Hz, every step recorded (the sim waits for the recorder before it runs).
    assert len(stamps) >= 30 and stamps == sorted(stamps)
    steps = [round(b - a, 6) for a, b in zip(stamps, stamps[1:])]
    assert set(steps) == {0.1}
    assert len(commands) >= 29 and any(l != 0 or r != 0 for l, r in commands)
