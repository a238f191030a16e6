#!/usr/bin/env python3
"""khepera_learning timings: the ESN fit and back-propagation.

  esn       ESN N = 100, 500, 1000 (density 0.1, spectral radius 0.9, 8 inputs, 2 outputs) on
            T = 100 000 samples: run_states (the reservoir driven by the inputs), fit_readout
            (Z^T Z and Z^T Y accumulated, the normal equations solved; washout 100) and
            their sum; the readout against np.linalg.lstsq on the same design matrix (max
            abs difference; N <= 500, lstsq at N = 1000 costs minutes here);
  backprop  online back-propagation throughput (samples per second) of the thesis' nets:
            2 -> 0/2 -> 1 (the anticipation module, §3.3.4), 8 -> 0/8 -> 2 (§3.3.3, Table 4.1),
            144 -> 100 -> 2 (Table 4.2), numba and numpy engines.
Medians of --repeats runs; first calls (numba compilation or cache loading) not timed;
asserts nothing. The comparison with ReservoirPy is bench/bench_trainer.py's.

    source activate.sh && python bench/bench_learning.py [--quick] [--repeats 3] [--only esn|backprop]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from khepera_learning.esn import Reservoir, fit_readout, readout_features, run_states
from khepera_learning.ffnn import FFNN, train_backprop


def timed(fn, repeats):
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def bench_esn(sizes, T, repeats):
    rng = np.random.default_rng(0)
    U = rng.uniform(-1, 1, (T, 8))
    Y = np.stack([np.tanh(np.convolve(U[:, 0], np.ones(5) / 5, mode="same")), U[:, 1] * U[:, 2]], axis=1)
    print(f"ESN fit, T = {T} samples, 8 inputs, 2 outputs, washout 100 (medians of {repeats})")
    print(f"{'N':>6} {'run_states s':>13} {'fit_readout s':>14} {'total s':>9} {'|W - lstsq|':>12}")
    for n in sizes:
        res = Reservoir.random(n, 0.1, 0.9, seed=1)
        t_states, X = timed(lambda: run_states(res, U), repeats)
        t_fit, W = timed(lambda: fit_readout(X, Y, washout=100), repeats)
        if n <= 500:
            ref = np.linalg.lstsq(readout_features(X[100:]), Y[100:], rcond=None)[0].T
            err = f"{np.abs(W - ref).max():.1e}"
        else:
            err = "-"
        print(f"{n:>6} {t_states:>13.2f} {t_fit:>14.2f} {t_states + t_fit:>9.2f} {err:>12}", flush=True)


def bench_backprop(n_samples, repeats, quick):
    rng = np.random.default_rng(2)
    nets = [(2, 0, 1), (2, 2, 1), (8, 0, 2), (8, 8, 2), (144, 100, 2)]
    print(f"\nonline back-propagation, {n_samples} samples per iteration (medians of {repeats})")
    print(f"{'net':>14} {'weights':>8} {'engine':>7} {'samples/s':>11}")
    for n_in, h, n_out in nets:
        net = FFNN(n_in, h, n_out)
        X = rng.uniform(-1, 1, (n_samples, n_in))
        Y = 0.5 * np.tanh(X[:, :n_out])
        g0 = net.init_genome(3) * 0.1
        for engine in ("numba", "numpy"):
            iters = 1 if (engine == "numpy" or n_in == 144) else (3 if quick else 20)
            n = n_samples if engine == "numba" or n_in < 144 else max(200, n_samples // 10)
            train_backprop(net, g0, X[:5], Y[:5], 1, 1e-2, 0, engine=engine)  # compile / warm up
            t, _ = timed(lambda: train_backprop(net, g0, X[:n], Y[:n], iters, 1e-2, 0, engine=engine), repeats)
            label = "-".join(map(str, net.sizes))
            print(f"{label:>14} {net.n_weights:>8} {engine:>7} {iters * n / t:>11.3g}", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="T = 20 000 and N up to 500")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", choices=("esn", "backprop"))
    a = ap.parse_args()
    if a.only in (None, "esn"):
        bench_esn((100, 500) if a.quick else (100, 500, 1000), 20_000 if a.quick else 100_000, a.repeats)
    if a.only in (None, "backprop"):
        bench_backprop(2400, a.repeats, a.quick)


if __name__ == "__main__":
    main()
