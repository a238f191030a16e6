"""ch4_dagger's find-and-reach round: the learned image controller drives, the teacher's
overrides (and only they) go into the correction bag between episode marks, and the report
puts round 0 and round 1 side by side on the same experiment-1 starts."""
import json
import subprocess

from khepera_experiments.ch4_dagger import ball_correction_bag
from lbd_recorder.dataset import load_demonstrations
from lbd_recorder.scripted_teacher import TEACHER_SCALE_INDEX, key_wheels


def test_a_tiny_ball_round_reports_both_rounds_and_keeps_only_the_teachers_overrides(tmp_path):
    out = tmp_path / "dagger"
    args = ["--out", str(out), "--demos", "2", "--demo-steps", "20", "--runs", "1", "--steps", "20",
            "--eval-runs", "1", "--repetitions", "1", "--ball-demos", "1", "--ball-reps", "1", "--ball-runs", "1",
            "--ball-steps", "40", "--ball-trials", "1"]
    r = subprocess.run(["ros2", "run", "khepera_experiments", "ch4_dagger", *args], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((out / "report.json").read_text())
    assert set(doc["ball"]["experiment1"]) == {"round 0", "round 1"}
    assert all(len(c) == 1 and len(c[0]) == 1 for c in doc["ball"]["experiment1"].values())
    report = (out / "report.md").read_text()
    assert "| round 0 |" in report.split("Find and reach")[1] and "| round 1 |" in report.split("Find and reach")[1]

    # the same correction again, read back: every kept command is one of the teacher's keys
    bag = tmp_path / "again"
    n_over = ball_correction_bag(out / "ball_round0_0.npz", bag, 40, seed=2000)
    assert n_over == doc["ball"]["corrections"][0]["overridden_steps"] > 0
    teacher = {key_wheels(k, TEACHER_SCALE_INDEX) for k in ("up", "left", "right", "stop")}
    (demo,) = load_demonstrations([bag], "image")
    kept = [tuple(int(round(20 * v)) for v in y) for e in demo.episodes for y in e.Y]
    assert kept and len(kept) <= n_over and set(kept) <= teacher
