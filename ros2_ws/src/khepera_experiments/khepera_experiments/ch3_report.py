"""Results folders of the chapter-3 experiments: the thesis' numbers, markdown tables
beside ours, JSON/npz raw data and PNG plots (matplotlib, Agg backend)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

# Thesis Tables 3.1-3.4 (doc/thesis.md at the repository root, "Tables 3.1–3.4"): hidden -> numbers.
THESIS_T31 = {0: (0.39, 0.55, 0.18), 2: (0.41, 0.55, 0.17), 4: (0.35, 0.40, 0.039), 8: (0.34, 0.42, 0.12)}
# (collisions, best, mean, sd)
THESIS_T32 = {
    0: (0.863, 0.42, 0.66, 0.14),
    2: (0.631, 0.43, 0.57, 0.13),
    4: (0.538, 0.38, 0.56, 0.16),
    8: (0.388, 0.34, 0.50, 0.14),
}
THESIS_T33 = {
    "disturbed": {
        0: (0.996, 0.44, 0.83, 0.13),
        2: (0.975, 0.46, 0.85, 0.18),
        4: (0.498, 0.44, 0.60, 0.16),
        8: (0.999, 0.42, 0.92, 0.11),
    },
    "corrected": {
        0: (0.864, 0.41, 0.66, 0.14),
        2: (0.576, 0.43, 0.57, 0.13),
        4: (0.525, 0.38, 0.56, 0.16),
        8: (0.383, 0.36, 0.51, 0.12),
    },
}
THESIS_T34 = {
    "disturbed": {
        0: (0.996, 0.40, 0.82, 0.13),
        2: (0.953, 0.47, 0.74, 0.18),
        4: (0.515, 0.43, 0.60, 0.16),
        8: (0.998, 0.36, 0.86, 0.11),
    },
    "corrected": {
        0: (0.859, 0.41, 0.67, 0.13),
        2: (0.630, 0.42, 0.59, 0.16),
        4: (0.552, 0.36, 0.56, 0.17),
        8: (0.391, 0.35, 0.52, 0.15),
    },
}


def out_dir(path) -> Path:
    """The results folder, created after the checks of khepera_experiments.outputs (a file or
    an unwritable place: OutputError, before anything is computed)."""
    from .outputs import check_out_folder

    p = check_out_folder(path)
    p.mkdir(parents=True, exist_ok=True)
    return p


def write_json(path, data):
    def conv(v):
        if isinstance(v, dict):
            return {str(k): conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.ndarray):
            return conv(v.tolist())
        if isinstance(v, np.generic):
            return v.item()
        return v

    Path(path).write_text(json.dumps(conv(data), indent=1) + "\n")


def pct(x) -> str:
    return f"{100 * x:.1f} %"


def pm(mean, sd) -> str:
    return f"{mean:.3f} ± {sd:.3f}"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_evolution(path, hidden: int, runs: list, thesis_best: float | None = None):
    """Figs. 3.14-3.17: top, mean +- sd of the best-so-far fitness over the runs and the
    best run; bottom, median and quartiles."""
    plt = _plt()
    G = min(len(r["gen_best_so_far"]) for r in runs)
    curves = np.array([np.asarray(r["gen_best_so_far"])[:G] for r in runs])
    evals = (np.arange(G) + 1) * (runs[0]["evals"] / max(1, len(runs[0]["gen_best_so_far"])))
    fig, ax = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    m, s = curves.mean(axis=0), curves.std(axis=0)
    best = curves[np.argmin(curves[:, -1])]
    ax[0].plot(evals, m, label="mean over runs")
    ax[0].fill_between(evals, m - s, m + s, alpha=0.3, label="± sd")
    ax[0].plot(evals, best, "k--", label="best run")
    if thesis_best is not None:
        ax[0].axhline(thesis_best, color="r", lw=0.8, label="thesis best (Table 3.1)")
    ax[0].set_ylabel("fitness (unexplored fraction)")
    ax[0].set_title(f"{hidden} hidden neurons, {len(runs)} runs")
    ax[0].legend(fontsize=8)
    q1, med, q3 = np.percentile(curves, [25, 50, 75], axis=0)
    ax[1].plot(evals, med, label="median")
    ax[1].fill_between(evals, q1, q3, alpha=0.3, label="quartiles")
    ax[1].set_xlabel("evaluations")
    ax[1].set_ylabel("fitness")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_training(path, histories: dict):
    """Figs. 3.6/3.7: back-propagation training error per iteration (linear and log)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for hidden, hs in histories.items():
        h = np.array(hs)
        for a in ax:
            a.plot(np.arange(1, h.shape[1] + 1), np.median(h, axis=0), label=f"{hidden} hidden (median)")
            a.fill_between(np.arange(1, h.shape[1] + 1), h.min(axis=0), h.max(axis=0), alpha=0.2)
    ax[1].set_yscale("log")
    for a in ax:
        a.set_xlabel("iteration")
        a.set_ylabel("training MSE (normalised)")
        a.legend(fontsize=8)
    ax[0].set_title("Fig. 3.6"), ax[1].set_title("Fig. 3.7 (log scale)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_trajectories(path, world, panels: dict):
    """Figs. 3.8/3.9: go-forward trajectories, one panel per condition."""
    plt = _plt()
    fig, axs = plt.subplots(1, len(panels), figsize=(4 * len(panels), 4))
    axs = np.atleast_1d(axs)
    for ax, (title, traj) in zip(axs, panels.items()):
        for q in world.quads:
            ax.fill(q[:, 0], q[:, 1], color="0.3")
        for tr in traj:
            keep = np.isfinite(tr[:, 0]) & ((tr != 0).any(axis=1))
            ax.plot(tr[keep, 0], tr[keep, 1], lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_error_alpha(path, error, alpha_left, eps: float):
    """Fig. 3.10: |prediction error| and alpha_left over time, median and quartiles."""
    plt = _plt()
    fig, ax = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    t = np.arange(1, error.shape[0] + 1)
    for a, data, label in ((ax[0], np.abs(error), "|observed - predicted| (rad)"), (ax[1], alpha_left, "alpha_left")):
        with warnings.catch_warnings():  # step 1 has no observation yet: all NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            q1, med, q3 = np.nanpercentile(data, [25, 50, 75], axis=1)
        a.plot(t, med, label="median")
        a.fill_between(t, q1, q3, alpha=0.3, label="quartiles")
        a.set_ylabel(label)
        a.legend(fontsize=8)
    ax[0].axhline(eps, color="r", lw=0.8)
    ax[0].set_yscale("log")
    ax[1].set_xlabel("step")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
