"""ch5_counting: the counting sanity check of thesis §5.3.1 (Tables 5.1-5.3): can an ESN
whose readout is fitted by linear regression fire on the third of three input peaks?

A sequence is 100 steps: input 0 by default, three blocks of 10 steps at 0.25 separated
by gaps of 10 steps, after a random onset; the target is 0.25 during the third block, 0
elsewhere. Training: 10 random sequences, each repeated 10 times with small noise (100
sequences); test: 2 new sequences. Table 5.2 tests the same nets on sequences with only
two peaks (they must stay silent); Table 5.3 trains and tests with gaps drawn in 10-15
steps, between and within sequences.

Choices (the thesis is silent): the onset is uniform in 1..(100 - pattern length); the
noise is N(0, 0.01^2) added to the input of the repeated copies; each sequence starts
from the zero state (no washout needed: with no input and no bias the reservoir stays at
0); the readout is linear with a bias (§2.2.2, no ridge); "best" and "average ± sd" are
over 10 reservoirs per N, each scored by the test MSE (mean over the 2 test sequences).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from khepera_learning.esn import Reservoir, fit_readout, readout_features, run_states

from .outputs import check_out_folder, one_line_errors

LENGTH, BLOCK, GAP, LEVEL = 100, 10, 10, 0.25
NOISE_SD = 0.01
SIZES = (10, 20, 50, 100, 150, 200, 300)
THESIS = {
    10: ("3.65e-2", "1.4e-1 ± 1.3e-1", "3.66e-2", "4.6e-2 ± 1.5e-2", "3.69e-2", "1.2e-1 ± 1.2e-1"),
    20: ("3.46e-2", "3.9e-2 ± 1.6e-3", "4.00e-2", "4.4e-2 ± 5.9e-3", "3.57e-2", "6.1e-2 ± 7.0e-2"),
    50: ("2.76e-2", "3.2e-2 ± 1.8e-3", "3.34e-2", "4.1e-2 ± 3.3e-3", "3.02e-2", "3.3e-2 ± 2.8e-3"),
    100: ("4.00e-3", "8.4e-3 ± 3.9e-3", "3.20e-3", "1.3e-2 ± 5.4e-3", "2.76e-2", "3.7e-2 ± 1.2e-2"),
    150: ("1.38e-3", "3.7e-3 ± 1.7e-3", "3.31e-3", "4.6e-3 ± 1.6e-3", "2.04e-2", "5.0e-2 ± 5.3e-2"),
    200: ("1.28e-3", "2.8e-3 ± 7.0e-3", "2.12e-3", "3.6e-3 ± 9.2e-4", "1.53e-2", "4.9e-2 ± 4.9e-2"),
    300: ("1.81e-3", "5.3e-3 ± 4.6e-3", "3.89e-3", "8.5e-3 ± 3.8e-3", "6.26e-3", "5.3e-2 ± 6.0e-2"),
}


def sequence(rng, peaks=3, gaps=(GAP, GAP)):
    """(input (100, 1), target (100, 1)); gaps: the (low, high) range of each gap."""
    g = [int(rng.integers(gaps[0], gaps[1] + 1)) for _ in range(peaks - 1)]
    span = peaks * BLOCK + sum(g)
    onset = int(rng.integers(1, LENGTH - span + 1))
    u, y = np.zeros(LENGTH), np.zeros(LENGTH)
    t = onset
    for p in range(peaks):
        u[t : t + BLOCK] = LEVEL
        if p == 2:
            y[t : t + BLOCK] = LEVEL
        t += BLOCK + (g[p] if p < peaks - 1 else 0)
    return u[:, None], y[:, None]


def training_set(rng, gaps=(GAP, GAP)):
    U, Y = [], []
    for _ in range(10):
        u, y = sequence(rng, gaps=gaps)
        for _ in range(10):
            U.append(u + rng.normal(0.0, NOISE_SD, u.shape))
            Y.append(y)
    return U, Y


def mse(res, w_out, U, Y) -> float:
    return float(np.mean([np.mean((readout_features(run_states(res, u)) @ w_out.T - y) ** 2) for u, y in zip(U, Y)]))


def one_reservoir(n, seed, rng):
    """Test MSEs (T5.1, T5.2, T5.3) of one reservoir of size n."""
    res = Reservoir.random(n, density=0.1, spectral_radius=0.9, n_inputs=1, seed=seed)
    U, Y = training_set(rng)
    w = fit_readout([run_states(res, u) for u in U], Y)
    test = [sequence(rng) for _ in range(2)]
    two = [sequence(rng, peaks=2) for _ in range(2)]
    e1 = mse(res, w, *zip(*test))
    e2 = mse(res, w, [u for u, _ in two], [np.zeros_like(y) for _, y in two])
    U3, Y3 = training_set(rng, gaps=(10, 15))
    w3 = fit_readout([run_states(res, u) for u in U3], Y3)
    e3 = mse(res, w3, *zip(*[sequence(rng, gaps=(10, 15)) for _ in range(2)]))
    return e1, e2, e3, (res, w, test[0])


def run(sizes=SIZES, reservoirs=10, seed=0):
    ss = np.random.SeedSequence(seed)
    out, examples = {}, {}
    for n, s in zip(sizes, ss.spawn(len(sizes))):
        rng = np.random.default_rng(s)
        seeds = rng.integers(2**31, size=reservoirs)
        rows = [one_reservoir(n, int(r), rng) for r in seeds]
        out[n] = np.array([r[:3] for r in rows])  # (reservoirs, 3)
        examples[n] = rows[int(np.argmin(out[n][:, 0]))][3]
    return out, examples


@one_line_errors("ch5_counting")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ch5_counting", description="thesis §5.3.1, Tables 5.1-5.3")
    ap.add_argument("--out", required=True)
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--reservoirs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    try:
        sizes = [int(v) for v in args.sizes.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1 or args.reservoirs < 1:
        ap.error(
            f"--sizes wants positive integers separated by commas and --reservoirs >= 1, got "
            f"{args.sizes!r} and {args.reservoirs}"
        )
    out = check_out_folder(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    errs, examples = run(sizes, args.reservoirs, args.seed)
    lines = [
        "# Counting with an ESN (thesis §5.3.1, Tables 5.1–5.3)",
        "",
        f"Test MSE; best and mean ± sd over {args.reservoirs} reservoirs per N (ρ = 0.1, α = 0.9). "
        "T5.1: three peaks; T5.2: the same nets on two-peak sequences (target 0); T5.3: gaps of 10–15 steps.",
        "",
        "| N | T5.1 best | T5.1 avg | thesis | T5.2 best | T5.2 avg | thesis | T5.3 best | T5.3 avg | thesis |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in sizes:
        e = errs[n]
        th = THESIS.get(n, ("–",) * 6)
        cells = []
        for j in range(3):
            cells += [
                f"{e[:, j].min():.2e}",
                f"{e[:, j].mean():.1e} ± {e[:, j].std():.1e}",
                f"{th[2 * j]} / {th[2 * j + 1]}",
            ]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", f"Wall time {time.time() - t0:.0f} s. Command: `" + " ".join(sys.argv) + "`", ""]
    (out / "table.md").write_text("\n".join(lines))
    np.savez(out / "errors.npz", sizes=np.array(sizes), **{f"n{n}": errs[n] for n in sizes})
    _plots(out, sizes, errs, examples)
    print((out / "table.md").read_text())
    return 0


def _plots(out, sizes, errs, examples):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for j, name in enumerate(("three peaks (T5.1)", "two peaks (T5.2)", "gaps 10-15 (T5.3)")):
        ax.errorbar(
            sizes,
            [errs[n][:, j].mean() for n in sizes],
            [errs[n][:, j].std() for n in sizes],
            label=name,
            capsize=3,
            marker="o",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("reservoir size N")
    ax.set_ylabel("test MSE")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "mse_vs_n.png", dpi=110)
    plt.close(fig)
    n = max(sizes)
    res, w, (u, y) = examples[n]
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.plot(u[:, 0], label="input")
    ax.plot(y[:, 0], label="target")
    ax.plot(readout_features(run_states(res, u)) @ w.T, label=f"ESN-{n} output")
    ax.set_xlabel("step")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "example.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
