"""The shipped results name no machine: no absolute path of the machine that made them in
any text file under results/ (tables, JSON, YAML, READMEs) nor in the text fields of the
model and run files (.npz); commands are written as `ros2 run ...` lines and paths
relative to the repository."""

import pathlib
import re

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
TEXT = {".md", ".json", ".yaml", ".yml", ".csv", ".txt", ".cfg"}
# An absolute path into a home, a checkout or a scratch folder of some machine.
ABSOLUTE = re.compile(r"(?<![\w.~])/(?:home|root|tmp|work|Users|mnt|scratch|var/folders)/[\w.\-]")


def absolute_paths(text: str) -> list:
    return [m.group(0) for m in ABSOLUTE.finditer(text)]


def _files(suffixes):
    return sorted(p for p in RESULTS.rglob("*") if p.is_file() and p.suffix in suffixes)


def test_text_results_hold_no_absolute_path():
    found = {
        str(p.relative_to(ROOT)): hits for p in _files(TEXT) if (hits := absolute_paths(p.read_text(errors="replace")))
    }
    assert not found, found


def test_model_and_run_files_hold_no_absolute_path():
    found = {}
    for p in _files({".npz"}):
        with np.load(p, allow_pickle=False) as z:
            for key in z.files:
                a = z[key]
                if a.dtype.kind in "US" and (hits := absolute_paths(" ".join(map(str, a.ravel())))):
                    found[f"{p.relative_to(ROOT)}:{key}"] = hits
    assert not found, found


@pytest.mark.parametrize(
    "text, hit",
    [
        ("Command: `/work/main/.venv/bin/python /work/main/ros2_ws/install/x`", True),
        ('"train_bags": ["/home/lab/demos/set1"]', True),
        ("written to /tmp/pytest-of-root/x", True),
        ("ros2 run khepera_experiments ch5_chapter --out results/ch5/chapter_gated2", False),
        ("the ratio 1/tmp and a/work/b are not paths", False),
        ("units m/s, rad/s", False),
    ],
)
def test_the_check_sees_an_absolute_path(text, hit):
    assert bool(absolute_paths(text)) is hit
