"""Chapter 3, task 3: validating anticipation + correction (thesis §3.6, Tables 3.2-3.4,
Figs. 3.8-3.10), in the batch engine.

Per control step t, for B robots at once (the order of anticipation.correction's
docstring, point 4):
  observed_t  = heading change over the last step (true pose, rad CCW);
  predicted_t = the anticipation module's heading change for the DESIRED command of the
                last step (CH3B's pipeline default: an integral correction whose error
                goes to zero once alpha cancels the disturbance);
  alpha_t     = Algorithm 3.1 (anticipation.correction.correction_step_batch, mode
                "thesis") or the robust mode beside it (anticipation.robust_correction.
                robust_step_batch, mode "robust");
  A_t         = the controller's command for the current sensors (rint(20 tanh) with
                integer commands), A*_t = A_t + alpha_t, executed by the robot as the
                profile says (rounded, or as a float).
Without correction A*_t = A_t. Every evaluation ends at its first collision (§3.3.4).

Choices where the thesis is silent (khepera_experiments doc/chapter3.md):
  - Table 3.3's disturbance: -1 speed unit on the LEFT wheel (Figs. 3.8-3.10 name the left
    wheel; Table 3.3 names none); the right wheel is run as well and reported beside it;
  - Table 3.4's wear: W = -1 unit on the left wheel at its threshold, reached at the end
    of the 1000-step evaluation (T = 1000 dt), time constant tau = T / 10; it restarts
    with every evaluation;
  - a_s = 1 for Tables 3.3/3.4 (the "quick adaptation" of Fig. 3.9), a_s = 0.2 and 1 for
    Figs. 3.9/3.10; eps = 1e-4 rad (§3.6.1), sigma "unit" (CH3B's default).
  - the go-forward controller drives (10, 10) units (half speed; the thesis gives none).
"""

from __future__ import annotations


import numpy as np

from anticipation.correction import CorrectionParams, correction_step_batch, unit_heading_rad
from anticipation.robust_correction import RobustBatchState, RobustParams, robust_step_batch
from khepera_common.profiles import Profile
from khepera_batch import FFNN, BatchEngine, Coverage
from khepera_batch.runner import rollout
from khepera_common.disturbances import Disturbance
from khepera_common.world import load_world

GO_FORWARD_UNITS = 10.0
EPSILON = 1e-4
TABLE_A_S = 1.0
MODES = ("thesis", "robust")


def calibration_disturbance(wheel: str = "left", units: float = -1.0) -> Disturbance:
    """§3.6.1: 'a motor control value in [-20:20] to which is substracted 1'."""
    return Disturbance(**{f"offset_{wheel}_units": units})


def wear_disturbance(profile: Profile, steps: int = 1000, wheel: str = "left", units: float = -1.0) -> Disturbance:
    """§3.6.2: wear growing logarithmically to its threshold W = units at the end of an
    evaluation (T = steps * dt), tau = T / 10."""
    horizon = steps * profile.control_period_s
    return Disturbance(**{f"wear_{wheel}_units": units}, wear_tau_s=horizon / 10.0, wear_time_to_threshold_s=horizon)


def correction_params(profile: Profile, a_s: float, mode: str = "thesis"):
    """CorrectionParams (Algorithm 3.1, mode "thesis") or RobustParams (mode "robust", its
    defaults; a_s is Algorithm 3.1's and unused there) for the profile's control period."""
    g = unit_heading_rad(profile.model(), profile.control_period_s)
    if mode == "robust":
        return RobustParams(epsilon=EPSILON, unit_heading=g)  # its own limit: 20 + alpha_range
    if mode != "thesis":
        raise ValueError(f"correction mode must be one of {MODES}, got {mode!r}")
    return CorrectionParams(a_s=float(a_s), epsilon=EPSILON, sigma="unit", unit_heading=g, speed_limit=20.0)


class CorrectedPolicy:
    """A controller policy with the anticipation + correction modules around it, stepping
    with a BatchEngine (rollout's policy protocol: reset(), step(proximity) -> commands).
    params: CorrectionParams (Algorithm 3.1), RobustParams (the robust mode) or None (no
    correction). Keeps alpha (B, 2), and per step the error, alpha and the command when
    `record`."""

    def __init__(self, base, engine: BatchEngine, am, params: CorrectionParams | None, record: bool = False):
        self.base, self.engine, self.am, self.params, self.record = base, engine, am, params, record

    def reset(self):
        B = self.engine.n_robots
        self.base.reset()
        self.alpha = np.zeros((B, 2))
        self.robust = RobustBatchState.zeros(B)
        self.last_theta = self.engine.pose[:, 2].copy()
        self.predicted = np.full(B, np.nan)
        self.errors, self.alphas, self.commands = [], [], []

    def step(self, proximity):
        theta = self.engine.pose[:, 2].copy()
        observed = np.where(np.isnan(self.predicted), np.nan, theta - self.last_theta)
        desired = self.base.step(proximity)
        if self.params is None:
            corrected, error = desired, observed - self.predicted
        elif isinstance(self.params, RobustParams):
            self.robust, corrected, error = robust_step_batch(
                self.robust, desired, observed, self.predicted, self.params
            )
            self.alpha = self.robust.alpha
        else:
            self.alpha, corrected, error = correction_step_batch(
                self.alpha, desired, observed, self.predicted, self.params
            )
        if self.am is not None:
            self.predicted = self.am.predict_many(desired)
        self.last_theta = theta
        if self.record:
            self.errors.append(error)
            self.alphas.append(self.alpha.copy())
            self.commands.append(np.asarray(corrected, dtype=float).copy())
        return corrected


class ConstantPolicy:
    """The hand-written go-forward controller (§3.6.1): the same command every step."""

    def __init__(self, n: int, left: float = GO_FORWARD_UNITS, right: float = GO_FORWARD_UNITS):
        self.cmd = np.tile([float(left), float(right)], (n, 1))

    def reset(self):
        pass

    def step(self, proximity):
        return self.cmd.copy()


def evaluate_controller(
    hidden: int,
    genome,
    profile: Profile,
    n_runs: int = 1000,
    steps: int = 1000,
    seed: int = 0,
    disturbance: Disturbance | None = None,
    am=None,
    a_s: float | None = None,
    world: str = "thesis_maze",
    record: bool = False,
    mode: str = "thesis",
) -> dict:
    """The Table 3.2-3.4 protocol: n_runs evaluations of `steps` steps of one controller
    from the maze's start, each with its own noise, ending at the first collision.
    a_s None: no correction; mode: "thesis" (Algorithm 3.1) or "robust". Returns fitness
    (n,), collided (n,), and with `record` the errors / alphas / commands per step."""
    net = FFNN(hidden=int(hidden))
    seeds = np.random.default_rng(seed).integers(0, 2**63 - 1, n_runs)
    eng = BatchEngine(
        load_world(world), seeds=seeds, profile=profile, disturbance=disturbance, terminate_on_contact=True
    )
    base = net.policy(
        np.asarray(genome, dtype=float)[None],
        gen_of=np.zeros(n_runs, dtype=np.int64),
        command_mode=profile.command_mode,
    )
    params = None if a_s is None else correction_params(profile, a_s, mode)
    if params is not None and am is None:
        raise ValueError("correction needs an anticipation model (am)")
    pol = CorrectedPolicy(base, eng, am, params, record)
    fit, stats = rollout(eng, pol, steps, Coverage((20, 20)), profile=profile)
    out = dict(
        fitness=fit,
        collided=stats.first_contact_step > 0,
        first_contact=stats.first_contact_step,
        alpha_final=pol.alpha,
    )
    if record:
        out.update(error=np.array(pol.errors), alpha=np.array(pol.alphas), command=np.array(pol.commands))
    return out


def summarise(res: dict) -> dict:
    f = res["fitness"]
    return dict(
        collisions=float(res["collided"].mean()),
        best=float(f.min()),
        mean=float(f.mean()),
        sd=float(f.std()),
        n=int(len(f)),
    )


def go_forward(
    profile: Profile,
    am,
    n_runs: int = 11,
    steps: int = 300,
    seed: int = 0,
    a_s: float | None = None,
    disturbance: Disturbance | None = None,
    mode: str = "thesis",
) -> dict:
    """Figs. 3.8-3.10: the go-forward controller in the closed square from the upper-left
    corner, n_runs noise seeds; trajectories (n, T + 1, 3), heading error and alpha per step."""
    world = load_world("go_forward")
    seeds = np.random.default_rng(seed).integers(0, 2**63 - 1, n_runs)
    eng = BatchEngine(world, seeds=seeds, profile=profile, disturbance=disturbance, terminate_on_contact=True)
    params = None if a_s is None else correction_params(profile, a_s, mode)
    pol = CorrectedPolicy(ConstantPolicy(n_runs), eng, am, params, record=True)

    class _Traj:  # a fitness that only asks the loop to keep the trajectory
        record_trajectory = True

        def __call__(self, stats):
            return np.zeros(len(stats.steps_run))

    _, stats = rollout(eng, pol, steps, _Traj(), profile=profile)
    return dict(
        trajectory=stats.trajectory,
        first_contact=stats.first_contact_step,
        error=np.array(pol.errors),
        alpha=np.array(pol.alphas),
        end_xy=stats.final_pose[:, :2],
    )
