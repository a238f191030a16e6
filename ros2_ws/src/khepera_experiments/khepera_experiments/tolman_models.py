"""Controller files of the Tolman experiments (khepera_learning.model_io, .npz, no pickle):

  esn   w_in (n, 8), w (n, n), w_out (2, n + 1) (last column: bias), or (2, n + 8 + 1)
        with meta readout_inputs true (the readout on [x, u, 1], ours); meta n, density,
        spectral_radius, seed, in_scale, out_scale, task, leak (absent: 1)
  ffnn  genome (18,) (8 -> 2, per output its inputs then its bias: the batch FFNN(0)
        layout); meta n_inputs 8, hidden [], n_outputs 2, in_scale, out_scale
  neat  one compiled net (khepera_batch.neat_net.NeatNets with G = 1): slot_ptr,
        in_slot, out_slot, eval_ptr, eval_slot, eval_bias, eval_resp, link_ptr, link_src,
        link_w; meta n_inputs 8, n_outputs 2, in_scale, out_scale, n_hidden

`load_controller(path)` -> a TolmanController whose `evaluate(...)` runs it on combs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from khepera_learning.model_io import ModelFileError, load_model, save_model
from khepera_batch import ESN, FFNN, Reservoir
from khepera_batch.neat_net import NeatNets, run_neat_episodes

NEAT_ARRAYS = (
    "slot_ptr",
    "in_slot",
    "out_slot",
    "eval_ptr",
    "eval_slot",
    "eval_bias",
    "eval_resp",
    "link_ptr",
    "link_src",
    "link_w",
)
KINDS = ("esn", "ffnn", "neat")


@dataclass
class TolmanController:
    kind: str
    family: object  # ESN / FFNN (batch families) or NeatNets
    genome: np.ndarray | None  # (1, n_weights) for the batch families
    meta: dict

    def runner(self):
        """(runner, controller, genomes) for tolman_task.evaluate."""
        if self.kind == "neat":
            return _neat_runner, self.family, None
        return None, self.family, self.genome


def _neat_runner(ws, nets, genomes, **kw):
    return run_neat_episodes(ws, nets, **kw)


def save_esn(path, esn: ESN, genome, reservoir_seed: int, **meta):
    res = esn.reservoirs[0]
    w_out = np.asarray(genome, dtype=float).reshape(2, res.n + (8 if esn.readout_inputs else 0) + 1)
    return save_model(
        path,
        "esn",
        {"w_in": res.w_in, "w": res.w, "w_out": w_out},
        {
            "n": res.n,
            "n_inputs": 8,
            "seed": int(reservoir_seed),
            "in_scale": esn.in_scale,
            "out_scale": esn.out_scale,
            "task": "tolman",
            **({"leak": esn.leak} if esn.leak != 1.0 else {}),
            **({"readout_inputs": True} if esn.readout_inputs else {}),
            **meta,
        },
    )


def save_ffnn0(path, ffnn: FFNN, genome, **meta):
    return save_model(
        path,
        "ffnn",
        {"genome": np.asarray(genome, dtype=float).reshape(-1)},
        {
            "n_inputs": 8,
            "hidden": [],
            "n_outputs": 2,
            "in_scale": ffnn.in_scale,
            "out_scale": ffnn.out_scale,
            "task": "tolman",
            **meta,
        },
    )


def save_neat(path, nets: NeatNets, index: int = 0, **meta):
    """Net `index` of a compiled generation, renumbered to start at slot 0."""
    s0, s1 = nets.slot_ptr[index], nets.slot_ptr[index + 1]
    e0, e1 = nets.eval_ptr[index], nets.eval_ptr[index + 1]
    l0, l1 = nets.link_ptr[e0], nets.link_ptr[e1]
    arrays = {
        "slot_ptr": np.array([0, s1 - s0]),
        "in_slot": nets.in_slot[index : index + 1] - s0,
        "out_slot": nets.out_slot[index : index + 1] - s0,
        "eval_ptr": np.array([0, e1 - e0]),
        "eval_slot": nets.eval_slot[e0:e1] - s0,
        "eval_bias": nets.eval_bias[e0:e1],
        "eval_resp": nets.eval_resp[e0:e1],
        "link_ptr": nets.link_ptr[e0 : e1 + 1] - l0,
        "link_src": nets.link_src[l0:l1] - s0,
        "link_w": nets.link_w[l0:l1],
    }
    return save_model(
        path,
        "neat",
        arrays,
        {
            "n_inputs": 8,
            "n_outputs": 2,
            "in_scale": nets.in_scale,
            "out_scale": nets.out_scale,
            "task": "tolman",
            "n_hidden": int(nets.n_hidden()[index]),
            **meta,
        },
    )


def _fail(path, what):
    raise ModelFileError(f"{path}: {what}")


def load_controller(path) -> TolmanController:
    """A Tolman controller file; ModelFileError naming the file and what is wrong."""
    kind, a, meta = load_model(path, expect_kind=KINDS, expect_inputs=8)
    for k in ("in_scale", "out_scale"):
        if not isinstance(meta.get(k), (int, float)) or not np.isfinite(meta[k]) or meta[k] <= 0:
            _fail(path, f"meta {k!r} must be a number > 0, got {meta.get(k)!r}")
    sc = dict(in_scale=float(meta["in_scale"]), out_scale=float(meta["out_scale"]))
    if kind == "esn":
        ri = meta.get("readout_inputs", False)
        if not isinstance(ri, bool):
            _fail(path, f"meta 'readout_inputs' must be true or false, got {ri!r}")
        width = a["w"].shape[0] + (8 if ri else 0) + 1
        if a["w_out"].shape != (2, width):
            _fail(
                path,
                f"a Tolman ESN has 2 outputs on [x, {'u, ' if ri else ''}1]: w_out must be (2, {width}), "
                f"is {a['w_out'].shape}",
            )
        leak = meta.get("leak", 1.0)  # absent: the thesis' update
        if not (isinstance(leak, (int, float)) and 0 < leak <= 1):
            _fail(path, f"meta 'leak' must be a number in (0, 1], got {leak!r}")
        esn = ESN(Reservoir(a["w_in"].astype(float), a["w"].astype(float)), leak=float(leak), readout_inputs=ri, **sc)
        return TolmanController(kind, esn, a["w_out"].astype(float).reshape(1, -1), meta)
    if kind == "ffnn":
        if list(meta["hidden"]) != [] or meta["n_outputs"] != 2:
            _fail(
                path,
                f"a Tolman feed-forward controller is 8 -> 2 with no hidden layer, got hidden "
                f"{meta['hidden']}, {meta['n_outputs']} outputs",
            )
        return TolmanController(kind, FFNN(0, **sc), a["genome"].astype(float).reshape(1, -1), meta)
    for n in NEAT_ARRAYS:
        if n not in a:
            _fail(path, f"missing array {n!r}; arrays: {', '.join(sorted(a))}")
    n_slots = int(a["slot_ptr"][-1]) if a["slot_ptr"].shape == (2,) else -1
    n_eval = len(a["eval_slot"])
    checks = [
        (
            a["slot_ptr"].shape == (2,) and a["slot_ptr"][0] == 0 and n_slots >= 10,
            "slot_ptr must be [0, n_slots >= 10]",
        ),
        (a["in_slot"].shape == (1, 8) and a["out_slot"].shape == (1, 2), "in_slot (1, 8) and out_slot (1, 2)"),
        (a["eval_ptr"].shape == (2,) and list(a["eval_ptr"]) == [0, n_eval], "eval_ptr must be [0, n_evaluated]"),
        (len(a["eval_bias"]) == n_eval and len(a["eval_resp"]) == n_eval, "eval_bias/eval_resp length"),
        (
            len(a["link_ptr"]) == n_eval + 1
            and a["link_ptr"][0] == 0
            and np.all(np.diff(a["link_ptr"]) >= 0)
            and a["link_ptr"][-1] == len(a["link_src"]) == len(a["link_w"]),
            "link_ptr / link_src / link_w",
        ),
    ]
    for ok, what in checks:
        if not ok:
            _fail(path, f"inconsistent neat arrays: {what}")
    for n in ("in_slot", "out_slot", "eval_slot", "link_src"):
        v = a[n]
        if v.size and (v.min() < 0 or v.max() >= n_slots):
            _fail(path, f"inconsistent neat arrays: {n} indexes slots outside [0, {n_slots})")
    nets = NeatNets(
        *(np.ascontiguousarray(a[n].astype(np.int64 if a[n].dtype.kind in "iu" else float)) for n in NEAT_ARRAYS), **sc
    )
    return TolmanController(kind, nets, None, meta)
