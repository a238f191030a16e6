"""Controllers read from model files (khepera_learning.model_io): the thesis' evolved
feed-forward nets (§3.3.3) and Echo State Networks (§2.3.4, ch. 4-5), plus the
hand-written go-forward controller of §3.6.1 (Fig. 3.8). Pure numpy, no ROS.

A controller is state-in/state-out: `initial_state()`, then `step(state, raw) ->
(state', (left, right))` with raw the 8 proximity readings (0..1023), or for a model
trained on the camera (meta "inputs" image / ball_x, chapter 4 task 2) the camera
features of khepera_common.camera_features (144 values or the ball's x), and the command
in speed units. The nets' numbers come from khepera_learning (one definition of FFNN and
ESN for the batch engine, the trainers and these nodes).

Input and output scaling live in the model file's meta (the file says how it was trained):
  in_scale, in_offset  net input x = raw * in_scale + in_offset (scalars or one per
                       input; defaults 1/1023 (1 for camera inputs) and 0, the batch
                       engine's inputs in [0, 1])
  out_scale            command = out_scale * y (default 20: tanh outputs -> [-20, 20], §3.3.4)
  integer_outputs      round the command to an integer (default true, §3.3.4's integer runs)
The command is then clamped to +-speed_limit.

An ESN controller's reservoir starts warm: before its first command it holds the first
input for `warmup` steps (khepera_learning.esn.warm_state; the model file's meta
warmup_steps, which the trainer fits with, and esn.WARMUP_STEPS for a file without it),
so the first command is the one the reservoir settles to, not the answer of a zero state
it never saw in training (a one-step jolt such as (-16, -7) otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import dataclasses

from khepera_learning.esn import WARMUP_STEPS, ESNModel
from khepera_learning.model_io import ModelFileError, load_ffnn, load_model

from .braitenberg import BraitenbergParams, braitenberg_command

N_IR = 8
# What a model file's meta "inputs" says its inputs are (lbd_recorder's trainer writes it; a
# file without it is an IR controller, as every chapter-3 file is), and how many there are.
INPUT_SIZES = {"ir": N_IR, "image": 144, "ball_x": 1}  # 144 = camera_features.N_IMAGE_INPUTS
DEFAULT_IN_SCALE = 1.0 / 1023.0  # khepera_batch.controllers.IN_SCALE: inputs in [0, 1]
DEFAULT_OUT_SCALE = 20.0  # §3.3.4: commands in [-20, 20]
CONTROLLER_KINDS = ("ffnn", "esn")


def meta_vector(path, meta: dict, key: str, default: float, n: int) -> np.ndarray:
    """meta[key] as (n,) floats: a number (broadcast) or a list of n; ModelFileError naming
    the file and the key otherwise."""
    value = meta.get(key, default)
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFileError(f"{path}: meta key {key!r} must be a number or {n} numbers, got {value!r}") from None
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,) or not np.isfinite(v).all():
        raise ModelFileError(f"{path}: meta key {key!r} must be a finite number or {n} numbers, got {value!r}")
    return v


def meta_number(path, meta: dict, key: str, default: float, positive=False) -> float:
    value = meta.get(key, default)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or (positive and value <= 0):
        raise ModelFileError(
            f"{path}: meta key {key!r} must be a finite{' positive' if positive else ''} number, got {value!r}"
        )
    return float(value)


@dataclass(frozen=True)
class OutputMap:
    scale: float = DEFAULT_OUT_SCALE
    integer: bool = True
    limit: float = 20.0

    def command(self, y) -> tuple[float, float]:
        c = self.scale * np.asarray(y, dtype=float)
        if self.integer:
            c = np.rint(c)
        c = np.clip(c, -self.limit, self.limit)
        return float(c[0]), float(c[1])


@dataclass(frozen=True, eq=False)
class FFNNController:
    """A feed-forward net 8 -> ... -> 2; stateless (the state is always None)."""

    net: object
    genome: np.ndarray
    in_scale: np.ndarray
    in_offset: np.ndarray
    out: OutputMap
    inputs: str = "ir"  # INPUT_SIZES: what step()'s `raw` holds

    kind = "ffnn"

    def initial_state(self):
        return None

    def step(self, state, raw):
        x = np.asarray(raw, dtype=float) * self.in_scale + self.in_offset
        return state, self.out.command(self.net.forward(self.genome, x))

    def describe(self) -> str:
        return self.net.describe()


@dataclass(frozen=True, eq=False)
class ESNController:
    """An Echo State Network 8 -> reservoir -> 2; the state is the reservoir's (N,)."""

    model: ESNModel
    in_scale: np.ndarray
    in_offset: np.ndarray
    out: OutputMap
    inputs: str = "ir"  # INPUT_SIZES: what step()'s `raw` holds

    kind = "esn"

    def initial_state(self):
        """None: not started; the first step starts the reservoir from its first input."""
        return None

    def step(self, state, raw):
        u = np.asarray(raw, dtype=float) * self.in_scale + self.in_offset
        if state is None:
            state = self.model.start_state(u)  # warm on the first input (model.warmup steps)
        x, y = self.model.step(state, u)
        return x, self.out.command(y)

    def describe(self) -> str:
        return f"ESN {self.model.n_inputs}-{self.model.n}-{self.model.n_outputs}"


@dataclass(frozen=True)
class GoForwardController:
    """Thesis §3.6.1, Fig. 3.8: the hand-written go-forward behaviour, a constant command
    whatever the sensors say (the thesis gives no speed; ours is a parameter)."""

    left: float = 10.0
    right: float = 10.0

    kind = "go_forward"

    def initial_state(self):
        return None

    def step(self, state, raw):
        return state, (float(self.left), float(self.right))

    def describe(self) -> str:
        return f"go-forward ({self.left:g}, {self.right:g})"


@dataclass(frozen=True)
class BraitenbergController:
    """The hand-made Braitenberg avoider (braitenberg.py) behind the same step interface."""

    params: BraitenbergParams = BraitenbergParams()

    kind = "braitenberg"

    def initial_state(self):
        return None

    def step(self, state, raw):
        return state, braitenberg_command(raw, self.params)

    def describe(self) -> str:
        return "Braitenberg avoider"


def model_inputs(path, meta: dict) -> str:
    """The model file's input kind (meta "inputs", default "ir"); ModelFileError if unknown."""
    inputs = meta.get("inputs", "ir")
    if inputs not in INPUT_SIZES:
        raise ModelFileError(f"{path}: meta key 'inputs' must be one of {sorted(INPUT_SIZES)}, got {inputs!r}")
    return inputs


def load_controller(path, speed_limit: float = 20.0, warmup_steps: int = -1):
    """An FFNNController or ESNController from a model file with 2 outputs and the inputs
    its meta names: 8 IR readings (the default), the camera's 144 inputs or the ball's x
    (INPUT_SIZES). warmup_steps (ESN): -1 = the file's meta warmup_steps (WARMUP_STEPS
    when the file has none), 0 = start from a zero state, k = k steps. Every problem with
    the file is a ModelFileError whose message starts with its path."""
    if not (isinstance(warmup_steps, int) and warmup_steps >= -1):
        raise ValueError(f"warmup_steps must be an integer >= -1, got {warmup_steps!r}")
    kind, _, meta = load_model(path, expect_kind=CONTROLLER_KINDS)
    inputs = model_inputs(path, meta)
    n_in = INPUT_SIZES[inputs]
    if kind == "ffnn":
        net, genome, _ = load_ffnn(path, expect_inputs=n_in)
        model, n_out = (net, genome), net.n_outputs
    else:
        try:
            model, _ = ESNModel.load(path, expect_inputs=n_in, missing_warmup=WARMUP_STEPS)
            if warmup_steps >= 0:
                model = dataclasses.replace(model, warmup=warmup_steps)
        except ValueError as exc:
            if isinstance(exc, ModelFileError):
                raise
            raise ModelFileError(f"{path}: {exc}") from None
        n_out = model.n_outputs
    if n_out != 2:
        raise ModelFileError(
            f"{path}: wrong output count: the {kind} model has {n_out} outputs, a controller needs 2 (left, right)"
        )
    in_scale = meta_vector(path, meta, "in_scale", DEFAULT_IN_SCALE if inputs == "ir" else 1.0, n_in)
    in_offset = meta_vector(path, meta, "in_offset", 0.0, n_in)
    out = OutputMap(
        meta_number(path, meta, "out_scale", DEFAULT_OUT_SCALE, positive=True),
        bool(meta.get("integer_outputs", True)),
        float(speed_limit),
    )
    if kind == "ffnn":
        return FFNNController(*model, in_scale, in_offset, out, inputs)
    return ESNController(model, in_scale, in_offset, out, inputs)
