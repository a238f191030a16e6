"""ESN fit time of the trainer (khepera_learning.esn: states + linear-regression readout)
beside ReservoirPy in the same run, on the same weights and data.

For each reservoir size N: T samples of 8 inputs U[0, 1] and 2 targets, a reservoir of
density 0.05 and damping 0.8 (Table 4.2); ours = the trainer's path (lbd_training train ->
ESNModel.fit -> khepera_learning.esn.fit_driven: the states chunk by chunk on the compiled
jagged-diagonal loop, each chunk's Z^T Z in a second thread meanwhile), given the dense W;
ReservoirPy 0.4.2 = Reservoir(W, Win, lr=1, tanh).run + Ridge(ridge).fit, given W dense
(the same array) and as a scipy CSR matrix (the form its own initialisers make). Prints
the median wall time of --repeats fits each, the speed-up, and the largest readout
difference to ReservoirPy (goal: same to 1e-8), at every --ridges value (default 0, the
thesis' plain regression, and 0.1 > 0: ours leaves the bias out of the penalty and solves
the centred system, as ReservoirPy's Ridge does).
Usage: source activate.sh && python bench/bench_trainer.py [--sizes 100 500 1000] [--samples 100000] [--repeats 3]
       [--ridges 0 0.1]
"""

import argparse
import statistics
import time

import numpy as np


def timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 1000])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--dense-max",
        type=int,
        default=100,
        help="run ReservoirPy with dense W only up to this N "
        "(its dense run is the slowest by far: about 90 s per 10 000 samples at N = 1000 here)",
    )
    ap.add_argument("--ridges", type=float, nargs="+", default=[0.0, 0.1], help="ridge values (>= 0)")
    args = ap.parse_args()
    if any(not (np.isfinite(r) and r >= 0) for r in args.ridges):
        ap.error(f"--ridges must be numbers >= 0, got {args.ridges}")
    import scipy.sparse
    from reservoirpy.nodes import Reservoir as RPyReservoir
    from reservoirpy.nodes import Ridge

    from khepera_learning.esn import Reservoir, fit_driven

    rng = np.random.default_rng(0)
    U = rng.uniform(0.0, 1.0, (args.samples, 8))
    Y = np.tanh(rng.normal(0.0, 0.5, (args.samples, 2)))
    print(f"{args.samples} samples, {args.repeats} repeats, median wall times (s)")
    print("| N | ridge | ours | ReservoirPy (dense W) | ReservoirPy (CSR W) | speed-up vs best | max readout diff |")
    print("|---|---|---|---|---|---|---|")
    for n, lam in [(n, lam) for n in args.sizes for lam in args.ridges]:
        res = Reservoir.random(n, 0.05, 0.8, n_inputs=8, seed=n)

        def ours():  # what the trainer runs (ESNModel.fit; linear targets here, as Ridge's)
            return fit_driven(res, U, Y, ridge=lam, targets="linear")

        def theirs(w):
            def fit():
                r = RPyReservoir(units=n, W=w, Win=res.w_in, bias=np.zeros(n), lr=1.0, activation="tanh", input_dim=8)
                ridge = Ridge(ridge=lam, fit_bias=True)
                ridge.fit(r.run(U), Y)
                return np.concatenate([ridge.Wout.T, np.ravel(ridge.bias)[:, None]], axis=1)

            return fit

        fit_driven(res, U[:100], Y[:100])  # compile (or load) the numba loop before timing
        t_ours, w_ours = timed(ours, args.repeats)
        t_csr, w_csr = timed(theirs(scipy.sparse.csr_array(res.w)), args.repeats)
        diff = np.abs(w_ours - w_csr).max()
        t_dense = float("inf")
        if n <= args.dense_max:
            t_dense, w_dense = timed(theirs(res.w), args.repeats)
            diff = max(diff, np.abs(w_ours - w_dense).max())
        dense = f"{t_dense:.2f}" if np.isfinite(t_dense) else "–"
        print(
            f"| {n} | {lam:g} | {t_ours:.2f} | {dense} | {t_csr:.2f} | {min(t_dense, t_csr) / t_ours:.2f}x | "
            f"{diff:.1e} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
