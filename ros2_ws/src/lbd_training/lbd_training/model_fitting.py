"""Fitting the chapter 4 controllers to demonstrations (pure numpy; the models are
khepera_learning's, one definition shared with the batch engine and the controller node).

Models (Tables 4.1, 4.2; §2.3.4, §4.3.2):
  esn   reservoir N, density rho, damping (spectral radius); inputs U[-1, 1], reservoir
        U[-0.5, 0.5], tanh; readout reservoir + bias -> 2 tanh outputs by linear
        regression of atanh(y*) (*thesis silent: atanh targets, so that the tanh output
        reproduces y*), after `washout` steps of each episode (*default 0: a demonstration
        episode is short), ridge (*default "auto": chosen per reservoir from
        khepera_learning.esn.RIDGE_GRID by blocked cross-validation on the training
        episodes alone, esn.select_ridge; a number fixes it, 0 is §2.2.2's plain
        (X^T X)^-1 X^T Y; the bias is not penalised, as ReservoirPy's Ridge). Each episode
        drives the reservoir from the state it reaches holding its first input for
        `warmup` steps (*default esn.WARMUP_STEPS, the controller's start: no zero-state
        transient in training that the controller never sees, and no start jolt).
        Camera ESNs: W_in scaled by input_scaling (*default "auto": chosen per reservoir
        from INPUT_SCALING_GRID by the same blocked cross-validation, jointly with the
        ridge, select_input_scaling; 1 is Table 4.2's U[-1, 1]).
        readout (*a variant, not the thesis'): "regression" (default, §4.3-4.5: the readout
        regresses the command) or "key": one output per distinct command of the training
        demonstrations (teacher_keys), fitted to one-hot targets, the model driving the
        key of the largest output; ridge and input scaling chosen by the same blocked
        cross-validation with held-out key accuracy as the criterion (select_key_scaling).
  resn  the same with density 0 (no recurrence, Table 4.2's rESN).
  nn    feed-forward net, `hidden` tanh units (0 in task 1, 100 in task 2), weights
        U[-1, 1], on-line back-propagation (`iterations`, learning rate 1e-2, Table 4.1).
  mpl   khepera_learning.mpl: s features per rule (Table 4.2: 4), majority vote; the
        quantisation tolerance (*thesis silent) "auto" by default: chosen from
        MPL_TOLERANCE_GRID by blocked cross-validation on the training samples
        (select_mpl_tolerance), like the ESN's ridge. The vote is not chosen so: an MSE
        criterion prefers the mean vote, whose blended commands the teacher never gave.
        s "auto" (*a variant, not the thesis' s = 4): s and the tolerance chosen together
        from MPL_S_GRID x MPL_TOLERANCE_GRID by the same blocked cross-validation, with
        held-out key accuracy as the criterion (select_mpl_s: the MPL votes a teacher key,
        as the key readout does; khepera_learning README, "MPL: what was wrong").
Error = mean over samples and both outputs of (h(x) - y*)^2 on the /20-scaled commands
(*the thesis writes a sum and calls it a mean; the mean is what its magnitudes fit).
Repetitions: 11 (§4.2.3), seed k of `seeds_from(seed, 11)` draws run k's reservoir or
initial weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from khepera_learning.esn import (
    CV_FOLDS,
    WARMUP_STEPS,
    ESNModel,
    Reservoir,
    blocked_folds,
    select_key_ridge,
    select_ridge,
)
from khepera_learning.ffnn import FFNN, train_backprop

from .dataset import IR_SCALE, OUT_SCALE

MODELS = ("esn", "resn", "nn", "mpl")
READOUTS = ("regression", "key")  # the ESN readout: the thesis' regression, or a key choice
# Table 4.1 (task 1, IR inputs) and Table 4.2 (task 2, camera inputs).
DEFAULTS = {
    "ir": {
        "esn": dict(n=20, density=0.1, damping=0.9),
        "resn": dict(n=20, density=0.0, damping=0.9),
        "nn": dict(hidden=0, iterations=10_000, learning_rate=1e-2),
        "mpl": dict(s=4, tolerance="auto"),
    },
    "image": {
        "esn": dict(n=100, density=0.05, damping=0.8, input_scaling="auto"),
        "resn": dict(n=100, density=0.0, damping=0.8, input_scaling="auto"),
        "nn": dict(hidden=100, iterations=1000, learning_rate=1e-2),
        "mpl": dict(s=4, tolerance="auto"),
    },
    "ball_x": {
        "esn": dict(n=100, density=0.05, damping=0.8),
        "resn": dict(n=100, density=0.0, damping=0.8),
        "nn": dict(hidden=100, iterations=1000, learning_rate=1e-2),
        "mpl": dict(s=1, tolerance="auto"),
    },
}
# Input scaling candidates for the camera ESNs (W_in = scaling x U[-1, 1]; *Table 4.2's
# U[-1, 1] is 1). 144 inputs near 0.33 each drive a unit with W_in u of sd 2.9 at scaling
# 1: 53 % of the reservoir states beyond |0.95| on the demonstrations, so the readout sees
# nearly binary units; 0.3 leaves 6 %, 0.1 none. Chosen per reservoir by blocked
# cross-validation on the training set with its ridge (select_input_scaling).
INPUT_SCALING_GRID = (1.0, 0.3, 0.1)
# MPL tolerance candidates (bin widths on inputs in [0, 1]: 50 bins ... 2).
MPL_TOLERANCE_GRID = (0.02, 0.05, 0.1, 0.2, 0.5)
# MPL pixels-per-rule candidates for s "auto" (*the thesis fixes s = 4; 32 of the 144 inputs
# is the largest tried: beyond it few rules match a new image exactly).
MPL_S_GRID = (1, 2, 4, 8, 16, 32)


def seeds_from(seed: int, n: int) -> list:
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


def commands_of(Y) -> np.ndarray:
    """The wheel commands (integer units) of /OUT_SCALE-scaled outputs, as the controller
    rounds them (anticipation.models.OutputMap)."""
    return np.rint(OUT_SCALE * np.asarray(Y, dtype=float)).astype(int)


def teacher_keys(Ys):
    """(keys, labels): the distinct commands of the demonstrations (K, 2) in /OUT_SCALE units,
    most frequent first (a tie: the smaller command first), and per episode each sample's
    key index. The teacher presses keys, so its commands are a few values, not a continuum."""
    C = [commands_of(y) for y in Ys]
    uniq, inv, counts = np.unique(np.concatenate(C), axis=0, return_inverse=True, return_counts=True)
    order = np.lexsort((*uniq.T[::-1], -counts))  # most frequent first
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    labels, inv, a = [], rank[np.asarray(inv).reshape(-1)], 0
    for c in C:
        labels.append(inv[a : a + len(c)].astype(np.int64))
        a += len(c)
    return uniq[order] / OUT_SCALE, labels


def key_accuracy(predict, Xs, Ys) -> float:
    """Share of samples whose command (the output rounded as the controller rounds it)
    equals the teacher's command on both wheels."""
    hits, count = 0, 0
    for X, Y in zip(Xs, Ys):
        hits += int(np.sum(np.all(commands_of(predict(X)) == commands_of(Y), axis=1)))
        count += len(Y)
    return hits / count if count else float("nan")


def mse_of(predict, Xs, Ys) -> float:
    """Mean squared error over every sample and output of the episodes."""
    err, count = 0.0, 0
    for X, Y in zip(Xs, Ys):
        e = predict(X) - Y
        err += float(np.sum(e * e))
        count += e.size
    return err / count if count else float("nan")


@dataclass
class Fitted:
    kind: str
    seed: int
    model: object  # ESNModel, (FFNN, genome) or an MPL model
    settings: dict

    def predict(self, X):
        """Outputs for one episode's inputs (T, d) (an ESN from a zero state)."""
        if self.kind in ("esn", "resn"):
            return self.model.run(X)
        if self.kind == "nn":
            net, g = self.model
            return net.forward(g, X)
        return self.model.predict(X)

    def save(self, path, inputs: str, extra_meta: dict):
        meta = dict(
            extra_meta,
            trained_kind=self.kind,
            inputs=inputs,
            train_seed=self.seed,
            **self.settings,
            in_scale=IR_SCALE if inputs == "ir" else 1.0,
            in_offset=0.0,
            out_scale=OUT_SCALE,
            integer_outputs=True,
        )
        if self.kind in ("esn", "resn"):
            return self.model.save(path, **meta)
        if self.kind == "nn":
            from khepera_learning.model_io import save_ffnn

            net, g = self.model
            return save_ffnn(path, net, g, **meta)
        return self.model.save(path, **meta)


def fit(kind: str, Xs, Ys, seed: int, settings: dict) -> Fitted:
    """One model of `kind` fitted to the episodes (Xs, Ys) with run seed `seed`."""
    d = Xs[0].shape[1]
    if kind in ("esn", "resn"):
        return fit_esn(kind, Xs, Ys, seed, settings)
    if kind == "nn":
        net = FFNN(d, settings["hidden"], 2, "tanh")
        rng = np.random.default_rng(seed)
        g0 = net.init_genome(rng)
        X, Y = np.concatenate(Xs), np.concatenate(Ys)
        g, _ = train_backprop(net, g0, X, Y, int(settings["iterations"]), settings["learning_rate"], rng)
        return Fitted(kind, seed, (net, g), dict(settings))
    if kind == "mpl":
        try:
            from khepera_learning import mpl
        except ImportError:
            raise ValueError("model 'mpl' needs khepera_learning.mpl, which is not installed") from None
        X, Y = np.concatenate(Xs), np.concatenate(Ys)
        out = dict(settings)
        s, tolerance = settings["s"], settings.get("tolerance", mpl.TOLERANCE)
        if s == "auto":
            tols = MPL_TOLERANCE_GRID if tolerance == "auto" else (float(tolerance),)
            s, tolerance, curve = select_mpl_s(X, Y, seed, tol_grid=tols)
            out.update(
                s=s,
                s_selection="blocked-cv-key-accuracy",
                s_grid=mpl_s_grid(X.shape[1]),
                s_tolerance_grid=list(tols),
                s_val_key_accuracy=curve,
                s_folds=CV_FOLDS,
                tolerance=tolerance,
            )
        elif tolerance == "auto":
            tolerance, curve = select_mpl_tolerance(X, Y, s, seed)
            out.update(
                tolerance=tolerance,
                tolerance_selection="blocked-cv",
                tolerance_grid=list(MPL_TOLERANCE_GRID),
                tolerance_val_mse=curve,
                tolerance_folds=CV_FOLDS,
            )
        model = mpl.fit_mpl(X, Y, s=s, seed=seed, tolerance=tolerance, vote=settings.get("vote", mpl.VOTE))
        return Fitted(kind, seed, model, out)
    raise ValueError(f"unknown model {kind!r} (one of {MODELS})")


def held_out_blocks(fit_predict, X, Y, folds: int = CV_FOLDS):
    """(prediction, targets) of each of the `folds` contiguous blocks of (X, Y), the block
    predicted by fit_predict(X_rest, Y_rest, X_block) (a model fitted on the other blocks)."""
    for block in blocked_folds(len(X), folds):
        rest = np.ones(len(X), dtype=bool)
        rest[block] = False
        yield fit_predict(X[rest], Y[rest], X[block]), Y[block]


def blocked_cv_mse(fit_predict, X, Y, folds: int = CV_FOLDS) -> float:
    """MSE pooled over the held-out blocks (held_out_blocks)."""
    sse = 0.0
    for P, T in held_out_blocks(fit_predict, X, Y, folds):
        e = P - T
        sse += float(np.sum(e * e))
    return sse / Y.size


def select_mpl_tolerance(X, Y, s: int, seed, grid=MPL_TOLERANCE_GRID, folds: int = CV_FOLDS):
    """(tolerance, validation MSE per grid value): the grid value whose MPL (the same seed's
    rule draw) predicts held-out time blocks of the training samples best (the smallest on
    a tie)."""
    from khepera_learning import mpl

    curve = [
        blocked_cv_mse(lambda Xa, Ya, Xb: mpl.fit_mpl(Xa, Ya, s=s, seed=seed, tolerance=t).predict(Xb), X, Y, folds)
        for t in grid
    ]
    return float(grid[int(np.argmin(curve))]), curve


def blocked_cv_key_accuracy(fit_predict, X, Y, folds: int = CV_FOLDS) -> float:
    """Share of samples, pooled over the held-out blocks (held_out_blocks), whose predicted
    command (rounded as the controller rounds it) is the teacher's on both wheels."""
    hits = sum(
        int(np.sum(np.all(commands_of(P) == commands_of(T), axis=1)))
        for P, T in held_out_blocks(fit_predict, X, Y, folds)
    )
    return hits / len(X)


def mpl_s_grid(n_inputs: int, s_grid=MPL_S_GRID) -> list:
    """The s of the grid that fit n_inputs inputs (a rule's s features are distinct)."""
    return [int(s) for s in s_grid if s <= n_inputs]


def select_mpl_s(X, Y, seed, s_grid=MPL_S_GRID, tol_grid=MPL_TOLERANCE_GRID, folds: int = CV_FOLDS):
    """(s, tolerance, held-out key accuracy [s][tolerance]): the pair whose MPL (the same
    seed's rule draw) gives the teacher's command on the most held-out time blocks of the
    training samples (the smallest s, then the smallest tolerance, on a tie). Only s that
    fit the inputs are tried."""
    from khepera_learning import mpl

    grid = mpl_s_grid(X.shape[1], s_grid)
    curve = [
        [
            blocked_cv_key_accuracy(
                lambda Xa, Ya, Xb: mpl.fit_mpl(Xa, Ya, s=s, seed=seed, tolerance=t).predict(Xb), X, Y, folds
            )
            for t in tol_grid
        ]
        for s in grid
    ]
    i, j = np.unravel_index(int(np.argmax(curve)), (len(grid), len(tol_grid)))  # argmax: the first maximum
    return int(grid[i]), float(tol_grid[j]), curve


def scaled_reservoir(res: Reservoir, scaling: float) -> Reservoir:
    """The reservoir with W_in multiplied by `scaling` (W unchanged: the same draw)."""
    return Reservoir(res.w_in * float(scaling), res.w, res.density, res.spectral_radius, res.seed)


def select_input_scaling(res, Xs, Ys, washout, warmup, grid=INPUT_SCALING_GRID):
    """(scaling, its RidgeSelection, best validation MSE per grid value): for each scaling
    of this reservoir's W_in, select_ridge's blocked cross-validation on the training
    episodes; the scaling whose best ridge predicts the held-out blocks best wins (the
    first of the grid on a tie). Nothing but the demonstrations is looked at."""
    sels = [
        select_ridge(scaled_reservoir(res, c), Xs, Ys, washout=washout, targets="atanh", warmup=warmup) for c in grid
    ]
    curve = [min(s.val_mse) for s in sels]
    best = int(np.argmin(curve))
    return float(grid[best]), sels[best], curve


def select_key_scaling(res, Xs, labels, n_keys, washout, warmup, grid=INPUT_SCALING_GRID):
    """(scaling, its KeySelection, best held-out key accuracy per grid value): as
    select_input_scaling, the criterion the key accuracy (the highest wins, the first of
    the grid on a tie)."""
    sels = [
        select_key_ridge(scaled_reservoir(res, c), Xs, labels, n_keys, washout=washout, warmup=warmup) for c in grid
    ]
    curve = [max(s.val_accuracy) for s in sels]
    best = int(np.argmax(curve))
    return float(grid[best]), sels[best], curve


def fit_esn_keys(res, Xs, Ys, settings, out) -> ESNModel:
    """A key readout on reservoir `res` (W_in unscaled): the demonstrations' keys, ridge and
    input scaling by blocked cross-validation on key accuracy ("auto"), each choice and its
    curve recorded in `out` (the model file's meta)."""
    washout, warmup = out.get("washout", 0), out["warmup"]
    keys, labels = teacher_keys(Ys)
    ridge, scaling = settings.get("ridge", "auto"), settings.get("input_scaling", 1.0)
    out.update(
        readout="key",
        key_commands=commands_of(keys).tolist(),
        key_counts=[int(sum(np.sum(lab == k) for lab in labels)) for k in range(len(keys))],
    )
    if scaling == "auto":
        scaling, sel, curve = select_key_scaling(res, Xs, labels, len(keys), washout, warmup)
        out.update(
            input_scaling=scaling,
            input_scaling_selection="blocked-cv-key-accuracy",
            input_scaling_grid=list(INPUT_SCALING_GRID),
            input_scaling_val_key_accuracy=curve,
        )
        if ridge == "auto":
            out.update(sel.meta())
            ridge = sel.ridge
    if float(scaling) != 1.0:
        res = scaled_reservoir(res, scaling)
    if ridge == "auto":
        sel = select_key_ridge(res, Xs, labels, len(keys), washout=washout, warmup=warmup)
        out.update(sel.meta())
        ridge = sel.ridge
    out["ridge"] = float(ridge)
    return ESNModel.fit_keys(res, Xs, labels, keys, washout=washout, ridge=ridge, warmup=warmup)


def fit_esn(kind, Xs, Ys, seed, settings) -> Fitted:
    """An ESN (or rESN: density 0) on run seed `seed`'s reservoir; settings["ridge"] "auto"
    is chosen by select_ridge on (Xs, Ys) for this reservoir, settings["input_scaling"]
    "auto" (with it) by select_input_scaling, and each choice with its validation curve
    goes into the settings (and so into the model file's meta). The model file holds the
    scaled W_in, so every loader runs it unchanged."""
    density = 0.0 if kind == "resn" else settings["density"]
    washout, warmup = settings.get("washout", 0), settings.get("warmup", WARMUP_STEPS)
    res = Reservoir.random(settings["n"], density, settings["damping"], n_inputs=Xs[0].shape[1], seed=seed)
    out = dict(settings, density=density, warmup=warmup)
    readout = settings.get("readout", "regression")
    if readout not in READOUTS:
        raise ValueError(f"readout must be one of {READOUTS}, got {readout!r}")
    if readout == "key":
        return Fitted(kind, seed, fit_esn_keys(res, Xs, Ys, settings, out), out)
    ridge, scaling = settings.get("ridge", "auto"), settings.get("input_scaling", 1.0)
    if scaling == "auto":
        scaling, sel, curve = select_input_scaling(res, Xs, Ys, washout, warmup)
        out.update(
            input_scaling=scaling,
            input_scaling_selection="blocked-cv",
            input_scaling_grid=list(INPUT_SCALING_GRID),
            input_scaling_val_mse=curve,
        )
        if ridge == "auto":
            out.update(sel.meta())
            ridge = sel.ridge
    if float(scaling) != 1.0:
        res = scaled_reservoir(res, scaling)
    if ridge == "auto":
        sel = select_ridge(res, Xs, Ys, washout=washout, targets="atanh", warmup=warmup)
        out.update(sel.meta())
        ridge = sel.ridge
    model = ESNModel.fit(res, Xs, Ys, washout=washout, ridge=ridge, targets="atanh", warmup=warmup)
    return Fitted(kind, seed, model, out)


def repeat(kind, train, test, seeds, settings):
    """Fit once per seed: [(Fitted, train_mse, test_mse or nan)]."""
    out = []
    for s in seeds:
        f = fit(kind, train[0], train[1], s, settings)
        out.append((f, mse_of(f.predict, *train), mse_of(f.predict, *test) if test and test[0] else float("nan")))
    return out
