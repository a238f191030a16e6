"""Table 5.5's report (khepera_experiments.ch5_cli.write_table55) from made-up
run results: the medians, bests and the time line are the runs' own, and a partial
campaign says so."""

import pathlib
from types import SimpleNamespace

import numpy as np

from khepera_experiments.ch5_cli import summarise, write_table55


def run(success, fitness, wall, steps):
    return {
        "best_fitness": fitness,
        "test_successes": success,
        "test_steps": np.array(steps),
        "wall_s": wall,
        "champion_fitness": fitness,
        "test_fitness": 2 * fitness,
        "champion_validation_successes": success,
    }


def test_table55_rows_and_time_line(tmp_path: pathlib.Path):
    esn = [run(40, 0.2, 100.0, [90, -1, 120]), run(96, 0.05, 120.0, [80, 100, -1]), run(10, 0.4, 110.0, [-1])]
    neat = [run(5, 0.5, 60.0, [150]), run(7, 0.45, 70.0, [-1, 140])]
    cells = {("fd", "esn"): esn, ("fd", "neat"): neat}
    s = summarise(esn)
    assert (s["best_success"], s["median_success"], s["best_fitness"], s["median_fitness"]) == (96, 40.0, 0.05, 0.2)
    assert (s["steps_best"], s["steps_mean"]) == (80, 90.0)  # the best run's (run 1) successes only
    write_table55(tmp_path, cells, SimpleNamespace(runs=16, budget=200_000), elapsed=12.0)
    text = (tmp_path / "table.md").read_text()
    assert "| F_d | ESN | 3 | 0.05 | 0.2 | 96 | 40.0 | 48.7 ± 35.6 |" in text
    assert "| F_d | NEAT | 2 | 0.45 | 0.475 | 7 | 6.0 |" in text
    assert "ESN/F_d 110, NEAT/F_d 65; all runs together 7.7 worker-minutes" in text
    assert "**Partial:** runs per cell ESN/F_d: 3, NEAT/F_d: 2 instead of 16." in text
