"""ch4_dagger's find-and-reach round: the learned image controller drives, the teacher's
overrides (and only they) go into the correction bag between episode marks, and the report
puts round 0 and round 1 side by side on the same experiment-1 starts."""

import json
import subprocess

import pytest

from khepera_experiments.ch4_dagger import ball_correction_bag
from lbd_training.dataset import load_demonstrations
from lbd_training.scripted_teacher import TEACHER_SCALE_INDEX, key_wheels


# the tiny chapter-4 part both tests run before their ball rounds: 2 demonstrations, one run of each
TINY_ROUND = [
    "--demos",
    "2",
    "--demo-steps",
    "20",
    "--runs",
    "1",
    "--steps",
    "20",
    "--eval-runs",
    "1",
    "--repetitions",
    "1",
]


def test_a_tiny_ball_round_reports_both_rounds_and_keeps_only_the_teachers_overrides(tmp_path):
    out = tmp_path / "dagger"
    args = [
        "--out",
        str(out),
        *TINY_ROUND,
        "--ball-demos",
        "1",
        "--ball-reps",
        "1",
        "--ball-runs",
        "1",
        "--ball-steps",
        "40",
        "--ball-trials",
        "1",
    ]
    r = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_dagger", *args], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((out / "report.json").read_text())
    assert set(doc["ball"]["experiment1"]) == {"round 0", "round 1"}
    assert all(len(c) == 1 and len(c[0]) == 1 for c in doc["ball"]["experiment1"].values())
    report = (out / "report.md").read_text()
    assert "| round 0 |" in report.split("Find and reach")[1] and "| round 1 |" in report.split("Find and reach")[1]

    # the same correction again, read back: every kept command is one of the teacher's keys
    bag = tmp_path / "again"
    n_over, ran, stopped = ball_correction_bag(out / "ball_round0_0.npz", bag, 40, seed=2000)
    first = doc["ball"]["corrections"][0]
    assert (n_over, ran, stopped) == (first["overridden_steps"], first["steps"], first["ended_at_stop"])
    assert n_over > 0 and ran <= 40
    teacher = {key_wheels(k, TEACHER_SCALE_INDEX) for k in ("up", "left", "right", "stop")}
    (demo,) = load_demonstrations([bag], "image")
    kept = [tuple(int(round(20 * v)) for v in y) for e in demo.episodes for y in e.Y]
    assert kept and len(kept) <= n_over and set(kept) <= teacher


def test_a_corrected_run_ends_at_the_teachers_first_stop_as_a_demonstration_does(tmp_path):
    """The teacher overrides every step the controller's key differs from its own, so it
    brings the robot to the ball; the run ends there (the steps after the stop are not the
    task), while end_at_stop=False runs on for every step asked."""
    from lbd_recorder.bag_reader import read_topic
    from lbd_training.scripted_teacher import ball_demonstration_bag
    from lbd_training.model_fitting import DEFAULTS, fit
    from lbd_training.dataset import sequences

    demo = ball_demonstration_bag(tmp_path / "demo", 60, seed=0, end_at_stop=True)
    model = fit(
        "esn",
        *sequences(load_demonstrations([demo], "image")),
        1,
        dict(DEFAULTS["image"]["esn"], washout=0, ridge=1e-2),
    ).save(tmp_path / "m.npz", "image", {})
    n_over, ran, stopped = ball_correction_bag(model, tmp_path / "ends", 400, seed=2001)
    assert stopped and 0 < n_over <= ran < 400
    on, ran_on, stopped_on = ball_correction_bag(model, tmp_path / "runs_on", 400, seed=2001, end_at_stop=False)
    assert (ran_on, stopped_on) == (400, False) and on >= n_over

    def frames(bag):
        return len(read_topic(bag, "/khepera/camera/image_raw"))

    assert frames(tmp_path / "ends") == ran and frames(tmp_path / "runs_on") == 400


def test_dagger_labels_every_step_while_the_controller_drives(tmp_path):
    """labels "all": one episode, a teacher key at every step run; the count returned is of
    the steps where the teacher's key differs from the controller's nearest key."""
    from lbd_recorder.bag_reader import read_topic
    from lbd_training.evaluate import BALL_XY, ball_starts
    from lbd_training.scripted_teacher import ball_demonstration_bag
    from lbd_training.model_fitting import DEFAULTS, fit
    from lbd_training.dataset import sequences

    demo = ball_demonstration_bag(tmp_path / "demo", 60, seed=0, end_at_stop=True)
    model = fit(
        "esn",
        *sequences(load_demonstrations([demo], "image")),
        1,
        dict(DEFAULTS["image"]["esn"], washout=0, ridge=1e-2),
    ).save(tmp_path / "m.npz", "image", {})
    (start,) = ball_starts(BALL_XY, 1, seed=2000)
    differs, ran, _ = ball_correction_bag(model, tmp_path / "all", 80, seed=1, labels="all", start=start)
    labels = read_topic(tmp_path / "all", "/khepera/teacher_cmd")
    assert 0 <= differs <= ran
    assert len(labels) == ran and len(read_topic(tmp_path / "all", "/khepera/camera/image_raw")) == ran
    teacher = {key_wheels(k, TEACHER_SCALE_INDEX) for k in ("up", "left", "right", "stop")}
    assert {(int(m.left), int(m.right)) for _, m in labels} <= teacher
    assert len(read_topic(tmp_path / "all", "/lbd/episode")) == 2  # one episode: its start and stop marks
    gated, ran_g, _ = ball_correction_bag(model, tmp_path / "gated", 80, seed=1, start=start)
    assert len(read_topic(tmp_path / "gated", "/khepera/teacher_cmd")) == gated <= ran_g
    with pytest.raises(ValueError, match="labels must be one of"):
        ball_correction_bag(model, tmp_path / "bad", 5, labels="some")


def test_dagger_runs_where_the_teacher_never_differs_still_add_their_labels(tmp_path):
    """--ball-labels all: a run whose every step the controller's nearest key is the
    teacher's still holds the teacher's exact key at every step (a rounded (5, 8) against
    (4, 8) is such a step); round 1 must keep those samples."""
    out = tmp_path / "dagger"
    args = [
        "--out",
        str(out),
        *TINY_ROUND,
        "--ball-demos",
        "3",
        "--ball-reps",
        "2",
        "--ball-runs",
        "2",
        "--ball-steps",
        "60",
        "--ball-trials",
        "1",
        "--ball-labels",
        "all",
        "--ball-starts",
        "experiment1",
    ]
    r = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch4_dagger", *args], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-2000:]
    log = json.loads((out / "report.json").read_text())["ball"]["corrections"]
    assert any(c["overridden_steps"] == 0 for c in log)  # the case this test is about
    for c in log:
        (demo,) = load_demonstrations([c["bag"]], "image")
        assert c["kept_samples"] == sum(len(e.Y) for e in demo.episodes) > 0
