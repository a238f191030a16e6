"""Batch simulation engine: thousands of Khepera II robots, their controllers and their
fitness in one numba loop (design, choices and figures: the package's doc/batch_engine.md).

    from khepera_batch import BatchEngine, FFNN, ESN, Reservoir, Coverage, run_episodes
    result = run_episodes(load_world("thesis_maze"), FFNN(hidden=2), genomes, epochs=1,
                          steps=1000, fitness=Coverage((20, 20)))
"""

from .controllers import ESN, FFNN, Reservoir
from .engine import BatchEngine
from .fitness import CollisionTime, Coverage, EpisodeStats, MinDistance, TolmanFd
from .runner import EpisodeResult, rollout, run_episodes
from .worldset import WorldSet

__all__ = [
    "BatchEngine",
    "WorldSet",
    "FFNN",
    "ESN",
    "Reservoir",
    "Coverage",
    "MinDistance",
    "TolmanFd",
    "CollisionTime",
    "EpisodeStats",
    "EpisodeResult",
    "run_episodes",
    "rollout",
]
