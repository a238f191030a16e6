"""Chapter 3, task 2: the anticipation module (thesis §3.2.1, §3.3.3-3.3.4, §3.5).

A net 2 -> (0 or 2 hidden) -> 1 (linear inputs, tanh hidden and output, a bias) maps the
executed command (left, right) to the heading change it causes over one control step.
Data: 3000 (command, heading change) samples from the simulator, split at random into
2400 training and 600 test samples; online back-propagation (khepera_learning.ffnn
.train_backprop) for 500 iterations; the whole done 10 times (§3.3.4).

Choices where the thesis is silent (khepera_experiments doc/chapter3.md):
  - commands: integer pairs drawn uniformly from [-20, 20]^2 (the "1600 possible motor
    activation combinations"; 3000 draws, so repeats carry different noise);
  - each sample is one control step of a robot at rest in open space (the go-forward
    arena's centre, random heading), heading change = true Delta theta of that step, rad,
    counter-clockwise positive, under the profile's noise and command execution;
  - inputs command / 20 (in [-1, 1]); target Delta theta / OUT_SCALE_RAD with OUT_SCALE_RAD =
    100 rad: the net's tanh output then works where tanh is linear to better than the
    correction's eps = 1e-4 rad (the largest change, a full-speed spin, 1.5 rad per step at
    4 cm per step, maps to 0.015; tanh's curvature error there is 1e-4 rad). With a
    one-turn scale (2 pi) the best 0-hidden fit is off by 3e-3 rad rms (MSE 2.6e-7 in those
    units), far above eps, and Algorithm 3.1's alphas (which only grow) would run up on
    every sharp turn. The thesis' normalisation is not given, so its 2.8e-8 / 2.5e-8 are
    compared in rad as well as in our units;
  - weights initialised U[-1, 1], learning rate 1e-2 (Table 4.1's back-propagation
    settings, the only ones the thesis gives).
The model file is the anticipation package's (anticipation.predictor.save_anticipation:
kind ffnn, meta in_scale = 1/20, out_scale = OUT_SCALE_RAD, control_period_s), so the
predictor node loads it as it is.
"""

from __future__ import annotations

import math

import numpy as np

from khepera_common.profiles import Profile
from khepera_learning.ffnn import FFNN, mse
from anticipation.predictor import AnticipationModel, save_anticipation
from anticipation.training import train_anticipation
from khepera_batch import BatchEngine
from khepera_common.world import load_world

IN_SCALE = 1.0 / 20.0  # command (speed units) -> net input in [-1, 1]
OUT_SCALE_RAD = 100.0  # net output 1 = 100 rad per step (see the docstring)
THESIS_AM = dict(samples=3000, train=2400, test=600, iterations=500, repetitions=10)
THESIS_AM_ERROR = dict(train=2.8e-8, test=2.5e-8, hidden_train=4.7e-4)  # §3.5
LEARNING_RATE = 1e-2


def sample_heading_changes(profile: Profile, n: int, seed: int):
    """(commands (n, 2) speed units, heading change (n,) rad/step CCW): one step each of n
    robots at rest in the middle of the go-forward arena, random headings."""
    rng = np.random.default_rng(seed)
    cmd = rng.integers(-20, 21, size=(n, 2)).astype(float)
    world = load_world("go_forward")
    (x0, y0, x1, y1) = world.bounds
    poses = np.column_stack(
        [np.full(n, 0.5 * (x0 + x1)), np.full(n, 0.5 * (y0 + y1)), rng.uniform(-math.pi, math.pi, n)]
    )
    eng = BatchEngine(world, poses=poses, seeds=rng.integers(0, 2**63 - 1, n), profile=profile)
    eng.step(cmd)
    return cmd, eng.pose[:, 2] - poses[:, 2]


def anticipation_model(genome, hidden: int, profile: Profile) -> AnticipationModel:
    """The anticipation package's model (the predictor node's) for a trained genome."""
    net = FFNN(n_inputs=2, hidden=int(hidden), n_outputs=1, out_activation="tanh")
    return AnticipationModel(
        net, net.check_genome(genome), np.full(2, IN_SCALE), np.zeros(2), OUT_SCALE_RAD, float(profile.control_period_s)
    )


def save_am(path, genome, hidden: int, profile: Profile, **meta):
    """An anticipation model file that anticipation.predictor.load_anticipation reads."""
    net = FFNN(n_inputs=2, hidden=int(hidden), n_outputs=1, out_activation="tanh")
    return save_anticipation(
        path,
        net,
        genome,
        OUT_SCALE_RAD,
        profile.control_period_s,
        IN_SCALE,
        profile=profile.name,
        trained_by="khepera_experiments ch3_anticipation",
        **meta,
    )


def train_am(setting: dict, run_index: int, seed: int) -> dict:
    """One repetition (Campaign run function): fresh 3000 samples, a random 2400/600
    split, one net trained by back-propagation. Returns train history, final train and
    test MSE (normalised units, as the thesis reports), test MSE in rad^2, the genome."""
    profile = Profile(**setting["profile"])
    ss = np.random.SeedSequence(int(seed)).spawn(3)
    data_seed, split_seed, train_seed = (int(s.generate_state(1)[0]) for s in ss)
    cmd, dth = sample_heading_changes(profile, int(setting["samples"]), data_seed)
    X, Y = cmd * IN_SCALE, (dth / OUT_SCALE_RAD)[:, None]
    order = np.random.default_rng(split_seed).permutation(len(X))
    tr, te = order[: int(setting["train"])], order[int(setting["train"]) :]
    # the anticipation package's trainer with §3.3.4's one stage of 500 iterations, the
    # data as they are (no mirror) and the fixed output scale above
    net, g, _, hist = train_anticipation(
        cmd[tr],
        dth[tr],
        int(setting["hidden"]),
        schedule=((int(setting["iterations"]), setting["learning_rate"]),),
        seed=train_seed,
        in_scale=IN_SCALE,
        mirror=False,
        out_scale=OUT_SCALE_RAD,
    )
    test = mse(net, g, X[te], Y[te])
    return dict(
        best_fitness=test,
        train_mse=float(hist[-1]) if len(hist) else mse(net, g, X[tr], Y[tr]),
        test_mse=test,
        test_mse_rad2=test * OUT_SCALE_RAD**2,
        history=hist,
        genome=g,
        hidden=int(setting["hidden"]),
    )


def am_setting(
    hidden: int, profile: Profile, samples=3000, train=2400, iterations=500, learning_rate=LEARNING_RATE
) -> dict:
    if not 0 < train < samples:
        raise ValueError(f"train must be in (0, samples={samples}), got {train}")
    return dict(
        experiment="ch3_anticipation",
        hidden=int(hidden),
        samples=int(samples),
        train=int(train),
        iterations=int(iterations),
        learning_rate=float(learning_rate),
        profile=profile.as_dict(),
    )
