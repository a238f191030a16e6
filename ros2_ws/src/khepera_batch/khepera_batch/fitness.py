"""Fitness from trajectory statistics accumulated in the episode loop.

The loop keeps, per episode: the explored cells of an i x j grid over the world bounds,
the minimum distance to target points, the first contact step and the contact count, the
steps run and the final pose (and, on request, the whole trajectory). A fitness is any
callable stats -> (E,) array; it may declare what the loop must gather:
  grid_cells = (i, j)            coverage grid;
  targets = (P, 2) or (W, P, 2)  points (m), the same in all worlds or one set per world;
  record_trajectory = True       keep every pose.
All built-in fitnesses are to be minimised, as in the thesis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class EpisodeStats:
    """Per episode (E rows): what the loop accumulated. Distances in m, steps 1-based."""

    grid_cells: tuple  # (i, j), (0, 0) if not gathered
    explored: np.ndarray  # (E, i * j) uint8, 1 where the robot has been
    min_distance_m: np.ndarray  # (E, P), over steps 1..T (thesis §5.3.2)
    first_contact_step: np.ndarray  # (E,) int, -1 if never
    n_contacts: np.ndarray  # (E,) contact steps (1 at most when terminating)
    steps_run: np.ndarray  # (E,) steps executed
    final_pose: np.ndarray  # (E, 3) x m, y m, theta rad
    world_index: np.ndarray  # (E,)
    trajectory: np.ndarray | None = None  # (E, T + 1, 3) when recorded

    @property
    def n_explored(self) -> np.ndarray:
        return self.explored.sum(axis=1)


@dataclass(frozen=True)
class Coverage:
    """Thesis §3.3.4: F = (i j - sum explored) / (i j), the unexplored fraction of an
    i x j grid over the world's bounds (i = j = 20); a robot outside the bounds explores
    nothing. The start cell counts as explored."""

    cells: tuple = (20, 20)

    @property
    def grid_cells(self):
        return tuple(int(c) for c in self.cells)

    def __call__(self, stats: EpisodeStats) -> np.ndarray:
        ij = self.grid_cells[0] * self.grid_cells[1]
        return (ij - stats.n_explored) / ij


@dataclass(frozen=True)
class MinDistance:
    """Thesis §5.3.2 F_i = min_t ||x(t) - x*||: target (2,) for all worlds or (W, 2), m."""

    target: np.ndarray

    @property
    def targets(self):
        t = np.asarray(self.target, dtype=float)
        return t.reshape(1, 2) if t.ndim == 1 else t.reshape(-1, 1, 2)

    def __call__(self, stats: EpisodeStats) -> np.ndarray:
        return stats.min_distance_m[:, 0]


@dataclass(frozen=True)
class TolmanFd:
    """Thesis §5.3.2 F_d = (min_t ||x(t) - z*|| + 1) * min_t ||x(t) - x*||: z* the entry
    and x* the end of the third branch, each (2,) or (W, 2), m."""

    entry: np.ndarray
    target: np.ndarray

    @property
    def targets(self):
        z, x = np.asarray(self.entry, dtype=float), np.asarray(self.target, dtype=float)
        if z.ndim != x.ndim:
            z, x = np.broadcast_arrays(z if z.ndim == 2 else z[None], x if x.ndim == 2 else x[None])
        return np.stack([z, x], axis=-2)

    def __call__(self, stats: EpisodeStats) -> np.ndarray:
        return (stats.min_distance_m[:, 0] + 1.0) * stats.min_distance_m[:, 1]


@dataclass(frozen=True)
class CollisionTime:
    """Step of the first contact (thesis Table 3.2 counts the runs that have one);
    `no_contact` where there is none."""

    no_contact: float = np.inf

    def __call__(self, stats: EpisodeStats) -> np.ndarray:
        t = stats.first_contact_step.astype(float)
        return np.where(t < 0, self.no_contact, t)


def requirements(fitness, n_worlds: int):
    """(grid_cells (i, j), targets (W, P, 2), record) the loop must gather for `fitness`."""
    cells = getattr(fitness, "grid_cells", None) or (0, 0)
    if len(cells) != 2 or min(cells) < 0 or (min(cells) == 0 and max(cells) > 0):
        raise ValueError(f"grid_cells must be two integers >= 1, got {cells}")
    t = getattr(fitness, "targets", None)
    if t is None:
        targets = np.zeros((n_worlds, 0, 2))
    else:
        t = np.asarray(t, dtype=float)
        if t.ndim == 2:
            t = np.broadcast_to(t, (n_worlds,) + t.shape)
        if t.ndim != 3 or t.shape[0] != n_worlds or t.shape[2] != 2:
            raise ValueError(
                f"targets must have shape (P, 2) or ({n_worlds}, P, 2) for {n_worlds} worlds, got {t.shape}"
            )
        targets = np.array(t, dtype=float)  # a writeable copy: one kernel type
    return tuple(int(c) for c in cells), targets, bool(getattr(fitness, "record_trajectory", False))
