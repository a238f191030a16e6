"""CMA-ES (thesis §3.3.4: Hansen's implementation, lambda = 50, 20 000 evaluations, no
restarts, "all other parameters set to default") and sep-CMA-ES (§5.3.2: Ros & Hansen's
diagonal variant), both through pycma's ask/tell interface.

pycma's defaults are kept (mu = lambda/2, log weights, learning rates; with diagonal=True
pycma's CMA_diagonal=True uses the sep-CMA-ES learning rates c1_sep/cmu_sep). Choices where
the thesis is silent (README.md): all randomness from np.random.default_rng(seed) handed to
pycma as its `randn` (pycma's global np.random seeding is not used, so two optimisers, or
anything else drawing from np.random, cannot disturb each other); a run ends only when its
evaluation budget is spent (pycma's tolerance criteria are ignored unless early_stop=True:
the thesis runs the whole budget); no restarts; the last generation is a full one, so a
budget that lambda does not divide is exceeded by less than lambda.

ties="stable" (what the chapter 3 evolution uses): pycma ranks a generation with numpy's
default argsort, whose order among equal values depends on the sort code numpy picks for
the CPU (its AVX2 and AVX-512 sorts and the plain one order ties differently), and equal
fitness values are common where fitness is a count (Table 3.1's grid: multiples of 1/400).
Then the same seed gives another recombination on another machine, and the runs part.
With "stable", pycma is told each candidate's rank from a stable sort (ties in the order
asked) instead of its value: CMA-ES uses only the ranks, so nothing else changes, and the
ranking no longer depends on the machine. The best candidate is then tracked here.
"""

from __future__ import annotations

import math

import cma
import numpy as np

from .blas import blas_limit

TIES = ("numpy", "stable")
STAT_KEYS = ("generation", "evaluations", "best", "q1", "median", "q3", "worst", "mean", "sd", "best_so_far", "sigma")


class ES:
    """One CMA-ES / sep-CMA-ES run; minimises. ask() -> (lam, n) candidates, tell(X, f)."""

    def __init__(
        self,
        x0,
        sigma0: float,
        popsize=None,
        seed: int = 0,
        diagonal: bool = False,
        bounds=None,
        max_evals=None,
        early_stop: bool = False,
        options: dict | None = None,
        ties: str = "numpy",
    ):
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if not len(x0) or not np.isfinite(x0).all():
            raise ValueError("x0 must be a non-empty finite vector")
        if not (np.isfinite(sigma0) and sigma0 > 0):
            raise ValueError(f"sigma0 must be > 0, got {sigma0!r}")
        if popsize is not None and not (isinstance(popsize, (int, np.integer)) and popsize >= 2):
            raise ValueError(f"popsize must be an integer >= 2, got {popsize!r}")
        if max_evals is not None and not (max_evals >= 1):
            raise ValueError(f"max_evals must be >= 1, got {max_evals!r}")
        if ties not in TIES:
            raise ValueError(f"ties must be one of {TIES}, got {ties!r}")
        if ties == "stable" and early_stop:
            raise ValueError(
                "ties='stable' tells pycma ranks, not fitness values: its fitness-based stop criteria "
                "(early_stop=True) would not see the values"
            )
        self.ties = ties
        self._best = (math.inf, None)  # (f, x) with ties="stable": pycma only sees ranks
        self._rng = np.random.default_rng(seed)
        rng = self._rng
        opts = {
            "seed": float("nan"),  # pycma must not seed the global np.random
            "randn": lambda *shape: rng.standard_normal(shape),
            "CMA_diagonal": bool(diagonal),
            "maxfevals": math.inf if max_evals is None else max_evals,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        if popsize is not None:
            opts["popsize"] = int(popsize)
        if bounds is not None:
            lo, hi = bounds
            opts["bounds"] = [
                None if lo is None else (np.asarray(lo, dtype=float).tolist() if np.ndim(lo) else float(lo)),
                None if hi is None else (np.asarray(hi, dtype=float).tolist() if np.ndim(hi) else float(hi)),
            ]
        opts.update(options or {})
        with blas_limit():
            self.es = cma.CMAEvolutionStrategy(x0, float(sigma0), opts)
        self.diagonal = bool(diagonal)
        self.max_evals = max_evals
        self.early_stop = bool(early_stop)
        self.n = len(x0)
        self.popsize = self.es.popsize
        self._asked = None
        self._stats: dict[str, list] = {k: [] for k in STAT_KEYS}

    # ---- ask / tell ---------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        with blas_limit():
            self._asked = self.es.ask()
        return np.array(self._asked)

    def tell(self, X, f) -> None:
        f = np.asarray(f, dtype=float).reshape(-1)
        X = np.asarray(X, dtype=float)
        if self._asked is None:
            raise RuntimeError("tell() needs a preceding ask()")
        if X.shape != (len(self._asked), self.n) or len(f) != len(X):
            raise ValueError(
                f"tell needs X ({len(self._asked)}, {self.n}) and f ({len(self._asked)},), "
                f"got {X.shape} and {f.shape}"
            )
        if np.isnan(f).any():
            raise ValueError("fitness values must not be NaN")
        with blas_limit():
            self._tell(X, f)
        self._asked = None
        q1, med, q3 = np.percentile(f, [25, 50, 75])
        row = dict(
            generation=self.generation,
            evaluations=self.evaluations,
            best=f.min(),
            q1=q1,
            median=med,
            q3=q3,
            worst=f.max(),
            mean=f.mean(),
            sd=f.std(),
            best_so_far=self.best_f,
            sigma=self.sigma,
        )
        for k in STAT_KEYS:
            self._stats[k].append(row[k])

    def _tell(self, X, f) -> None:
        if self.ties == "stable":
            self.es.tell([x for x in X], stable_ranks(f).tolist())
            k = int(np.argmin(f))  # the first of equal best values, as asked
            if f[k] < self._best[0]:
                self._best = (float(f[k]), X[k].copy())
        else:
            self.es.tell([x for x in X], f.tolist())

    def stop(self) -> bool:
        """True once max_evals evaluations are told (or, with early_stop, pycma's criteria)."""
        if self.max_evals is not None and self.evaluations >= self.max_evals:
            return True
        return bool(self.early_stop and self.es.stop())

    # ---- state ----------------------------------------------------------------------------
    @property
    def generation(self) -> int:
        return int(self.es.countiter)

    @property
    def evaluations(self) -> int:
        return int(self.es.countevals)

    @property
    def best_x(self) -> np.ndarray | None:
        """The best candidate told so far (None before the first tell)."""
        if self.ties == "stable":
            return None if self._best[1] is None else self._best[1].copy()
        xb = self.es.result.xbest
        return None if xb is None else np.array(xb)

    @property
    def best_f(self) -> float:
        if self.ties == "stable":
            return self._best[0]
        fb = self.es.result.fbest
        return math.inf if fb is None else float(fb)

    @property
    def mean(self) -> np.ndarray:
        return np.array(self.es.mean)

    @property
    def sigma(self) -> float:
        return float(self.es.sigma)

    def covariance(self) -> np.ndarray:
        """The sampling distribution's covariance (n, n): sigma^2 D C D (diagonal for sep-CMA-ES)."""
        sv = np.broadcast_to(np.asarray(getattr(self.es.sigma_vec, "scaling", 1.0), dtype=float), (self.n,))
        C = getattr(self.es.sm, "C", None)
        C = np.eye(self.n) if C is None or np.ndim(C) == 0 else (np.diag(C) if np.ndim(C) == 1 else np.asarray(C))
        return self.sigma**2 * np.outer(sv, sv) * C

    def stats(self) -> dict:
        """Per generation (arrays, one entry per tell): generation, evaluations, best, q1,
        median, q3, worst, mean, sd of the told fitness values, best_so_far, sigma."""
        return {
            k: np.asarray(v, dtype=float if k not in ("generation", "evaluations") else np.int64)
            for k, v in self._stats.items()
        }


def stable_ranks(f) -> np.ndarray:
    """Ranks 0 .. n-1 of f (float), equal values ranked in index order (a stable sort)."""
    order = np.argsort(f, kind="stable")
    ranks = np.empty(len(order))
    ranks[order] = np.arange(len(order))
    return ranks


def make_es(
    x0,
    sigma0: float,
    popsize=None,
    seed: int = 0,
    diagonal: bool = False,
    bounds=None,
    max_evals=None,
    early_stop: bool = False,
    options: dict | None = None,
    ties: str = "numpy",
) -> ES:
    """CMA-ES (diagonal=False) or sep-CMA-ES (diagonal=True) from x0 with step size sigma0;
    bounds = (lo, hi) scalars or vectors (pycma's boundary transformation); max_evals the
    budget stop() checks; options: further pycma options; ties: "numpy" (pycma ranks the
    values itself) or "stable" (equal values ranked in the order asked, on every machine)."""
    return ES(x0, sigma0, popsize, seed, diagonal, bounds, max_evals, early_stop, options, ties)


def minimise(f, es: ES) -> ES:
    """Ask/tell until es.stop(); f maps (lam, n) candidates to (lam,) fitness values."""
    while not es.stop():
        X = es.ask()
        es.tell(X, f(X))
    return es
