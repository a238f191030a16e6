"""Nothing of the user's is ever moved or changed: recover, train, evaluate and the recorder
run against a folder that holds the user's own files (a few files, a subfolder, a hidden
file) beside the bags, including attempts to write over them, and afterwards every one of
those files is in its place with the same bytes. Real processes (`lbd_recorder ...`,
`ros2 run lbd_recorder record`), real bags, real DDS."""

import os
import pathlib
import signal
import subprocess
import time

import pytest

from khepera_msgs.msg import Proximity
from lbd_recorder.bag_reader import topic_counts
from lbd_training.scripted_teacher import demonstration_bag
from ros_harness import COMMAND_QOS, NodeProcess, Probe

USER_FILES = {
    "notes.txt": b"my lab notes\n",
    "notes.md": b"# notes I wrote myself\n",
    "report.md": b"# a report of my own\n",
    "data.csv": b"t,x\n0,1\n",
    ".hidden": b"settings",
    "photos/a.jpg": b"\xff\xd8\xff\xe0 a photo",
    "photos/deeper/b.png": b"\x89PNG a picture",
}


def lbd(*args, cwd=None):
    return subprocess.run(["lbd_recorder", *map(str, args)], capture_output=True, text=True, timeout=300, cwd=cwd)


def snapshot(paths):
    return {p: (p.read_bytes(), p.stat().st_mode) for p in paths}


def refused(done):
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr


def record_a_little(bag: pathlib.Path, probe, sig):
    node = NodeProcess(
        "lbd_recorder", "record", params={"output": str(bag), "topics": ["/khepera/proximity"], "chunk_period_s": 0.05}
    ).start()
    try:
        pub = probe.publisher(Proximity, "/khepera/proximity", qos=COMMAND_QOS)
        node.wait_for_log("recording /khepera/proximity")
        probe.wait_for_subscribers(pub)
        for i in range(50):
            msg = Proximity()
            msg.raw = [i] * 8
            pub.publish(msg)
            time.sleep(0.005)
        probe.wait_until(lambda: next(bag.glob("*.mcap")).stat().st_size > 2000, what="chunks on disk")
        if sig == signal.SIGKILL:
            os.killpg(node.proc.pid, signal.SIGKILL)
            node.wait_exit()
        else:
            assert node.stop(sig) == 0
    finally:
        node.stop(signal.SIGKILL)


@pytest.fixture()
def user(tmp_path):
    root = tmp_path / "user"
    for rel, data in USER_FILES.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    return root


def test_every_command_leaves_the_users_files_in_place(user):
    mine = [user / rel for rel in USER_FILES]
    demo = demonstration_bag(user / "demo", 120, seed=4)
    held_out = demonstration_bag(user / "held_out", 120, seed=5)
    inputs = [p for b in (demo, held_out) for p in b.iterdir()]
    before = snapshot(mine + inputs)

    # the recorder: a clean stop and a SIGKILL, both in the user's folder; replacing the folder is refused
    probe = Probe("user_files")
    try:
        record_a_little(user / "recorded", probe, signal.SIGINT)
        record_a_little(user / "killed", probe, signal.SIGKILL)
    finally:
        probe.close()
    refused(
        subprocess.run(
            ["ros2", "run", "lbd_recorder", "record", "--ros-args", "-p", f"output:={user}", "-p", "overwrite:=true"],
            capture_output=True,
            text=True,
            timeout=60,
        )
    )

    # recover: the killed bag folder (only its bag: rebuilt in place), a bare .mcap copied into
    # the user's folder, the same into a subfolder, and -o into the folder
    killed = {p.name: p.read_bytes() for p in (user / "killed").iterdir()}
    assert lbd("recover", user / "killed").returncode == 0
    assert {p.name: p.read_bytes() for p in (user / "killed.damaged").iterdir()} == killed
    crash = user / "crash.mcap"
    crash.write_bytes(killed["killed.mcap"])
    (user / "photos" / "crash.mcap").write_bytes(killed["killed.mcap"])
    before |= snapshot([crash, user / "photos" / "crash.mcap"])
    assert lbd("recover", crash).returncode == 0
    assert lbd("recover", "crash.mcap", cwd=user / "photos").returncode == 0
    assert lbd("recover", "-o", user / "rebuilt", crash).returncode == 0
    refused(lbd("recover", "-o", user / "notes.txt", crash))
    refused(lbd("recover", "-o", user / "photos", crash))
    for bag in ("killed", "crash.recovered", "photos/crash.recovered", "rebuilt"):
        assert topic_counts(user / bag)["/khepera/proximity"] > 0

    # train: results into the user's folder; writing over the user's files or the inputs is refused
    quick = ["--model", "esn", "--repetitions", "1"]
    assert lbd("train", "--train", demo, "--test", held_out, *quick, "--out-dir", user / "models").returncode == 0
    refused(lbd("train", "--train", demo, *quick, "--out", user / "notes.txt"))
    refused(lbd("train", "--train", demo, *quick, "--out", user / "m.npz", "--report", user / "notes.md"))
    refused(lbd("train", "--train", demo, *quick, "--overwrite", "--out", demo / "demo.mcap"))
    refused(lbd("train", "--train", demo, *quick, "--out-dir", user))  # user/report.md is the user's
    refused(lbd("train", "--train", demo, *quick, "--overwrite", "--out", user / "photos"))

    # evaluate: the results beside the user's files; over them is refused
    model = user / "models" / "esn.npz"
    assert lbd("evaluate", "--model", model, "--bags", held_out, "--json", user / "ev.json").returncode == 0
    refused(lbd("evaluate", "--model", model, "--bags", held_out, "--json", user / "data.csv"))
    refused(lbd("evaluate", "--model", model, "--bags", held_out, "--overwrite", "--json", held_out / "metadata.yaml"))

    after = {p: (p.read_bytes(), p.stat().st_mode) for p in before if p.exists()}
    assert sorted(map(str, before.keys() - after.keys())) == [], "files of the user's were moved or removed"
    changed = sorted(str(p) for p in before if after[p] != before[p])
    assert changed == [], f"files of the user's were changed: {changed}"
    assert not [p for p in user.rglob(".*") if p.name != ".hidden"], "a temporary file or folder was left behind"
