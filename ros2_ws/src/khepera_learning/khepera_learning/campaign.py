"""Campaigns: many independent runs of one setting (e.g. 11 CMA-ES runs per topology, §3.4;
16 runs per cell of Table 5.5), with a progress line, checkpoints and resume.

Folder layout (out_dir):
  campaign.json            {"format": "khepera_learning.campaign", "format_version": 1,
                            "name", "setting", "seed", "n_runs", "run_fn"}
  runs/run_XXX.npz         the run's numpy arrays (allow_pickle=False; may be absent)
  runs/run_XXX.json        {"run_index", "seed", "setting_sha256", "elapsed_s",
                            "result": the run's dict with every array replaced by
                            {"__array__": NAME}, NAME the key in run_XXX.npz}
Each finished run is written at once (the .npz, then the .json, each to a temporary file
renamed into place), so a campaign killed at any moment leaves only whole runs; run() again
with the same arguments computes only the missing runs and returns the same numbers as an
uninterrupted campaign. Run i always gets seed seeds[i] from
np.random.SeedSequence(seed).spawn(n_runs) (as 32-bit ints), whatever the backend, the worker
count or the order in which runs finish. A folder holding another name, seed or setting ->
CampaignError naming the folder and the keys that differ (n_runs may grow: the first runs'
seeds do not depend on it).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .backends import get_backend
from .model_io import ModelFileError, read_npz, json_default as _json_default

FORMAT = "khepera_learning.campaign"
FORMAT_VERSION = 1
ARRAY_TAG = "__array__"


class CampaignError(RuntimeError):
    """A campaign folder that does not fit this campaign, a bad run file, or a failed run."""


def run_seeds(seed: int, n_runs: int) -> list:
    """Per-run seeds: np.random.SeedSequence(seed).spawn(n_runs), each as a 32-bit int."""
    return [int(s.generate_state(1, np.uint32)[0]) for s in np.random.SeedSequence(seed).spawn(n_runs)]


def _canonical(v):
    """JSON-normal form of a setting (tuples -> lists, numpy scalars -> Python)."""
    return json.loads(json.dumps(v, default=_json_default, sort_keys=True))


def _sha(setting) -> str:
    return hashlib.sha256(json.dumps(setting, sort_keys=True).encode()).hexdigest()


def split_result(result: dict, where: str = "result"):
    """(doc, arrays): the result with every numpy array (at any depth of dicts and lists)
    replaced by {"__array__": NAME}, and NAME -> array."""
    arrays = {}

    def walk(v, path):
        if isinstance(v, np.ndarray):
            if v.dtype.hasobject or v.dtype.kind not in "biufc":
                raise CampaignError(
                    f"{where}: array {'/'.join(path)!r} has dtype {v.dtype}; "
                    f"results hold numbers (no object arrays: they would need pickling)"
                )
            name = "/".join(path)
            if name in arrays:
                raise CampaignError(f"{where}: two arrays would both be stored as {name!r} (a key holding '/')")
            arrays[name] = v
            return {ARRAY_TAG: name}
        if isinstance(v, dict):
            out = {}
            for k, x in v.items():
                if not isinstance(k, str):
                    raise CampaignError(f"{where}: key {k!r} at {'/'.join(path) or 'top level'} is not a string")
                out[k] = walk(x, path + [k])
            return out
        if isinstance(v, (list, tuple)):
            return [walk(x, path + [str(i)]) for i, x in enumerate(v)]
        if isinstance(v, (np.generic,)):
            return walk(np.asarray(v), path) if v.dtype.kind == "c" else _json_default(v)
        if v is None or isinstance(v, (bool, int, float, str)):
            return v
        raise CampaignError(
            f"{where}: value at {'/'.join(path)!r} is a {type(v).__name__}; results hold "
            f"JSON values and numpy arrays only"
        )

    if not isinstance(result, dict):
        raise CampaignError(f"{where}: run_fn must return a dict, got {type(result).__name__}")
    return walk(result, []), arrays


def join_result(doc, arrays: dict, where: str = "result"):
    """Inverse of split_result."""

    def walk(v):
        if isinstance(v, dict):
            if set(v) == {ARRAY_TAG}:
                if v[ARRAY_TAG] not in arrays:
                    raise CampaignError(f"{where}: missing array {v[ARRAY_TAG]!r}")
                return arrays[v[ARRAY_TAG]]
            return {k: walk(x) for k, x in v.items()}
        if isinstance(v, list):
            return [walk(x) for x in v]
        return v

    return walk(doc)


def _atomic_write(path: Path, write):
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _call(run_fn, setting, index, seed):
    """The task a backend runs: one run, timed."""
    t0 = time.perf_counter()
    result = run_fn(setting, index, seed)
    return result, time.perf_counter() - t0


def _fmt_time(s) -> str:
    if s is None or not math.isfinite(s):
        return "?"
    s = int(round(s))
    h, m, sec = s // 3600, s % 3600 // 60, s % 60
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{sec}s")


class Campaign:
    """n_runs independent runs run_fn(setting, run_index, seed) -> dict, results in out_dir.

    run_fn: a module-level function (workers import it by name) returning a dict of JSON
    values and numpy arrays (nested dicts/lists allowed); the key "best_fitness" (minimised),
    when present, feeds the progress line. backend: a backend object or spec for
    backends.get_backend (default "local": every core); progress: a line on stderr per
    finished run (runs done/total, best so far, elapsed, time left)."""

    def __init__(
        self,
        out_dir,
        name: str,
        setting: dict,
        n_runs: int,
        run_fn: Callable,
        seed: int,
        backend=None,
        progress: bool = True,
    ):
        if not (isinstance(n_runs, (int, np.integer)) and n_runs >= 1):
            raise ValueError(f"n_runs must be an integer >= 1, got {n_runs!r}")
        if not callable(run_fn):
            raise ValueError("run_fn must be a function run_fn(setting, run_index, seed) -> dict")
        if not isinstance(setting, dict):
            raise ValueError(f"setting must be a dict, got {type(setting).__name__}")
        try:
            self.setting = _canonical(setting)
        except TypeError as e:
            raise ValueError(f"setting must be JSON-able: {e}") from None
        self.out_dir = Path(out_dir)
        self.name = str(name)
        self.n_runs = int(n_runs)
        self.run_fn = run_fn
        self.seed = int(seed)
        self.seeds = run_seeds(self.seed, self.n_runs)
        self.backend = backend
        self.progress = progress
        self._sha = _sha(self.setting)

    # ---- folder -------------------------------------------------------------------------
    @property
    def runs_dir(self) -> Path:
        return self.out_dir / "runs"

    def run_paths(self, index: int):
        return self.runs_dir / f"run_{index:03d}.json", self.runs_dir / f"run_{index:03d}.npz"

    def _header(self) -> dict:
        fn = f"{getattr(self.run_fn, '__module__', '?')}:{getattr(self.run_fn, '__qualname__', '?')}"
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "name": self.name,
            "setting": self.setting,
            "seed": self.seed,
            "n_runs": self.n_runs,
            "run_fn": fn,
        }

    def _check_folder(self):
        path = self.out_dir / "campaign.json"
        if not path.exists():
            if self.runs_dir.exists() and any(self.runs_dir.glob("run_*.json")):
                raise CampaignError(f"{self.out_dir}: holds run files but no campaign.json; not resuming into it")
            return
        try:
            old = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CampaignError(f"{path}: not a campaign header ({e})") from None
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise CampaignError(f"{path}: not a {FORMAT} header")
        diff = [k for k in ("name", "seed") if old.get(k) != getattr(self, k)]
        old_s = old.get("setting") if isinstance(old.get("setting"), dict) else {}
        diff += [
            f"setting.{k}"
            for k in sorted(set(old_s) | set(self.setting))
            if old_s.get(k, _MISSING) != self.setting.get(k, _MISSING)
        ]
        if diff:
            details = "; ".join(f"{k}: folder {_get(old, k)!r}, now {_get(self._header(), k)!r}" for k in diff)
            raise CampaignError(
                f"{self.out_dir}: holds a campaign of another setting (differing keys: "
                f"{', '.join(diff)}; {details}); use another folder"
            )

    def load_run(self, index: int):
        """The finished run's result (None if not finished); CampaignError on a bad run file."""
        jpath, npath = self.run_paths(index)
        if not jpath.exists():
            return None
        try:
            doc = json.loads(jpath.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CampaignError(f"{jpath}: unreadable run file ({e}); delete it to recompute the run") from None
        if (
            doc.get("run_index") != index
            or doc.get("seed") != self.seeds[index]
            or doc.get("setting_sha256") != self._sha
        ):
            raise CampaignError(
                f"{jpath}: belongs to another campaign (run {doc.get('run_index')}, "
                f"seed {doc.get('seed')}; expected run {index}, seed {self.seeds[index]})"
            )
        arrays = {}
        if npath.exists():
            try:
                arrays = read_npz(npath, what="run file")
            except ModelFileError as e:
                raise CampaignError(f"{e}; delete {jpath.name} to recompute the run") from None
        return join_result(doc["result"], arrays, where=str(npath))

    def results(self) -> list:
        """Every run's result, None for the runs not finished yet."""
        return [self.load_run(i) for i in range(self.n_runs)]

    def _write_run(self, index, result, elapsed):
        jpath, npath = self.run_paths(index)
        doc, arrays = split_result(result, where=f"run {index} of {self.out_dir}")
        if arrays:
            _atomic_write(npath, lambda f: np.savez(f, **arrays))
        elif npath.exists():
            npath.unlink()
        env = {
            "run_index": index,
            "seed": self.seeds[index],
            "setting_sha256": self._sha,
            "elapsed_s": round(float(elapsed), 3),
            "result": doc,
        }
        text = json.dumps(env, indent=1, default=_json_default).encode()
        _atomic_write(jpath, lambda f: f.write(text))
        # What the caller gets is what a resumed campaign reads back: JSON-normal values.
        return join_result(json.loads(text)["result"], {k: np.array(v) for k, v in arrays.items()})

    # ---- running ----------------------------------------------------------------------------
    def run(self) -> list:
        """Compute the missing runs; returns every run's result, ordered by run index. Nothing
        is created before the folder is checked and the backend is up (a bad backend spec or a
        Ray head that cannot be reached leaves no folder behind)."""
        self._check_folder()
        results = self.results()  # reads only: a new folder does not exist yet
        todo = [i for i, r in enumerate(results) if r is None]
        owns = not hasattr(self.backend, "map_unordered")
        backend = get_backend(self.backend if self.backend is not None else "local") if todo else None
        try:
            if backend is not None and hasattr(backend, "start"):
                backend.start()
            self._prepare_folder()
            self._run_todo(backend, results, todo)
        finally:
            if owns and backend is not None and hasattr(backend, "close"):
                backend.close()
        if self.progress and sys.stderr.isatty():
            sys.stderr.write("\n")  # end the line the updates rewrote in place
        return results

    def _prepare_folder(self):
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        for tmp in self.runs_dir.glob(".run_*.tmp*"):  # left by a killed campaign
            tmp.unlink()
        text = json.dumps(self._header(), indent=1).encode()
        _atomic_write(self.out_dir / "campaign.json", lambda f: f.write(text))

    def _run_todo(self, backend, results, todo):
        t0 = time.perf_counter()
        self._report(results, t0, 0, len(todo))
        if not todo:
            return
        args = [(self.run_fn, self.setting, i, self.seeds[i]) for i in todo]
        done_now = 0
        it = backend.map_unordered(_call, args)
        try:
            for k, (result, elapsed) in it:
                i = todo[k]
                results[i] = self._write_run(i, result, elapsed)
                done_now += 1
                self._report(results, t0, done_now, len(todo) - done_now)
        except CampaignError:
            raise
        except Exception as e:
            raise CampaignError(
                f"{self.out_dir}: a run failed ({type(e).__name__}: {e}); the "
                f"finished runs are kept, run again to resume"
            ) from e
        finally:
            close = getattr(it, "close", None)
            if close:
                close()

    def _report(self, results, t0, done_now, left):
        if not self.progress:
            return
        done = sum(r is not None for r in results)
        best, best_i = math.inf, None
        for i, r in enumerate(results):
            f = r.get("best_fitness") if isinstance(r, dict) else None
            if isinstance(f, (int, float)) and f < best:
                best, best_i = float(f), i
        elapsed = time.perf_counter() - t0
        eta = elapsed / done_now * left if done_now else (0.0 if not left else None)
        best_s = f"best {best:.4g} (run {best_i})" if best_i is not None else "best -"
        line = (
            f"[{self.name}] runs {done}/{self.n_runs} | {best_s} | elapsed {_fmt_time(elapsed)} | "
            f"left {_fmt_time(eta)}"
        )
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[K" + line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


_MISSING = object()


def _get(doc, key):
    if key.startswith("setting."):
        return doc.get("setting", {}).get(key[len("setting.") :], "<absent>")
    return doc.get(key, "<absent>")


# ---- several campaigns through one pool ---------------------------------------------------
def run_campaigns(campaigns, backend=None, cost=None, progress: bool = True, on_run=None, part=None) -> "Schedule":
    """Compute the missing runs of several campaigns through one backend, longest first.

    One campaign after the other leaves cores idle at each campaign's end (its last runs,
    runs of unequal length); one queue of every missing run, submitted in decreasing order of
    cost[c] (the expected time of a run of campaign c, any unit: longest processing time
    first), keeps every worker busy until the last few runs of the whole set. A run's result
    depends on its campaign's setting and its seed only, so the order changes nothing but
    the wall time. Every folder is checked before any run starts. on_run(c, i, result), if
    given, is called as soon as run i of campaigns[c] is written (e.g. to save what a run
    makes, so that a queue stopped part-way keeps it). part[c], if given, orders the queue
    in parts (lower first) and each part in rounds: every campaign's run i before any
    campaign's run i + 1 of the same part, costliest first within a round, so that a queue
    stopped part-way has about as many runs of each campaign of its part (a table with a
    few runs in every cell, not all the runs of some). Returns the Schedule: every
    campaign's results (run order) and what each run cost."""
    campaigns = list(campaigns)
    cost = [1.0] * len(campaigns) if cost is None else [float(c) for c in cost]
    if len(cost) != len(campaigns):
        raise ValueError(f"cost has {len(cost)} entries for {len(campaigns)} campaigns")
    for camp in campaigns:
        camp._check_folder()
    results = [camp.results() for camp in campaigns]
    if part is not None and len(part) != len(campaigns):
        raise ValueError(f"part has {len(part)} entries for {len(campaigns)} campaigns")
    missing = [(c, i) for c, res in enumerate(results) for i, r in enumerate(res) if r is None]
    if part is None:
        todo = sorted(missing, key=lambda ci: (-cost[ci[0]], ci[0], ci[1]))
    else:
        todo = sorted(missing, key=lambda ci: (part[ci[0]], ci[1], -cost[ci[0]], ci[0]))
    sched = Schedule(results, workers=1)
    if not todo:
        return sched
    owns = not hasattr(backend, "map_unordered")
    pool = get_backend(backend if backend is not None else "local")
    sched.workers = int(getattr(pool, "workers", 1) or 1)
    try:
        if hasattr(pool, "start"):
            pool.start()
        for camp in {id(c): c for c in campaigns}.values():
            camp._prepare_folder()
        args = [(campaigns[c].run_fn, campaigns[c].setting, i, campaigns[c].seeds[i]) for c, i in todo]
        t0 = time.perf_counter()
        it = pool.map_unordered(_call, args)
        try:
            for k, (result, elapsed) in it:
                c, i = todo[k]
                results[c][i] = campaigns[c]._write_run(i, result, elapsed)
                sched.record(campaigns[c].name, i, elapsed, time.perf_counter() - t0)
                if on_run is not None:
                    on_run(c, i, results[c][i])
                if progress:
                    sched.report(len(todo))
        except CampaignError:
            raise
        except Exception as e:
            raise CampaignError(
                f"a run failed ({type(e).__name__}: {e}); the finished runs are kept, run again to resume"
            ) from e
        finally:
            close = getattr(it, "close", None)
            if close:
                close()
    finally:
        if owns and hasattr(pool, "close"):
            pool.close()
    return sched


class Schedule:
    """What run_campaigns did: results[c] (campaign c's runs, in run order), and per run
    computed now (campaign name, run index, its own time s, when it finished s after the
    start). Core use = the runs' time summed / (wall time x workers): 1 when no worker ever
    waited."""

    def __init__(self, results, workers: int):
        self.results, self.workers = results, workers
        self.runs: list = []

    def record(self, name, index, elapsed, finished_at):
        self.runs.append(
            {
                "campaign": name,
                "run": int(index),
                "elapsed_s": round(float(elapsed), 3),
                "finished_at_s": round(float(finished_at), 3),
            }
        )

    @property
    def wall_s(self) -> float:
        return max((r["finished_at_s"] for r in self.runs), default=0.0)

    @property
    def utilisation(self) -> float:
        """Busy share of the workers from the start to the last run's end (nan: no run)."""
        busy = sum(r["elapsed_s"] for r in self.runs)
        return busy / (self.wall_s * self.workers) if self.runs and self.wall_s > 0 else math.nan

    def report(self, total: int):
        done, wall = len(self.runs), self.wall_s
        eta = wall / done * (total - done) if done else None
        line = (
            f"[{done}/{total} runs] last: {self.runs[-1]['campaign']} run {self.runs[-1]['run']} "
            f"({_fmt_time(self.runs[-1]['elapsed_s'])}) | elapsed {_fmt_time(wall)} | left {_fmt_time(eta)} | "
            f"core use {self.utilisation:.0%}"
        )
        sys.stderr.write(("\r\x1b[K" + line) if sys.stderr.isatty() else line + "\n")
        sys.stderr.flush()

    def to_dict(self) -> dict:
        return {
            "workers": self.workers,
            "wall_s": round(self.wall_s, 3),
            "utilisation": self.utilisation,
            "runs": self.runs,
        }
