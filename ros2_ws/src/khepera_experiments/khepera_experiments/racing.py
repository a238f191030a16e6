"""Racing the epochs of one generation (beyond the thesis: its ch. 6
perspective): each candidate gets only as many of the generation's K epochs as it takes to
tell whether it belongs among the parents. Pure: the evaluation is passed in.

Our scheme (hand-written: pycma's NoiseHandler re-evaluates to adapt sigma, not to spend
fewer epochs on the hopeless; no well-kept library races a population on common mazes):
every candidate first runs `first` epochs; then, in blocks of `block` epochs (the same
combs for every candidate still racing, in order: common random numbers), a candidate
stops as soon as it is confidently outside the best `mu`: the lower end of its interval
mean - z * sd / sqrt(n) lies above the mu-th smallest upper end among all candidates.
Candidates never eliminated run all K epochs. The optimiser sees each candidate's mean
over the epochs it ran: the eliminated are, with confidence, worse than every parent, so
the parents and their order (what sep-CMA-ES's positive weights use) come from full or
nearly full evaluations; the eliminated are ranked on noisier means (pycma's active update
gives them small negative weights).
"""

from __future__ import annotations

from typing import Callable

import numpy as np


def race_generation(
    evaluate_block: Callable[[np.ndarray, slice], np.ndarray],
    n_candidates: int,
    epochs: int,
    mu: int,
    first: int = 4,
    block: int = 4,
    z: float = 2.0,
):
    """(mean fitness (n,), epochs run (n,)) for n candidates over up to `epochs` epochs.

    evaluate_block(idx, epoch_slice) -> (len(idx), len(range of the slice)) per-epoch fitness
    (minimised) of candidates idx on those epochs of the generation."""
    if not (1 <= mu <= n_candidates):
        raise ValueError(f"mu must be in 1..{n_candidates}, got {mu}")
    if first < 2 or block < 1 or epochs < 1 or not z >= 0:
        raise ValueError(f"need first >= 2, block >= 1, epochs >= 1, z >= 0; got {first}, {block}, {epochs}, {z}")
    first = min(first, epochs)
    values = np.full((n_candidates, epochs), np.nan)
    values[:, :first] = evaluate_block(np.arange(n_candidates), slice(0, first))
    n = np.full(n_candidates, first)
    racing = np.ones(n_candidates, dtype=bool)
    while True:
        mean = np.array([values[i, : n[i]].mean() for i in range(n_candidates)])
        sd = np.array([values[i, : n[i]].std(ddof=1) for i in range(n_candidates)])
        half = z * sd / np.sqrt(n)
        cut = np.sort(mean + half)[mu - 1]
        racing &= ~(mean - half > cut)
        racing &= n < epochs
        if not racing.any():
            return mean, n
        idx = np.flatnonzero(racing)
        lo = int(n[idx[0]])  # every candidate still racing has run the same epochs
        hi = min(epochs, lo + block)
        values[idx, lo:hi] = evaluate_block(idx, slice(lo, hi))
        n[idx] = hi
