"""MPL (thesis §2.2.4, §4.2.2, Table 4.2): a random-projection rule learner.

Training: for each example (x_i, y_i), draw s distinct feature indices at random and add one
conjunctive rule "x matches x_i on these s features -> y_i" (§4.5.3: "the rule premises
involves a set of s = 4 pixels": one rule of s features per example, not s rules).

What the thesis leaves open, settled here (README.md):
  - matching: continuous inputs are quantised to bins of width `tolerance`
    (bin = floor(x / tolerance)); a rule matches when the input's bins equal the rule's bins
    on all its s features. Default tolerance 0.1 (ten bins over an input normalised to
    [0, 1], e.g. an HSB value).
  - the vote (vote="majority", the default): the output given by the most matching rules,
    each rule one vote (§4.2.2: "MPL can be viewed as a random projection-based
    classifier"; the keyboard teacher's commands are a few distinct classes). Ties go to
    the output that comes first in sorted order. vote="mean" averages the matching rules'
    outputs instead (for a teacher with continuous commands): on the keyboard
    demonstrations it answers a mix of "turn left" and "forward" votes with a command the
    teacher never gave, a wide arc that never brought the ball into view (README.md,
    "MPL: what was wrong").
  - no rule matching: the rules nearest in Hamming distance (the number of their s features
    whose bins differ from the input's) vote instead, by the same vote; exact matches are
    the distance-0 case of the same rule. no_match="zero" outputs zeros instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TOLERANCE = 0.1
NO_MATCH = ("nearest", "zero")
VOTES = ("majority", "mean")
VOTE = "majority"  # fit_mpl's default
FILE_VOTE = "mean"  # a model file without "vote" was written when the mean was the only vote
# predict() compares chunks of inputs against all rules; this bounds the (chunk, rules, s) array.
_CHUNK_ELEMENTS = 4_000_000


def quantise(X, tolerance: float) -> np.ndarray:
    return np.floor(np.asarray(X, dtype=float) / tolerance).astype(np.int64)


@dataclass(frozen=True, eq=False)
class MPLModel:
    """Rules: features (R, s) input indices, values (R, s) their quantised bins, outputs
    (R, n_outputs)."""

    features: np.ndarray
    values: np.ndarray
    outputs: np.ndarray
    n_inputs: int
    tolerance: float = TOLERANCE
    no_match: str = "nearest"
    meta: dict = field(default_factory=dict, compare=False)
    vote: str = VOTE

    def __post_init__(self):
        f = np.asarray(self.features, dtype=np.int64)
        v = np.asarray(self.values, dtype=np.int64)
        o = np.asarray(self.outputs, dtype=float)
        if o.ndim == 1:
            o = o[:, None]
        if f.ndim != 2 or v.shape != f.shape or o.ndim != 2 or len(o) != len(f) or len(f) == 0:
            raise ValueError(
                f"MPL needs features (R, s), values (R, s), outputs (R, n_outputs) with R >= 1; "
                f"got {f.shape}, {v.shape}, {o.shape}"
            )
        if f.min() < 0 or f.max() >= self.n_inputs:
            raise ValueError(f"MPL features must index inputs in [0, {self.n_inputs})")
        if not (self.tolerance > 0):
            raise ValueError(f"tolerance must be > 0, got {self.tolerance!r}")
        if self.no_match not in NO_MATCH:
            raise ValueError(f"no_match must be one of {NO_MATCH}, got {self.no_match!r}")
        if self.vote not in VOTES:
            raise ValueError(f"vote must be one of {VOTES}, got {self.vote!r}")
        object.__setattr__(self, "features", f)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "outputs", o)

    @property
    def n_rules(self) -> int:
        return len(self.features)

    @property
    def s(self) -> int:
        return self.features.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.outputs.shape[1]

    def distances(self, X) -> np.ndarray:
        """(T, R): per input and rule, how many of the rule's s features differ in bin."""
        X = self._inputs(X)
        Q = quantise(X, self.tolerance)
        return (Q[:, self.features] != self.values).sum(axis=2)

    def _inputs(self, X):
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_inputs:
            raise ValueError(f"inputs must have shape (T, {self.n_inputs}) for this MPL, got {X.shape}")
        return X

    def _classes(self):
        """(distinct outputs (K, n_outputs) in sorted order, one-hot (R, K) of each rule's)."""
        classes, which = np.unique(self.outputs, axis=0, return_inverse=True)
        return classes, np.eye(len(classes))[np.ravel(which)]

    def predict(self, X) -> np.ndarray:
        """The vote (T, n_outputs) for inputs X (T, n_inputs)."""
        return self.vote_with_voters(X)[0]

    def vote_with_voters(self, X):
        """(the vote (T, n_outputs), the voting rules' distance (T,), how many rules voted
        (T,)) for inputs X (T, n_inputs); distance 0 = the rules that match exactly."""
        X = self._inputs(X)
        out = np.zeros((len(X), self.n_outputs))
        dist, count = np.zeros(len(X), dtype=np.int64), np.zeros(len(X), dtype=np.int64)
        step = max(1, _CHUNK_ELEMENTS // max(1, self.n_rules * self.s))
        classes, onehot = self._classes() if self.vote == "majority" else (None, None)
        for a in range(0, len(X), step):
            d = self.distances(X[a : a + step])
            dmin = d.min(axis=1, keepdims=True)
            voters = (d == dmin).astype(float)
            if self.vote == "majority":
                y = classes[np.argmax(voters @ onehot, axis=1)]  # argmax: the first on a tie
            else:
                y = voters @ self.outputs / voters.sum(axis=1, keepdims=True)
            if self.no_match == "zero":
                y[dmin[:, 0] > 0] = 0.0
            out[a : a + step] = y
            dist[a : a + step], count[a : a + step] = dmin[:, 0], voters.sum(axis=1)
        return out, dist, count

    def save(self, path, **meta):
        """An mpl model file: features, values, outputs; meta n_inputs, s, tolerance,
        no_match, vote, n_outputs plus the caller's keys."""
        from .model_io import save_model

        base = dict(
            n_inputs=int(self.n_inputs),
            s=self.s,
            tolerance=float(self.tolerance),
            no_match=self.no_match,
            vote=self.vote,
            n_outputs=self.n_outputs,
        )
        return save_model(
            path,
            "mpl",
            dict(features=self.features, values=self.values, outputs=self.outputs),
            {**self.meta, **meta, **base},
        )

    @classmethod
    def load(cls, path, expect_inputs=None) -> "MPLModel":
        """The model of an mpl model file (its meta as .meta)."""
        from .model_io import ModelFileError, load_model

        _, a, meta = load_model(path, expect_kind="mpl", expect_inputs=expect_inputs)
        try:
            return cls(
                a["features"],
                a["values"],
                a["outputs"],
                int(meta["n_inputs"]),
                float(meta.get("tolerance", TOLERANCE)),
                meta.get("no_match", "nearest"),
                meta,
                meta.get("vote", FILE_VOTE),
            )
        except (TypeError, ValueError) as e:
            raise ModelFileError(f"{path}: not a valid MPL ({e})") from None


def fit_mpl(
    X, Y, s: int = 4, seed=0, tolerance: float = TOLERANCE, no_match: str = "nearest", vote: str = VOTE
) -> MPLModel:
    """One rule per example: s distinct random features (np.random.default_rng(seed)), the
    example's bins on them, and its output."""
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or len(X) == 0 or Y.ndim != 2 or len(Y) != len(X):
        raise ValueError(f"fit_mpl needs X (T, D) and Y (T, n_outputs) with T >= 1, got {X.shape} and {Y.shape}")
    D = X.shape[1]
    if not (isinstance(s, (int, np.integer)) and 1 <= s <= D):
        raise ValueError(f"s must be an integer in [1, {D}] (the number of inputs), got {s!r}")
    rng = np.random.default_rng(seed)
    # s distinct indices per example: the first s of a random permutation of the D inputs.
    features = np.argsort(rng.random((len(X), D)), axis=1)[:, :s]
    values = quantise(X[np.arange(len(X))[:, None], features], tolerance)
    return MPLModel(
        features,
        values,
        Y.copy(),
        D,
        float(tolerance),
        no_match,
        dict(seed=None if seed is None else int(seed) if np.isscalar(seed) else None),  # type: ignore[arg-type]
        vote,
    )
