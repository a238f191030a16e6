"""The campaign runner: khepera_learning.campaign.Campaign where it exists, else this
stand-in with the same interface: per-run seeds from
SeedSequence(seed).spawn(n_runs), each finished run written at once to
out_dir/runs/run_XXX.npz + .json, a killed campaign resumes from its finished runs, a
folder holding another setting -> CampaignError naming the folder and the keys, and a
progress line on stderr (runs done/total, best so far, elapsed, time left)."""
from __future__ import annotations

import json
import pathlib
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

try:                                                   # the shared runner, once it exists
    from khepera_learning.campaign import Campaign, CampaignError  # noqa: F401
except ImportError:
    Campaign = None

    class CampaignError(ValueError):
        pass


def _split(result: dict):
    arrays = {k: np.asarray(v) for k, v in result.items() if isinstance(v, np.ndarray)}
    scalars = {k: v for k, v in result.items() if not isinstance(v, np.ndarray)}
    return arrays, scalars


def _diff(a: dict, b: dict, prefix="") -> list:
    keys = []
    for k in sorted(set(a) | set(b)):
        if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
            keys += _diff(a[k], b[k], prefix + k + ".")
        elif a.get(k) != b.get(k):
            keys.append(prefix + k)
    return keys


class LocalCampaign:
    def __init__(self, out_dir, name, setting: dict, n_runs: int, run_fn, seed: int, backend=None, progress=True):
        self.out = pathlib.Path(out_dir)
        self.name, self.setting, self.n_runs, self.run_fn = name, json.loads(json.dumps(setting)), int(n_runs), run_fn
        self.seed, self.progress = int(seed), progress
        self.workers = 1
        if isinstance(backend, str) and backend.startswith("local:"):
            self.workers = max(1, int(backend.split(":")[1]))
        self.seeds = [int(s.generate_state(1, dtype=np.uint32)[0]) for s in np.random.SeedSequence(self.seed).spawn(self.n_runs)]

    def _check_folder(self):
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "runs").mkdir(exist_ok=True)
        f = self.out / "campaign.json"
        mine = {"name": self.name, "setting": self.setting, "seed": self.seed}
        if f.exists():
            old = json.loads(f.read_text())
            diff = _diff({"name": old.get("name"), "setting": old.get("setting"), "seed": old.get("seed")}, mine)
            if diff:
                raise CampaignError(f"{self.out}: holds another campaign (differs in {', '.join(diff)})")
        f.write_text(json.dumps({**mine, "n_runs": self.n_runs}, indent=1))

    def _path(self, i):
        return self.out / "runs" / f"run_{i:03d}"

    def _load(self, i):
        p = self._path(i)
        if not (p.with_suffix(".json").exists() and p.with_suffix(".npz").exists()):
            return None
        res = json.loads(p.with_suffix(".json").read_text())
        with np.load(p.with_suffix(".npz"), allow_pickle=False) as z:
            res.update({k: z[k] for k in z.files})
        return res

    def _save(self, i, result):
        arrays, scalars = _split(result)
        p = self._path(i)
        np.savez(p.with_suffix(".tmp.npz"), **arrays)
        p.with_suffix(".tmp.npz").replace(p.with_suffix(".npz"))
        p.with_suffix(".json.tmp").write_text(json.dumps(scalars, default=float))
        p.with_suffix(".json.tmp").replace(p.with_suffix(".json"))

    def results(self) -> list:
        """Every run's result, None for the runs not finished yet."""
        return [self._load(i) for i in range(self.n_runs)]

    def run(self) -> list:
        self._check_folder()
        results = [self._load(i) for i in range(self.n_runs)]
        todo = [i for i, r in enumerate(results) if r is None]
        t0 = time.time()
        done0 = self.n_runs - len(todo)

        def report():
            if not self.progress:
                return
            done = sum(r is not None for r in results)
            best = min((r["best_fitness"] for r in results if r is not None and "best_fitness" in r), default=None)
            el = time.time() - t0
            new = done - done0
            left = el / new * (self.n_runs - done) if new else float("nan")
            print(f"[{self.name}] runs {done}/{self.n_runs}; best {best if best is None else f'{best:.4g}'}; "
                  f"elapsed {el:.0f} s; left ~{left:.0f} s", file=sys.stderr, flush=True)

        report()
        if self.workers == 1:
            for i in todo:
                results[i] = self.run_fn(self.setting, i, self.seeds[i])
                self._save(i, results[i])
                results[i] = self._load(i)
                report()
        else:
            with ProcessPoolExecutor(self.workers) as ex:
                futs = {ex.submit(self.run_fn, self.setting, i, self.seeds[i]): i for i in todo}
                for f in as_completed(futs):
                    i = futs[f]
                    self._save(i, f.result())
                    results[i] = self._load(i)
                    report()
        return results


def make_campaign(out_dir, name, setting, n_runs, run_fn, seed, backend=None, progress=True):
    cls = Campaign if Campaign is not None else LocalCampaign
    return cls(out_dir, name, setting, n_runs, run_fn, seed, backend=backend, progress=progress)
