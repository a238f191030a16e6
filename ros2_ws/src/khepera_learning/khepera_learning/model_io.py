"""Model files: one .npz (numpy's zip of .npy arrays), never pickled.

A model file holds the model's arrays under documented names plus one array `meta_json`:
a 0-d unicode array with the JSON text {"format": "khepera_learning.model",
"format_version": 1, "kind": KIND, "meta": {...}}. Files are read with
allow_pickle=False, so a model file cannot run code; an object array inside is refused.

Kinds and what load_model checks (README.md, "Model files"):
  ffnn: genome (n_weights,); meta n_inputs, hidden, n_outputs[, out_activation]
  esn:  w_in (n, n_inputs), w (n, n), w_out (n_outputs, n + 1 [+ n_inputs if
        meta readout_inputs]); meta n, density, spectral_radius, seed, ...; a key readout
        (meta readout "key") also keys (n_outputs of w_out, d): the key each row scores
  mpl:  features (R, s) int, values (R, s), outputs (R, n_outputs); meta n_inputs, s, tolerance
  neat: arrays as its writer documents; meta n_inputs (checked when present)
Every error is a ModelFileError whose message starts with the file's path.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

FORMAT = "khepera_learning.model"
FORMAT_VERSION = 1
KINDS = ("ffnn", "esn", "mpl", "neat")
META_ARRAY = "meta_json"


class ModelFileError(ValueError):
    """A model file that is missing, unreadable or inconsistent; the message names the file."""


def json_default(v):
    """json.dumps' `default`: numpy scalars and arrays as Python values (model files'
    meta, campaign settings and run results); anything else is not JSON-able."""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON-able")


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (np.ndarray, np.generic)):
        try:
            return _jsonable(json_default(v))
        except TypeError:
            return v
    return v


def save_model(path, kind: str, arrays: dict, meta: dict) -> Path:
    """Write a model file atomically (a temporary file renamed over `path`); returns the path.
    arrays: name -> numeric array (no object arrays); meta: JSON-able dict."""
    path = Path(path)
    if kind not in KINDS:
        raise ValueError(f"unknown model kind {kind!r}; kinds: {', '.join(KINDS)}")
    if META_ARRAY in arrays:
        raise ValueError(f"array name {META_ARRAY!r} is reserved for the metadata")
    out: dict = {}  # name -> array (np.savez's keywords)
    for name, a in arrays.items():
        a = np.asarray(a)
        if a.dtype.hasobject or a.dtype.kind not in "biuf":
            raise ValueError(f"array {name!r} must be numeric (bool, int or float), got dtype {a.dtype}")
        out[str(name)] = a
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind, "meta": _jsonable(dict(meta))}
    out[META_ARRAY] = np.array(json.dumps(doc, allow_nan=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **out)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _fail(path, what):
    raise ModelFileError(f"{path}: {what}")


def read_npz(path, what="model file") -> dict:
    """All arrays of an .npz read with allow_pickle=False; ModelFileError naming the file
    when it is missing, not an npz (or truncated), or holds a pickled object."""
    path = Path(path)
    if not path.exists():
        _fail(path, f"no such {what}")
    if path.is_dir():
        _fail(path, f"is a directory, not a {what}")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as e:
        _fail(path, f"cannot be read ({e})")
    if head[:2] != b"PK":
        _fail(path, f"not an npz {what} (no zip header" + ("; the file is empty)" if not head else ")"))
    arrays = {}
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            _fail(path, f"not an npz {what}")
        with z:
            for name in z.files:
                try:
                    arrays[name] = z[name]
                except ValueError as e:
                    if "pickle" in str(e).lower() or "object" in str(e).lower():
                        _fail(path, f"array {name!r} holds a pickled object: refused (model files must not run code)")
                    _fail(path, f"array {name!r} cannot be read ({e})")
    except ModelFileError:
        raise
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, KeyError) as e:
        _fail(path, f"truncated or corrupt npz {what} ({type(e).__name__}: {e})")
    return arrays


def load_model(path, expect_kind=None, expect_inputs=None):
    """(kind, arrays, meta) of a model file written by save_model, checked: format, kind
    (against expect_kind: a kind or a collection of kinds), the arrays each kind needs and
    their shapes, and the input count (against expect_inputs)."""
    path = Path(path)
    arrays = read_npz(path)
    if META_ARRAY not in arrays:
        _fail(
            path,
            f"missing array {META_ARRAY!r} (not a khepera_learning model file); arrays: "
            f"{', '.join(sorted(arrays)) or 'none'}",
        )
    raw = arrays.pop(META_ARRAY)
    try:
        doc = json.loads(str(raw[()]) if raw.shape == () else "")
    except (json.JSONDecodeError, TypeError, ValueError) as e:
        _fail(path, f"array {META_ARRAY!r} is not JSON text ({e})")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        _fail(path, f"{META_ARRAY!r} does not describe a {FORMAT} file")
    if doc.get("format_version") != FORMAT_VERSION:
        _fail(path, f"format_version {doc.get('format_version')!r}, this reader knows {FORMAT_VERSION}")
    kind, meta = doc.get("kind"), doc.get("meta")
    if kind not in KINDS:
        _fail(path, f"unknown model kind {kind!r}; kinds: {', '.join(KINDS)}")
    if not isinstance(meta, dict):
        _fail(path, "meta is not a JSON object")
    if expect_kind is not None:
        kinds = (expect_kind,) if isinstance(expect_kind, str) else tuple(expect_kind)
        if kind not in kinds:
            _fail(path, f"holds a {kind!r} model, expected {' or '.join(map(repr, kinds))}")
    n_inputs = _CHECKS[kind](path, arrays, meta)
    if expect_inputs is not None and n_inputs is not None and int(n_inputs) != int(expect_inputs):
        _fail(path, f"wrong input count: the {kind} model takes {n_inputs} inputs, expected {expect_inputs}")
    return kind, arrays, meta


def _need(path, arrays, meta, names, keys):
    for n in names:
        if n not in arrays:
            _fail(path, f"missing array {n!r}; arrays: {', '.join(sorted(arrays)) or 'none'}")
    for k in keys:
        if k not in meta:
            _fail(path, f"missing meta key {k!r}")


def _shape(path, arrays, name, want):
    got = arrays[name].shape
    if got != tuple(want):
        _fail(path, f"wrong shape of array {name!r}: {got}, expected {tuple(want)}")
    if arrays[name].dtype.kind == "f" and not np.isfinite(arrays[name]).all():
        _fail(path, f"array {name!r} holds non-finite values")


def _check_ffnn(path, arrays, meta):
    from .ffnn import FFNN

    _need(path, arrays, meta, ["genome"], ["n_inputs", "hidden", "n_outputs"])
    try:
        net = FFNN(meta["n_inputs"], meta["hidden"], meta["n_outputs"], meta.get("out_activation", "tanh"))
    except (TypeError, ValueError) as e:
        _fail(path, f"meta does not describe a net ({e})")
    _shape(path, arrays, "genome", (net.n_weights,))
    return net.n_inputs


def _check_esn(path, arrays, meta):
    _need(path, arrays, meta, ["w_in", "w", "w_out"], [])
    w_in = arrays["w_in"]
    if w_in.ndim != 2:
        _fail(path, f"wrong shape of array 'w_in': {w_in.shape}, expected (n, n_inputs)")
    n, n_in = w_in.shape
    if "n" in meta and meta["n"] != n:
        _fail(path, f"wrong shape of array 'w_in': {w_in.shape}, meta says n = {meta['n']}")
    _shape(path, arrays, "w_in", (n, n_in))
    _shape(path, arrays, "w", (n, n))
    w_out = arrays["w_out"]
    m = n + 1 + (n_in if meta.get("readout_inputs", False) else 0)
    if w_out.ndim != 2 or w_out.shape[1] != m:
        _fail(path, f"wrong shape of array 'w_out': {w_out.shape}, expected (n_outputs, {m})")
    _shape(path, arrays, "w_out", w_out.shape)
    # a key readout (meta readout "key"): one row of w_out per key, the key table in `keys`
    readout = meta.get("readout", "regression")
    if readout not in ("regression", "key"):
        _fail(path, f"meta key 'readout' must be 'regression' or 'key', got {readout!r}")
    if readout == "key":
        _need(path, arrays, meta, ["keys"], [])
        if arrays["keys"].ndim != 2:
            _fail(path, f"wrong shape of array 'keys': {arrays['keys'].shape}, expected (n_keys, n_outputs)")
        _shape(path, arrays, "keys", (w_out.shape[0], arrays["keys"].shape[1]))
    elif "keys" in arrays:
        _fail(path, "holds an array 'keys' but meta 'readout' is not 'key'")
    if "n_inputs" in meta and meta["n_inputs"] != n_in:
        _fail(path, f"wrong shape of array 'w_in': {w_in.shape}, meta says n_inputs = {meta['n_inputs']}")
    return n_in


def _check_mpl(path, arrays, meta):
    _need(path, arrays, meta, ["features", "values", "outputs"], ["n_inputs"])
    f, o = arrays["features"], arrays["outputs"]
    if f.ndim != 2 or f.dtype.kind not in "iu":
        _fail(path, f"wrong shape of array 'features': {f.shape} {f.dtype}, expected (rules, s) integers")
    _shape(path, arrays, "values", f.shape)
    if o.ndim != 2 or len(o) != len(f):
        _fail(path, f"wrong shape of array 'outputs': {o.shape}, expected ({len(f)}, n_outputs)")
    if f.size and (f.min() < 0 or f.max() >= int(meta["n_inputs"])):
        _fail(path, f"array 'features' indexes inputs outside [0, {meta['n_inputs']})")
    return int(meta["n_inputs"])


def _check_neat(path, arrays, meta):
    return meta.get("n_inputs")


_CHECKS = {"ffnn": _check_ffnn, "esn": _check_esn, "mpl": _check_mpl, "neat": _check_neat}


def save_ffnn(path, net, genome, **meta) -> Path:
    """An ffnn model file: array genome, meta n_inputs/hidden/n_outputs/out_activation plus
    the caller's meta (e.g. in_scale, out_scale, integer_outputs, topics)."""
    g = net.check_genome(genome)
    base = dict(
        n_inputs=net.n_inputs, hidden=list(net.hidden), n_outputs=net.n_outputs, out_activation=net.out_activation
    )
    return save_model(path, "ffnn", {"genome": g}, {**meta, **base})


def load_ffnn(path, expect_inputs=None):
    """(FFNN, genome, meta) from an ffnn model file."""
    from .ffnn import FFNN

    _, arrays, meta = load_model(path, expect_kind="ffnn", expect_inputs=expect_inputs)
    net = FFNN(meta["n_inputs"], meta["hidden"], meta["n_outputs"], meta.get("out_activation", "tanh"))
    return net, arrays["genome"].astype(float), meta
