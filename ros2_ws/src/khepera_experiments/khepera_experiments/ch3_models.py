"""The chapter-3 models shipped in ros2_ws/src/anticipation/models/: every topology's
champion of a `ch3_table31` campaign and the `ch3_anticipation` model, each with what
made it, and the check that a champion regenerates bit for bit.

A champion's file (khepera_learning.model_io, kind ffnn) records in its meta, besides the
controller's scales: `campaign` {command, seed (the topology's campaign seed), n_runs,
setting (the evolution setting, as the campaign stored it), setting_sha256}, `run`
{index (the best run), seed (that run's seed), best_fitness} and `commit` (the code, as
git names it when the file was written; "+dirty" when files differed from it).
`check_champion` reruns that one run (evolve_run(setting, index, seed): one run of the
campaign, its full budget) and compares the genome and the fitness with the file's,
byte for byte.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import numpy as np

from khepera_common.profiles import Profile
from khepera_learning.campaign import run_seeds
from khepera_learning.ffnn import FFNN
from khepera_learning.model_io import load_ffnn, save_ffnn

from .ch3_evolution import evolve_run

IN_SCALE, OUT_SCALE = 1.0 / 1023.0, 20.0  # raw IR / 1023 in, 20 tanh(.) out (ch3_evolution)


def controller_name(hidden: int) -> str:
    return f"controller_h{hidden}.npz"


def git_commit(where: Path) -> str:
    """The commit checked out at `where` (with "+dirty" when tracked files differ), or
    "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def champion(campaign_dir: Path, key: str = "best_fitness", genome_key: str = "best_genome") -> dict:
    """The best run (smallest `key`) of a campaign folder (ch3_table31's h<h>/, or
    ch3_anticipation's with key test_mse, genome_key genome): its campaign and run records
    and genome. ValueError naming the file when something is missing or inconsistent."""
    doc = _read_json(campaign_dir / "campaign.json")
    seeds = run_seeds(doc["seed"], doc["n_runs"])
    runs = []
    for i in range(doc["n_runs"]):
        path = campaign_dir / "runs" / f"run_{i:03d}.json"
        run = _read_json(path)
        if run["seed"] != seeds[i]:
            raise ValueError(f"{path}: seed {run['seed']}, but the campaign gives run {i} seed {seeds[i]}")
        runs.append(run)
    best = int(np.argmin([r["result"][key] for r in runs]))
    with np.load(campaign_dir / "runs" / f"run_{best:03d}.npz", allow_pickle=False) as z:
        genome = np.array(z[runs[best]["result"][genome_key]["__array__"]])
    setting = doc["setting"]
    return dict(
        campaign=dict(
            name=doc["name"],
            seed=doc["seed"],
            n_runs=doc["n_runs"],
            setting=setting,
            setting_sha256=runs[best]["setting_sha256"],
        ),
        run=dict(index=best, seed=runs[best]["seed"], **{key: runs[best]["result"][key]}),
        genome=genome,
    )


def save_champion(path: Path, best: dict, commit: str) -> Path:
    setting = best["campaign"]["setting"]
    prof = Profile(**setting["profile"])
    net = FFNN(n_inputs=8, hidden=int(setting["hidden"]), n_outputs=2)
    return save_ffnn(
        path,
        net,
        best["genome"],
        in_scale=IN_SCALE,
        in_offset=0.0,
        out_scale=OUT_SCALE,
        integer_outputs=prof.commands == "integer",
        profile=prof.name,
        control_period_s=prof.control_period_s,
        best_fitness=best["run"]["best_fitness"],
        source="ch3_table31",
        campaign=dict(best["campaign"], command=command_line(best)),
        run=best["run"],
        commit=commit,
    )


def shipped_champion(path: Path) -> dict:
    """What a champion file says made it; ValueError when it does not say (an older file)."""
    _net, genome, meta = load_ffnn(path)
    for key in ("campaign", "run", "commit"):
        if key not in meta:
            raise ValueError(f"{path}: no '{key}' in its meta (not written by ch3_models): can't be regenerated")
    return dict(genome=genome, meta=meta)


def check_champion(path: Path) -> tuple:
    """Rerun the run recorded in a champion file; (same, text): same is True when the
    genome and the fitness equal the file's bit for bit."""
    shipped = shipped_champion(path)
    camp, run = shipped["meta"]["campaign"], shipped["meta"]["run"]
    sha = hashlib.sha256(json.dumps(camp["setting"], sort_keys=True).encode()).hexdigest()
    if sha != camp["setting_sha256"]:
        return False, f"{path}: its setting does not hash to its setting_sha256"
    if run_seeds(camp["seed"], camp["n_runs"])[run["index"]] != run["seed"]:
        return False, f"{path}: run {run['index']}'s seed is not the campaign's"
    again = evolve_run(camp["setting"], run["index"], run["seed"])
    genome = np.asarray(again["best_genome"], dtype=float)
    same = genome.tobytes() == shipped["genome"].tobytes() and again["best_fitness"] == run["best_fitness"]
    text = (
        f"{path.name}: run {run['index']} (seed {run['seed']}) of `{camp['command']}` at {shipped['meta']['commit']}"
        f" -> fitness {again['best_fitness']} (file {run['best_fitness']}), genome "
        f"{'identical' if genome.tobytes() == shipped['genome'].tobytes() else 'DIFFERENT'}"
    )
    return same, text


def _read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: missing (written by ch3_table31's campaign)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None


def save_anticipation_record(src: Path, dest: Path, best: dict, commit: str) -> Path:
    """The anticipation model file `src` (ch3_anticipation's best) written to `dest` with
    its campaign, run and commit in the meta; ValueError if it is not that run's net."""
    from khepera_learning.model_io import load_model, save_model

    kind, arrays, meta = load_model(src)
    if arrays["genome"].tobytes() != best["genome"].tobytes():
        raise ValueError(f"{src}: not the net of run {best['run']['index']} of {best['campaign']['name']}")
    return save_model(
        dest,
        kind,
        arrays,
        dict(meta, campaign=dict(best["campaign"], command=command_line(best)), run=best["run"], commit=commit),
    )


def command_line(best: dict) -> str:
    """The command that computes a champion's campaign (its topology alone: the same
    seed and runs as in the command that ran all of them), from the campaign's record."""
    camp = best["campaign"]
    st, h = camp["setting"], int(camp["setting"]["hidden"])
    flags = {"profile": st["profile"]["name"], "hidden": h}
    if st["experiment"] == "ch3_evolution":
        name = "ch3_table31"
        flags.update(
            runs=camp["n_runs"],
            evals=st["evals"],
            popsize=st["popsize"],
            steps=st["steps"],
            sigma0=st["sigma0"],
            x0=st["x0"],
        )
    else:
        name = "ch3_anticipation"
        flags.update(reps=camp["n_runs"], iterations=st["iterations"], samples=st["samples"], train=st["train"])
    flags["seed"] = camp["seed"] - h  # the commands give topology h the seed --seed + h
    return " ".join(["ros2 run khepera_experiments", name] + [f"--{k} {v}" for k, v in flags.items()])
