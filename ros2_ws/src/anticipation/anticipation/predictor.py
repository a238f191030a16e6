"""The anticipation module of thesis §3.2.1 / §3.3.3: a small feed-forward net from a wheel
command (left, right) to the heading change that command causes over one control step.
Pure numpy, no ROS; the net and the model file come from khepera_learning.

Model file: kind "ffnn", 2 inputs, 1 output (§3.3.3: "2 input nodes with linear
activation functions and one output node with hyperbolic tangent activation"), 0 or more
hidden units. Meta:
  in_scale, in_offset  net input x = command * in_scale + in_offset (default 1/20 and 0:
                       commands in [-20, 20] -> [-1, 1], "all parameters are normalised")
  out_scale            predicted heading change = out_scale * y, rad per step (required:
                       it fixes what the tanh output means)
  control_period_s     the step the model was trained for, s (checked against the
                       pipeline's when present: a heading change per step depends on it)

Which command the prediction is for (`PREDICTION_INPUTS`):
  "desired"   the controller's desired command of the previous step, A_{t-1} (§3.2.1: the
              module "predicts the variation in orientation from desired motor outputs").
              The correction then compares what the robot did with what the controller
              wanted, so the error falls to zero once alpha cancels the disturbance, as in
              Fig. 3.10 ("when the error becomes lower than eps, it barely raises again").
  "executed"  the command the robot reports executing (R/wheel_speeds), A*_{t-1} as in
              Fig. 3.2's caption. This prediction already contains alpha, so the error
              stays at the size of the disturbance and alpha runs on to its clamp.
The default is "desired" (the only reading under which Fig. 3.10 can happen).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from khepera_learning.model_io import ModelFileError, load_ffnn, save_ffnn

from .models import meta_number, meta_vector

N_COMMAND = 2
DEFAULT_IN_SCALE = 1.0 / 20.0
PREDICTION_INPUTS = ("desired", "executed")


@dataclass(frozen=True, eq=False)
class AnticipationModel:
    net: object
    genome: np.ndarray
    in_scale: np.ndarray
    in_offset: np.ndarray
    out_scale: float
    control_period_s: float | None = None

    def predict_many(self, commands) -> np.ndarray:
        """(B,) heading changes, rad per step, for commands (B, 2) in speed units."""
        c = np.asarray(commands, dtype=float)
        if c.ndim != 2 or c.shape[1] != N_COMMAND:
            raise ValueError(f"commands must have shape (B, 2), got {c.shape}")
        return self.out_scale * self.net.forward(self.genome, c * self.in_scale + self.in_offset)[:, 0]

    def predict(self, left: float, right: float) -> float:
        """Heading change, rad per step (counter-clockwise positive), of command (left, right)."""
        x = np.array([left, right], dtype=float) * self.in_scale + self.in_offset
        return float(self.out_scale * self.net.forward(self.genome, x)[0])

    def describe(self) -> str:
        return self.net.describe()


def load_anticipation(path, control_period_s: float | None = None) -> AnticipationModel:
    """An AnticipationModel from an ffnn model file with 2 inputs and 1 output; every
    problem is a ModelFileError whose message starts with the file's path. When both the
    file and the caller give a control period they must agree."""
    net, genome, meta = load_ffnn(path, expect_inputs=N_COMMAND)
    if net.n_outputs != 1:
        raise ModelFileError(
            f"{path}: wrong output count: the ffnn model has {net.n_outputs} outputs, "
            f"an anticipation model has 1 (the heading change)"
        )
    if "out_scale" not in meta:
        raise ModelFileError(f"{path}: missing meta key 'out_scale' (rad per step of the net's output)")
    model_period = None
    if "control_period_s" in meta:
        model_period = meta_number(path, meta, "control_period_s", 0.1, positive=True)
        if control_period_s is not None and abs(model_period - control_period_s) > 1e-9:
            raise ModelFileError(
                f"{path}: trained for a {model_period:g} s control step, the robot runs {control_period_s:g} s"
            )
    return AnticipationModel(
        net,
        genome,
        meta_vector(path, meta, "in_scale", DEFAULT_IN_SCALE, N_COMMAND),
        meta_vector(path, meta, "in_offset", 0.0, N_COMMAND),
        meta_number(path, meta, "out_scale", 1.0, positive=True),
        model_period,
    )


def save_anticipation(
    path, net, genome, out_scale: float, control_period_s: float, in_scale: float = DEFAULT_IN_SCALE, **meta
):
    """Write an anticipation model file that load_anticipation reads back."""
    return save_ffnn(
        path,
        net,
        genome,
        in_scale=in_scale,
        in_offset=0.0,
        out_scale=float(out_scale),
        control_period_s=float(control_period_s),
        quantity="heading change, rad per step, CCW",
        **meta,
    )


def prediction_stamp(command_stamp_s: float, prediction_input: str, control_period_s: float) -> float:
    """Stamp of the step whose observed heading change a prediction is for. The sim and the
    driver stamp a step's messages with its end time; an executed command (R/wheel_speeds)
    is stamped with the step it ran in, a desired command with the sensor reading it
    answers, so it runs in the NEXT step and is observed one period later."""
    if prediction_input == "executed":
        return command_stamp_s
    if prediction_input == "desired":
        return command_stamp_s + control_period_s
    raise ValueError(f"prediction input must be one of {PREDICTION_INPUTS}, got {prediction_input!r}")
