"""The chapter-3 picture of the main job: the disturbed robot's trajectory without and with
correction on the world's top view, and alpha_left / alpha_right (and the error) over
time. Numbers in, PNG out (matplotlib, Agg); no ROS.
"""

from __future__ import annotations

import pathlib

import numpy as np

# Colours of khepera_sim.render.TRAIL_COLOURS (trajectory k), as matplotlib RGB.
_TRAILS = ((30, 120, 220), (220, 120, 30), (40, 160, 60), (160, 40, 160))


def chapter_png(
    path, world, runs: dict, states: np.ndarray | None, title: str = "", epsilon: float = 1e-4
) -> pathlib.Path:
    """runs: label -> (T, 4) poses (t s, x m, y m, theta rad), drawn in order; states:
    (S, 4) rows (t s, alpha_left, alpha_right, error rad) of the corrected run, or None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from khepera_sim.render import TopView

    view = TopView(world)
    trajs = [np.asarray(p)[:, 1:] for p in runs.values()]
    image = view.draw([t[-1] for t in trajs if len(t)], trajs)
    fig, (ax_map, ax_alpha) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw={"width_ratios": [1, 1.2]})
    ax_map.imshow(image)
    ax_map.set_axis_off()
    ax_map.legend(
        handles=[
            Line2D([], [], color=np.array(_TRAILS[k % len(_TRAILS)]) / 255, lw=2, label=label)
            for k, label in enumerate(runs)
        ],
        loc="lower left",
        fontsize=8,
        framealpha=0.8,
    )
    ax_map.set_title("trajectory (top view)")
    if states is not None and len(states):
        s = np.asarray(states, dtype=float)
        t = s[:, 0] - s[0, 0]
        ax_alpha.step(t, s[:, 1], where="post", label="alpha_left")
        ax_alpha.step(t, s[:, 2], where="post", label="alpha_right")
        # Algorithm 3.1's alpha lives in [0, 1]; the robust mode's reaches the loss it undoes.
        ax_alpha.set_ylim(-0.05, max(1.1, 1.05 * float(np.nanmax(s[:, 1:3]))))
        ax_alpha.set_xlabel("time, s")
        ax_alpha.set_ylabel("alpha, speed units")
        ax_err = ax_alpha.twinx()
        ax_err.plot(t, np.abs(s[:, 3]), color="0.6", lw=0.8, label="|observed - predicted|")
        ax_err.axhline(epsilon, color="0.4", ls="--", lw=0.8, label=f"eps = {epsilon:g}")
        ax_err.set_yscale("log")
        ax_err.set_ylabel("|error|, rad per step")
        lines = ax_alpha.get_lines() + ax_err.get_lines()
        ax_alpha.legend(lines, [ln.get_label() for ln in lines], loc="center right", fontsize=8)
        ax_alpha.set_title("correction: alpha and the prediction error")
    else:
        ax_alpha.text(0.5, 0.5, "no anticipation state recorded", ha="center", va="center")
        ax_alpha.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
