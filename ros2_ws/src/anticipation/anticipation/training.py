"""Data and training for an anticipation model (thesis §3.3.4 "Training the anticipation
module", §3.5), small enough to run inside a test or before a demo. The chapter's §3.5
experiment (3000 samples, 2400/600, 10 repetitions) lives in khepera_experiments.

Samples: random integer commands in [-20, 20]^2, each executed for one control step by
the simulator (khepera_sim.simulator) from the middle of an empty square, so that no
wall interferes; the target is the heading change over that step (rad, CCW), the
"compass variation" of §3.3.4. The thesis does not say how commands were sampled;
uniform over the 41 x 41 integer pairs is our choice.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from khepera_learning.ffnn import FFNN, mse, train_backprop

from .predictor import DEFAULT_IN_SCALE, save_anticipation

# A 2 m square (thesis units of 0.1 m), the robot in its middle: no wall within reach.
OPEN_SQUARE = {
    "name": "open_square",
    "start": {"x": 10, "y": 10, "theta": 0},
    "boxes": [[0, 0, 20, 0.2, 0], [0, 19.8, 20, 20, 0], [0, 0, 0.2, 20, 0], [19.8, 0, 20, 20, 0]],
}
# Output range: the largest heading change of a [-20, 20] command maps to tanh's 0.05,
# where tanh is linear to 1e-3: the heading change is linear in (right - left) on the
# exact arc, and a 0-hidden tanh net fits it only where tanh is (with 0.5 the curvature
# alone left a mean squared error of 1.7e-4 rad^2 at a 0.25 s step; with 0.05, 8e-8).
OUTPUT_HEADROOM = 20.0
# Learning rate per stage of (iterations, rate): the thesis gives 500 iterations and no
# rate. One rate leaves the last samples' noise in the weights (a bias of ~1e-4 rad at
# (10, 10), as large as eps); a falling rate removes it (2e-7 rad).
SCHEDULE = ((30, 0.05), (10, 0.01), (10, 0.002), (10, 0.0005))


def heading_change_samples(n: int, seed: int = 0, profile=None, speed_limit: float = 20.0):
    """(commands (n, 2) speed units, heading changes (n,) rad per step) from the simulator."""
    from khepera_sim.simulator import Simulator
    from khepera_common.world import world_from_dict

    rng = np.random.default_rng(seed)
    lim = int(speed_limit)
    commands = rng.integers(-lim, lim + 1, size=(n, 2)).astype(float)
    world = world_from_dict(OPEN_SQUARE, source="open_square")
    sim = Simulator(world, seed=int(rng.integers(2**31)), profile=profile, speed_limit_units=speed_limit)
    start = np.array(world.start, dtype=float)
    dtheta = np.empty(n)
    for k, (left, right) in enumerate(commands):
        sim.set_pose(0, start)
        sim.set_command(0, left, right)
        sim.step()
        dtheta[k] = sim.robots[0].pose[2] - start[2]
    return commands, dtheta


def train_anticipation(
    commands,
    dtheta,
    hidden: int = 0,
    schedule=SCHEDULE,
    seed: int = 0,
    in_scale: float = DEFAULT_IN_SCALE,
    mirror: bool = True,
    out_scale: float | None = None,
):
    """(net, genome, out_scale, history): the 2 -> hidden -> 1 tanh net trained by online
    back-propagation (khepera_learning.ffnn.train_backprop, one call per stage of
    `schedule`) on normalised data: commands * in_scale (the predictor's own input scaling,
    saved in the model file), heading change / out_scale with
    out_scale = OUTPUT_HEADROOM * max|dtheta| unless given. mirror: add each sample's mirror
    image (left and right swapped, heading change negated): the robot is left-right
    symmetric, and the symmetric data keep the net from learning a turn the robot does not
    have. The one trainer of the stack: the §3.5 experiment (khepera_experiments
    ch3_anticipation) calls it with the thesis' one stage, no mirror and a fixed out_scale;
    seed (an int or a numpy Generator) draws the initial weights, then each stage's order."""
    c = np.asarray(commands, dtype=float)
    d = np.asarray(dtheta, dtype=float)
    if mirror:
        c, d = np.vstack([c, c[:, ::-1]]), np.concatenate([d, -d])
    net = FFNN(2, hidden, 1)
    if out_scale is None:
        out_scale = OUTPUT_HEADROOM * float(np.max(np.abs(d))) or 1.0
    X, Y = c * in_scale, (d / out_scale)[:, None]
    rng = np.random.default_rng(seed)
    genome, history = net.init_genome(rng), []
    for iterations, rate in schedule:
        genome, h = train_backprop(net, genome, X, Y, int(iterations), float(rate), rng)
        history.append(h)
    return net, genome, out_scale, np.concatenate(history) if history else np.zeros(0)


def make_anticipation_model(path, n: int = 600, seed: int = 0, profile=None, hidden: int = 0):
    """Sample, train and save an anticipation model file; returns (path, test MSE in rad^2
    on 20 % held-out samples)."""
    from khepera_common.profiles import get_profile

    prof = get_profile(profile)
    commands, dtheta = heading_change_samples(n, seed, prof)
    n_train = int(0.8 * n)
    net, genome, out_scale, _ = train_anticipation(commands[:n_train], dtheta[:n_train], hidden, seed=seed)
    test = mse(net, genome, commands[n_train:] * DEFAULT_IN_SCALE, (dtheta[n_train:] / out_scale)[:, None])
    save_anticipation(
        path,
        net,
        genome,
        out_scale=out_scale,
        control_period_s=prof.control_period_s,
        profile=prof.name,
        samples=n,
        schedule=[list(s) for s in SCHEDULE],
        seed=seed,
    )
    return Path(path), test * out_scale**2
