"""ch5_chapter: every cell of chapter 5 once, in one queue, with the numbers the separate
commands give (ch5_chapter.py)."""

import json
import subprocess

import numpy as np
import pytest

from khepera_experiments.ch5_chapter import chapter_cells, expected_cost, main as chapter_main
from khepera_experiments.ch5_cli import main_table55

RUNS, BUDGET = 1, 320  # one generation of 19 genomes x 16 epochs: a smoke-sized chapter


def run_chapter(out, *extra):
    """ch5_chapter on the smoke-sized gated chapter with the leaky cell, in this process."""
    args = ["--out", str(out), "--runs", str(RUNS), "--budget", str(BUDGET), "--comb", "gated", "--leak", "0.2"]
    return chapter_main([*args, *extra])


@pytest.fixture(scope="module")
def chapter(tmp_path_factory):
    out = tmp_path_factory.mktemp("chapter") / "ch5"
    assert run_chapter(out, "--backend", "local:2") == 0
    return out


def test_the_chapter_computes_each_distinct_cell_once_and_writes_three_tables(chapter):
    cells = sorted(p.name for p in (chapter / "cells").iterdir())
    assert cells == sorted(
        [
            "esn-fd",
            "esn-fi",
            "neat-fd",
            "neat-fi",
            "ff-fd",
            "ff-fi",
            "esn-fd-n50",
            "esn-fd-n200",
            "esn-fd-k2",
            "esn-fd-k8",
            "esn-fd-k32",
            "esn-fd-leak0.2",
        ]
    )
    for cell in cells:
        assert (chapter / "cells" / cell / "controllers" / "run_000.npz").exists()
    t55 = (chapter / "table55" / "table.md").read_text()
    assert "| F_d | FF | 1 |" in t55 and "| F_i | NEAT | 1 |" in t55 and "Comb setting `gated`" in t55
    assert "| F_d | ESN-LEAK0.2 | 1 |" in t55
    leaky = json.loads((chapter / "cells" / "esn-fd-leak0.2" / "campaign.json").read_text())["setting"]["esn"]
    assert leaky["leak"] == 0.2
    assert "leak" not in json.loads((chapter / "cells" / "esn-fd" / "campaign.json").read_text())["setting"]["esn"]
    n = (chapter / "nstudy" / "table.md").read_text()
    k = (chapter / "kstudy" / "table.md").read_text()
    for v in (50, 100, 200):
        assert f"| N={v} | 1 |" in n
    for v in (2, 8, 16, 32):
        assert f"| K={v} | 1 |" in k
    assert "FF (no reservoir, K=16)" in n and "FF (no reservoir, K=16)" in k
    # Table 5.5's ESN/F_d row, N = 100 and K = 16 are one cell: the same best fitness in all three
    best = json.loads((chapter / "cells" / "esn-fd" / "runs" / "run_000.json").read_text())["result"]["best_fitness"]
    for text, label in ((n, "N=100"), (k, "K=16")):
        row = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
        assert row.split("|")[3].strip() == format(best, ".3g")
    sched = json.loads((chapter / "schedule.json").read_text())
    assert sched["workers"] == 2 and len(sched["runs"]) == len(cells) * RUNS and 0 < sched["utilisation"] <= 1


def test_a_cell_has_the_numbers_of_the_separate_command_in_one_process(chapter, tmp_path):
    """Run in one process (local:1, numba on both cores) by ch5_table55, the ESN/F_d cell's
    run is the chapter's (two workers, one thread each) to the last digit."""
    out = tmp_path / "t55"
    assert (
        main_table55(
            [
                "--out",
                str(out),
                "--runs",
                str(RUNS),
                "--budget",
                str(BUDGET),
                "--comb",
                "gated",
                "--cells",
                "esn-fd",
                "--backend",
                "local:1",
            ]
        )
        == 0
    )
    a = np.load(chapter / "cells" / "esn-fd" / "runs" / "run_000.npz")
    b = np.load(out / "esn-fd" / "runs" / "run_000.npz")
    assert sorted(a.files) == sorted(b.files) and "champion_x" in a.files
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_report_only_rewrites_the_tables_and_resume_computes_nothing(chapter):
    before = (chapter / "cells" / "esn-fd" / "runs" / "run_000.json").stat().st_mtime_ns
    champion = chapter / "cells" / "neat-fi" / "controllers" / "run_000.npz"
    champion.unlink()  # as a queue stopped between a run's file and its champion leaves it
    assert run_chapter(chapter, "--report-only") == 0
    # the tables name the command that computes their runs, not the rewrite
    assert "--report-only" not in (chapter / "table55" / "table.md").read_text()
    assert run_chapter(chapter, "--backend", "local:1") == 0
    assert (chapter / "cells" / "esn-fd" / "runs" / "run_000.json").stat().st_mtime_ns == before
    assert champion.exists()
    assert json.loads((chapter / "schedule.json").read_text())["runs"] == []
    # both invocations that ran the queue are on record, and the tables sum them
    n_runs = len(list((chapter / "cells").iterdir())) * RUNS
    inv = json.loads((chapter / "invocations.json").read_text())
    assert [(i["runs_done"], i["completed"]) for i in inv] == [(n_runs, True), (0, True)]
    assert "over the 2 invocation(s) that ran the queue" in (chapter / "table55" / "table.md").read_text()


def test_a_stopped_invocation_is_on_record_too(tmp_path, monkeypatch):
    """A queue stopped by a signal (here: KeyboardInterrupt from the runner) still records
    its wall time, as not completed, so a chapter resumed over days reports its whole time."""
    import khepera_learning.campaign as campaign

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign, "run_campaigns", stopped)
    out = tmp_path / "ch5"
    with pytest.raises(KeyboardInterrupt):
        chapter_main(["--out", str(out), "--runs", "1", "--budget", str(BUDGET), "--comb", "gated"])
    inv = json.loads((out / "invocations.json").read_text())
    assert len(inv) == 1 and inv[0]["completed"] is False and inv[0]["runs_done"] == 0 and inv[0]["wall_s"] >= 0


def test_another_comb_in_the_same_folder_is_refused(chapter):
    p = subprocess.run(
        [
            "ros2",
            "run",
            "khepera_experiments",
            "ch5_chapter",
            "--out",
            str(chapter),
            "--runs",
            "1",
            "--budget",
            str(BUDGET),
            "--comb",
            "thesis",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode != 0 and "another setting" in p.stderr and "Traceback" not in p.stderr


def test_bad_arguments_are_usage_errors(tmp_path):
    p = subprocess.run(
        ["ros2", "run", "khepera_experiments", "ch5_chapter", "--out", str(tmp_path / "x"), "--runs", "0"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and "--runs and --budget must be >= 1" in p.stderr
    assert not (tmp_path / "x").exists()


def test_the_queue_order_puts_the_big_reservoirs_first():
    class A:
        budget, popsize, sigma0, neat_pop, in_scale = 1000, 0, 0.5, 500, None
        from khepera_common.tolman import GATED_COMB as comb_setting

    cells = chapter_cells(A)
    costs = {name: expected_cost(s) for name, s in cells.items()}
    assert costs["esn-fd-n200"] > costs["esn-fd"] > costs["esn-fd-n50"] > costs["ff-fd"]


def test_the_first_branch_breakdown_covers_every_table55_cell(chapter):
    text = (chapter / "table55" / "first_branch.md").read_text()
    for row in ("| ESN / F_d |", "| NEAT / F_i |", "| FF / F_d |", "| ESN-LEAK0.2 / F_d |"):
        assert row in text
    doc = json.loads((chapter / "table55" / "first_branch.json").read_text())
    for cell in ("esn-fd", "neat-fd", "ff-fi"):
        assert sum(doc[cell][0]["first_branch"].values()) == 100
    assert doc["best_esn_1000"]["mazes"] == 1000 and sum(doc["best_esn_1000"]["first_branch"].values()) == 1000
    assert doc["best_esn-leak0.2_1000"]["mazes"] == 1000 and "(ours)" in text
    # the memory-less control and NEAT on the same 1000 combs, beside the ESN
    assert doc["best_ff_1000"]["mazes"] == doc["best_neat_1000"]["mazes"] == 1000
    assert "The best feed-forward champion (the memory-less control, ours)" in text and "The best NEAT champion" in text
    assert "on 1000 fresh combs" in text and str(chapter) not in text  # no absolute paths
    import matplotlib.image

    img = matplotlib.image.imread(chapter / "table55" / "first_branch.png")
    # one bar per cell and per best champion; the target branch's red is drawn
    assert img.shape[0] > 400 and img.shape[1] > 600
    red = (img[..., 0] > 0.8) & (img[..., 1] < 0.25) & (img[..., 2] < 0.25)
    assert red.sum() > 100


def test_the_tables_print_the_command_as_a_ros2_run_line(chapter):
    for part in ("table55", "nstudy", "kstudy"):
        text = (chapter / part / "table.md").read_text()
        assert "Command: `ros2 run khepera_experiments ch5_chapter --out " in text and "/install/" not in text


def test_the_leaky_champion_file_keeps_its_leak(chapter):
    from khepera_experiments.tolman_models import load_controller

    leaky = load_controller(chapter / "cells" / "esn-fd-leak0.2" / "controllers" / "run_000.npz")
    plain = load_controller(chapter / "cells" / "esn-fd" / "controllers" / "run_000.npz")
    assert leaky.family.leak == 0.2 and plain.family.leak == 1.0 and "leak" not in plain.meta
