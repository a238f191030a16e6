"""The open Tolman comb (thesis ch. 5, §5.2.1-5.2.2, Figs 5.2 and 5.4): a main corridor
with four identical branches on one side, open at its far end; the target x* is the
bottom of the third branch and z* its entry.

Per epoch, d (start -> first branch) and d' (branch -> branch) are drawn uniformly in
ranges that keep the perceptual aliasing (§5.2.2). The thesis gives no sizes; the ones
below and why are in the package README ("The Tolman comb"). Frame: x along the corridor
(the robot starts at x = 0 heading +x), y up, branches downwards (on the robot's right).

    comb = Comb(d_m=0.2, dprime_m=0.3)
    comb.world()                     # a World for the simulator / the batch engine
    comb.target, comb.entry          # x*, z* (m)
    combs = draw_combs(16, seed=3)   # one epoch's mazes
    write_comb(path, comb); read_comb(path)   # YAML world files (world.py's format)

A comb file is an ordinary world file whose `description` holds the comb's parameters
(`tolman_comb: {...}`); reading it rebuilds the comb and checks that the file's boxes are
the comb's, so evaluations can be run on a given set of mazes.
"""

from __future__ import annotations

import json
import math
import pathlib
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import yaml

from khepera_common.model import DEFAULT_MODEL, KheperaModel
from .world import World, WorldError, read_text_file, world_from_dict

COMB_KEY = "tolman_comb"
BOX_ATOL_M = 1e-9


@dataclass(frozen=True)
class CombGeometry:
    """Fixed sizes of the comb (m) and the ranges d and d' are drawn in.

    d: start (robot centre) -> near edge of the first branch opening, along x.
    d' (dprime): the corridor wall between two consecutive branch openings.
    """

    corridor_width_m: float = 0.14
    branch_width_m: float = 0.14
    branch_length_m: float = 0.65  # from the corridor's wall line to the branch's bottom
    wall_m: float = 0.02
    d_range_m: tuple = (0.15, 0.30)
    dprime_range_m: tuple = (0.27, 0.33)
    n_branches: int = 4
    target_branch: int = 3  # 1-based: the third branch
    back_clearance_m: float = 0.025  # start pose -> closed back wall, behind the body
    tail_m: float = 0.30  # corridor past the last branch, then open

    def check(self, model: KheperaModel = DEFAULT_MODEL) -> "CombGeometry":
        """ValueError naming the violated constraint (thesis §5.2.2, PROTOCOLS §3.1)."""
        r = model.body_radius_m
        reach = r + model.ir_range_m
        for name in ("corridor_width_m", "branch_width_m", "branch_length_m", "wall_m", "tail_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"comb geometry: {name} must be > 0, got {v!r}")
        for name in ("d_range_m", "dprime_range_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"comb geometry: {name} must be 0 < low <= high, got {(lo, hi)!r}")
        if min(self.corridor_width_m, self.branch_width_m) <= 2 * r:
            raise ValueError(f"comb geometry: corridor and branches must be wider than the robot ({2 * r} m)")
        if not (isinstance(self.n_branches, int) and 1 <= self.target_branch <= self.n_branches):
            raise ValueError(f"comb geometry: target_branch must be in 1..n_branches, got {self.target_branch}")
        # Aliasing: everything the robot senses is within `reach` of its centre; with the
        # centre in the corridor (>= r from the branch-side wall line) two openings
        # dprime apart can't both be within reach when dprime > 2 sqrt(reach^2 - r^2).
        need = 2 * math.sqrt(reach**2 - r**2)
        if self.dprime_range_m[0] <= need:
            raise ValueError(
                f"comb geometry: dprime must exceed {need:.4f} m so that one branch at a time is "
                f"sensed, got low {self.dprime_range_m[0]}"
            )
        # "The end of the second branch is closer to the target than the entry of the
        # third": the branch spacing must be below the entry -> target distance.
        spacing = self.dprime_range_m[1] + self.branch_width_m
        if spacing >= self.branch_length_m - r:
            raise ValueError(
                f"comb geometry: branch spacing {spacing:.3f} m must be below the entry-to-target "
                f"distance {self.branch_length_m - r:.3f} m (branch_length_m too short)"
            )
        # Success (within half a branch length of x*) must need branch 3: the nearest a
        # robot centre in branch 2 gets to x* is dprime + branch_width / 2 + r.
        if 0.5 * self.branch_length_m >= self.dprime_range_m[0] + 0.5 * self.branch_width_m + r:
            raise ValueError(
                f"comb geometry: half the branch length ({0.5 * self.branch_length_m:.3f} m) reaches "
                f"into branch 2: branch_length_m too long for dprime >= {self.dprime_range_m[0]}"
            )
        if self.d_range_m[0] < reach:
            raise ValueError(f"comb geometry: d must be >= {reach} m (the first branch out of reach at the start)")
        return self


DEFAULT_GEOMETRY = CombGeometry()


@dataclass(frozen=True)
class Comb:
    """One maze: geometry + the drawn d and d' (m)."""

    d_m: float
    dprime_m: float
    geometry: CombGeometry = field(default=DEFAULT_GEOMETRY)

    def branch_x(self) -> np.ndarray:
        """(n_branches,) near edge x of each branch opening."""
        g = self.geometry
        return self.d_m + np.arange(g.n_branches) * (g.branch_width_m + self.dprime_m)

    @property
    def start(self) -> tuple:
        return (0.0, 0.5 * self.geometry.corridor_width_m, 0.0)

    @property
    def _tb(self) -> float:
        g = self.geometry
        return float(self.branch_x()[g.target_branch - 1] + 0.5 * g.branch_width_m)

    @property
    def target(self) -> np.ndarray:
        """x*: the bottom of the third branch, where the robot's centre gets at the deepest."""
        g = self.geometry
        return np.array([self._tb, -g.branch_length_m + DEFAULT_MODEL.body_radius_m])

    @property
    def entry(self) -> np.ndarray:
        """z*: the entry of the third branch (middle of its opening on the corridor wall line)."""
        return np.array([self._tb, 0.0])

    @property
    def success_radius_m(self) -> float:
        """§5.3.2: success = getting within half a branch length of x*."""
        return 0.5 * self.geometry.branch_length_m

    def boxes(self, closed=()) -> list:
        """[x1, y1, x2, y2, 0] boxes in metres; branches listed in `closed` (0-based) are
        walled off (used by the aliasing test)."""
        g = self.geometry
        w, c, L, bw = g.wall_m, g.corridor_width_m, g.branch_length_m, g.branch_width_m
        back = -(DEFAULT_MODEL.body_radius_m + g.back_clearance_m)
        xs = self.branch_x()
        end = float(xs[-1] + bw + g.tail_m)
        boxes = [[back - w, -w, back, c + w, 0.0], [back - w, c, end, c + w, 0.0]]
        x = back - w
        for i, s in enumerate(xs):
            s = float(s)
            if i in closed:
                continue
            boxes.append([x, -w, s, 0.0, 0.0])
            boxes += [
                [s - w, -L, s, 0.0, 0.0],
                [s + bw, -L, s + bw + w, 0.0, 0.0],
                [s - w, -L - w, s + bw + w, -L, 0.0],
            ]
            x = s + bw
        boxes.append([x, -w, end, 0.0, 0.0])
        return boxes

    def params(self) -> dict:
        return {"d_m": float(self.d_m), "dprime_m": float(self.dprime_m), "geometry": _geometry_dict(self.geometry)}

    def world(self, closed=()) -> World:
        """The World (metres) for the simulator and the batch engine; built directly, not
        through the YAML validator, so that thousands of epochs' mazes are cheap (the
        corners are geometry.box_corners' numbers for rotation 0, vectorised)."""
        b = np.array(self.boxes(closed))[:, :4]
        lo, hi = np.minimum(b[:, :2], b[:, 2:]), np.maximum(b[:, :2], b[:, 2:])
        local = np.stack([lo, np.stack([hi[:, 0], lo[:, 1]], 1), hi, np.stack([lo[:, 0], hi[:, 1]], 1)], axis=1)
        centre = local.mean(axis=1, keepdims=True)
        quads = (local - centre) + centre
        return World(name=f"tolman_comb_d{self.d_m:.4f}_dp{self.dprime_m:.4f}", quads=quads, start=self.start)

    def to_dict(self) -> dict:
        """The world-file mapping (world.py's YAML format, metres)."""
        return {
            "name": f"tolman_comb_d{self.d_m:.4f}_dp{self.dprime_m:.4f}",
            "unit_m": 1.0,
            "description": yaml.safe_dump({COMB_KEY: self.params()}, default_flow_style=True).strip(),
            "boxes": [[float(v) for v in b] for b in self.boxes()],
            "start": {"x": self.start[0], "y": self.start[1], "theta": self.start[2]},
        }


def _geometry_dict(g: CombGeometry) -> dict:
    d = asdict(g)
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def draw_combs(n: int, seed=None, geometry: CombGeometry = DEFAULT_GEOMETRY, rng=None) -> list:
    """n combs, d and d' uniform in the geometry's ranges (§5.2.2), from `seed` or `rng`."""
    rng = np.random.default_rng(seed) if rng is None else rng
    d = rng.uniform(*geometry.d_range_m, size=n)
    dp = rng.uniform(*geometry.dprime_range_m, size=n)
    return [Comb(float(a), float(b), geometry) for a, b in zip(d, dp)]


def comb_arrays(combs) -> tuple:
    """(worlds, targets (W, 2) x*, entries (W, 2) z*, success radii (W,)) of a list of combs."""
    return (
        [c.world() for c in combs],
        np.array([c.target for c in combs]),
        np.array([c.entry for c in combs]),
        np.array([c.success_radius_m for c in combs]),
    )


# --- files ---------------------------------------------------------------------------
def write_comb(path, comb: Comb) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(comb.to_dict(), sort_keys=False))
    return path


def write_combs(folder, combs, prefix="comb") -> list:
    folder = pathlib.Path(folder)
    return [write_comb(folder / f"{prefix}_{i:04d}.yaml", c) for i, c in enumerate(combs)]


def read_comb(path) -> Comb:
    """A comb from its world file; WorldError naming the file and what is wrong."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise WorldError(f"maze file {path}: no such file")
    text = read_text_file(path, "maze file", "a comb file is a YAML world file")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # its text spans lines: keep the error one line
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        why = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise WorldError(f"maze file {path}: not valid YAML{at}: {why}") from None
    world = world_from_dict(data, source=str(path))  # the world format's own checks
    desc = data.get("description")
    try:
        params = yaml.safe_load(desc)[COMB_KEY] if isinstance(desc, str) else None
    except (yaml.YAMLError, KeyError, TypeError):
        params = None
    if not isinstance(params, dict):
        raise WorldError(f"maze file {path}: not a Tolman comb (its 'description' has no '{COMB_KEY}' mapping)")
    try:
        geo = params.get("geometry", {})
        geo = {k: (tuple(v) if isinstance(v, list) else v) for k, v in geo.items()}
        comb = Comb(float(params["d_m"]), float(params["dprime_m"]), CombGeometry(**geo))
        comb.geometry.check()
    except (KeyError, TypeError, ValueError) as exc:
        raise WorldError(f"maze file {path}: bad '{COMB_KEY}' parameters: {exc}") from None
    g = comb.geometry
    for name, v, (lo, hi) in (("d_m", comb.d_m, g.d_range_m), ("dprime_m", comb.dprime_m, g.dprime_range_m)):
        if not (lo <= v <= hi):
            raise WorldError(f"maze file {path}: {name} = {v} is outside its range [{lo}, {hi}]")
    expect = comb.world()
    if world.quads.shape != expect.quads.shape or not np.allclose(world.quads, expect.quads, atol=BOX_ATOL_M, rtol=0):
        raise WorldError(f"maze file {path}: its boxes are not those of the comb its '{COMB_KEY}' parameters describe")
    if not np.allclose(world.start, expect.start, atol=BOX_ATOL_M, rtol=0):
        raise WorldError(f"maze file {path}: start {world.start} is not the comb's start {expect.start}")
    return comb


def read_combs(paths) -> list:
    """Combs from files and/or folders (a folder: its *.yaml files in name order)."""
    out = []
    for p in paths:
        p = pathlib.Path(p)
        if p.is_dir():
            files = sorted(p.glob("*.yaml"))
            if not files:
                raise WorldError(f"maze folder {p}: no .yaml files")
            out += [read_comb(f) for f in files]
        else:
            out.append(read_comb(p))
    return out


# --- comb settings: geometry and protocol, one named object ---------------------------
CONTACT_RULES = ("hold", "end")  # hold: the robot is held and may turn away; end: the epoch ends
SUCCESS_RULES = ("reach", "first_branch")
THESIS_STEPS = 200  # T, §5.3.2


@dataclass(frozen=True)
class CombSetting:
    """What a chapter-5 epoch is: the comb's geometry (ranges of d and d', branch width
    and spacing), T, and the two rules the thesis leaves open (package README, "Comb
    settings").

    contact: 'hold' (a collision holds the robot where it is, the epoch goes on: the
      thesis' reading so far) or 'end' (the epoch ends at the first contact: distances
      and success count only what was reached before it, so bouncing off walls is no use).
    success: 'reach' (within half a branch length of x* at some step, §5.3.2) or
      'first_branch' (that, and the first branch the robot entered is the target one:
      passing through branch 3 on the way to another does not count, nor does trying
      branches in turn).
    """

    name: str = "thesis"
    geometry: CombGeometry = field(default=DEFAULT_GEOMETRY)
    steps: int = THESIS_STEPS
    contact: str = "hold"
    success: str = "reach"

    def check(self) -> "CombSetting":
        """ValueError naming what is wrong."""
        if not (isinstance(self.name, str) and self.name and self.name.replace("_", "").replace("-", "").isalnum()):
            raise ValueError(f"comb setting: name must be letters, digits, '-' or '_', got {self.name!r}")
        if not (isinstance(self.steps, int) and not isinstance(self.steps, bool) and self.steps >= 1):
            raise ValueError(f"comb setting: steps must be an integer >= 1, got {self.steps!r}")
        if self.contact not in CONTACT_RULES:
            raise ValueError(f"comb setting: contact must be one of {', '.join(CONTACT_RULES)}, got {self.contact!r}")
        if self.success not in SUCCESS_RULES:
            raise ValueError(f"comb setting: success must be one of {', '.join(SUCCESS_RULES)}, got {self.success!r}")
        self.geometry.check()
        return self

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "geometry": _geometry_dict(self.geometry),
            "steps": self.steps,
            "contact": self.contact,
            "success": self.success,
        }


def comb_setting_from_dict(d: dict, source: str = "comb setting") -> CombSetting:
    """A CombSetting from its mapping (to_dict's, or a JSON file's: missing keys take the
    thesis' values, geometry keys too); ValueError naming `source` and what is wrong."""
    if not isinstance(d, dict):
        raise ValueError(f"{source}: must be a mapping, got {type(d).__name__}")
    known = {"name", "geometry", "steps", "contact", "success"}
    if set(d) - known:
        raise ValueError(
            f"{source}: unknown key(s) {', '.join(sorted(set(d) - known))}; known: {', '.join(sorted(known))}"
        )
    geo = d.get("geometry", {})
    if not isinstance(geo, dict):
        raise ValueError(f"{source}: 'geometry' must be a mapping")
    fields = set(CombGeometry.__dataclass_fields__)
    if set(geo) - fields:
        raise ValueError(f"{source}: unknown geometry key(s) {', '.join(sorted(set(geo) - fields))}")
    try:
        # JSON gives ranges as lists, the dataclass holds tuples; CombSetting.check() rejects bad values.
        values: dict[str, Any] = {k: (tuple(float(x) for x in v) if isinstance(v, list) else v) for k, v in geo.items()}
        g = CombGeometry(**values)
        rest = {k: d[k] for k in ("name", "steps", "contact", "success") if k in d}
        return CombSetting(geometry=g, **rest).check()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {exc}") from None


# The comb every chapter-5 result up to the gates was computed on (thesis reading, T = 200,
# contact holds the robot, success = reaching x*), and the one the validity gates chose
# (khepera_experiments ch5_gates; the sizes and why are in the package README).
THESIS_COMB = CombSetting()
GATED_COMB = CombSetting(
    name="gated",
    geometry=replace(DEFAULT_GEOMETRY, d_range_m=(0.15, 1.95)),
    steps=320,
    contact="end",
    success="first_branch",
)
# The second setting the gates chose: `gated` with d' spread over all the constraints allow
# (spacing d' + width below L - r). On `gated` a feed-forward net counted with its body: it
# weaves down the corridor with a period near the narrow d' range's spacing, each opening
# kicks the weave up in phase, and by the third its heading takes it in. With d' this wide
# the kicks come at any phase of the weave (package README, "Comb settings").
# d is drawn up to 2.25 m so that the wider spacing does not widen the distance rule's and
# the clock's window (their best stays near 30 %), and T is again half as much as the
# counter's slowest success (252 steps) on top of it.
GATED2_COMB = replace(
    GATED_COMB,
    name="gated2",
    steps=380,
    geometry=replace(GATED_COMB.geometry, d_range_m=(0.15, 2.25), dprime_range_m=(0.27, 0.47)),
)
COMB_PRESETS = {"thesis": THESIS_COMB, "legacy": THESIS_COMB, "gated": GATED_COMB, "gated2": GATED2_COMB}


def load_comb_setting(text: str) -> CombSetting:
    """--comb NAME (a preset: thesis / legacy, gated, gated2) or FILE.json (comb_setting_from_dict's
    mapping); ValueError naming the preset or file and what is wrong."""
    if text in COMB_PRESETS:
        return COMB_PRESETS[text]
    path = pathlib.Path(text)
    if path.suffix != ".json":
        raise ValueError(f"--comb {text!r}: not a preset ({', '.join(COMB_PRESETS)}) nor a .json file")
    if not path.is_file():
        raise ValueError(f"--comb {text}: no such file")
    try:
        data = json.loads(read_text_file(path, "comb setting file", "a comb setting is a JSON file"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"comb setting file {path}: not valid JSON at line {exc.lineno}: {exc.msg}") from None
    except WorldError as exc:
        raise ValueError(str(exc)) from None
    return comb_setting_from_dict(data, f"comb setting file {path}")
