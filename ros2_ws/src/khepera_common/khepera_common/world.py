"""Worlds: static boxes (as the thesis' RSK simulator builds them), walls, landmarks, a ball.

A world file is YAML. Lengths are in world units; `unit_m` says how many metres one unit
is and defaults to THESIS_UNIT_M, the scale chosen for the thesis' listings (which give
none). Boxes are [x1, y1, x2, y2, rotation_rad] exactly as in appendix A.1.1.

    name: thesis_maze
    unit_m: 0.1                 # optional
    frame: screen               # optional: 'screen' = y down as in the thesis' Java code
                                # (flipped on load so that left stays left), or 'ros'
    boxes:   [[0, 0, 20, 0.2, 0], ...]
    walls:   [[x1, y1, x2, y2, thickness], ...]        # optional
    landmarks: [{x: 1, y: 2, radius: 0.2, height: 1.5, color: [0, 255, 0]}]  # optional
    ball:    {x: 5, y: 5, radius: 0.25}                 # optional, red, movable
    start:   {x: 10.5, y: 10.5, theta: 0}               # optional robot start pose
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, field

import numpy as np
import yaml

from .geometry import box_corners, polygons_to_segments

# One world unit of the thesis' listings is 10 cm: the main maze is then a 2 m x 2 m
# square with 2 cm walls and 20-30 cm corridors for the 7 cm robot (Fig. A.3).
THESIS_UNIT_M = 0.1
WALL_HEIGHT_M = 0.10  # for the camera; the thesis gives none
BALL_COLOR_RGB = (220, 20, 20)
# Largest magnitude of any number in a world file (world units); far beyond any arena, small
# enough that products with unit_m and corner sums stay finite.
MAX_COORD = 1e9

BUNDLED_DIR = pathlib.Path(__file__).resolve().parent / "worlds"
TOP_KEYS = {"name", "description", "unit_m", "frame", "boxes", "walls", "landmarks", "ball", "start"}
LANDMARK_KEYS = {"x", "y", "radius", "height", "color"}
BALL_KEYS = {"x", "y", "radius", "mass_kg"}
START_KEYS = {"x", "y", "theta"}


class WorldError(ValueError):
    """A world file that can't be used; the message names the file and the key."""


@dataclass(frozen=True)
class Landmark:
    x: float
    y: float
    radius: float
    height: float
    color: tuple


@dataclass(frozen=True)
class Ball:
    x: float
    y: float
    radius: float
    mass_kg: float = 0.02


@dataclass
class World:
    """A loaded world, all lengths in metres, REP-103 frame (x right, y up)."""

    name: str
    quads: np.ndarray  # (N, 4, 2) static rectangles
    landmarks: tuple = ()
    ball: Ball | None = None
    start: tuple = (0.0, 0.0, 0.0)  # x, y, theta
    source: str = "<memory>"
    segments: np.ndarray = field(init=False)

    def __post_init__(self):
        self.quads = np.asarray(self.quads, dtype=float).reshape(-1, 4, 2)
        self.segments = polygons_to_segments(self.quads)

    @property
    def bounds(self) -> tuple:
        """(xmin, ymin, xmax, ymax) of everything static, m."""
        pts = [self.quads.reshape(-1, 2)]
        pts += [
            np.array([[lm.x - lm.radius, lm.y - lm.radius], [lm.x + lm.radius, lm.y + lm.radius]])
            for lm in self.landmarks
        ]
        allp = np.concatenate(pts) if len(pts[0]) or len(pts) > 1 else np.zeros((1, 2))
        return tuple(allp.min(axis=0)) + tuple(allp.max(axis=0))

    @property
    def circle_obstacles(self) -> tuple:
        """(centres (K, 2), radii (K,)) of the static round obstacles (landmarks)."""
        centres = np.array([[lm.x, lm.y] for lm in self.landmarks], dtype=float).reshape(-1, 2)
        radii = np.array([lm.radius for lm in self.landmarks], dtype=float)
        return centres, radii


def bundled_worlds() -> list[str]:
    return sorted(p.stem for p in BUNDLED_DIR.glob("*.yaml"))


def resolve_world_path(name_or_path: str) -> pathlib.Path:
    """A bundled world's name (thesis_maze, arena, go_forward) or a path to a YAML file."""
    path = pathlib.Path(name_or_path).expanduser()
    if path.suffix in (".yaml", ".yml") or path.exists():
        if path.is_dir():
            raise WorldError(f"world file {path}: is a directory, not a world file")
        if not path.is_file():
            raise WorldError(f"world file {path}: no such file")
        return path
    bundled = BUNDLED_DIR / f"{name_or_path}.yaml"
    if not bundled.is_file():
        raise WorldError(
            f"world '{name_or_path}': neither a file nor a bundled world (bundled: {', '.join(bundled_worlds())})"
        )
    return bundled


def read_text_file(path: pathlib.Path, what: str, hint: str) -> str:
    """The UTF-8 text of a world or comb file; WorldError naming the file (`what` PATH: ...)
    when it can't be read or isn't UTF-8 text (`hint` says what the file should be)."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise WorldError(f"{what} {path}: can't be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise WorldError(
            f"{what} {path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); {hint}"
        ) from None


def load_world(name_or_path: str) -> World:
    path = resolve_world_path(name_or_path)
    text = read_text_file(path, "world file", "a world is a YAML file")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise WorldError(f"world file {path}: not valid YAML: {exc}") from None
    return world_from_dict(data, source=str(path))


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise WorldError(f"{where}: expected a finite number, got {value!r}")
    try:
        number = float(value)  # an int of 400 digits overflows here
    except OverflowError:
        raise WorldError(f"{where}: number too large ({len(str(abs(value)))} digits)") from None
    if not math.isfinite(number) or abs(number) > MAX_COORD:
        raise WorldError(f"{where}: expected a finite number of magnitude <= {MAX_COORD:g}, got {value!r}")
    return number


def _numbers(row, count: int, where: str) -> list[float]:
    if not isinstance(row, (list, tuple)) or len(row) != count:
        raise WorldError(f"{where}: expected a list of {count} numbers, got {row!r}")
    return [_number(v, f"{where}[{i}]") for i, v in enumerate(row)]


def _mapping(value, keys: set, where: str, required=()) -> dict:
    if not isinstance(value, dict):
        raise WorldError(f"{where}: expected a mapping, got {value!r}")
    unknown = set(value) - keys
    if unknown:
        raise WorldError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(keys)}")
    missing = [k for k in required if k not in value]
    if missing:
        raise WorldError(f"{where}: missing key(s) {missing}")
    return value


def _wall_quad(x1, y1, x2, y2, thickness, where):
    length = math.hypot(x2 - x1, y2 - y1)
    if length == 0 or thickness <= 0:
        raise WorldError(f"{where}: a wall needs two distinct ends and thickness > 0")
    cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    angle = math.atan2(y2 - y1, x2 - x1)
    return box_corners(cx - length / 2, cy - thickness / 2, cx + length / 2, cy + thickness / 2, angle)


def world_from_dict(data, source: str = "<memory>") -> World:
    """Validate a parsed world description and build the World (metres, y up)."""
    src = source
    if not isinstance(data, dict):
        raise WorldError(f"world file {src}: expected a mapping at the top, got {type(data).__name__}")
    _mapping(data, TOP_KEYS, f"world file {src}")
    unit = _number(data.get("unit_m", THESIS_UNIT_M), f"world file {src}: key 'unit_m'")
    if unit <= 0:
        raise WorldError(f"world file {src}: key 'unit_m' must be > 0, got {unit}")
    frame = data.get("frame", "ros")
    if frame not in ("ros", "screen"):
        raise WorldError(f"world file {src}: key 'frame' must be 'ros' or 'screen', got {frame!r}")
    boxes = data.get("boxes", []) or []
    walls = data.get("walls", []) or []
    if not isinstance(boxes, list) or not isinstance(walls, list):
        raise WorldError(f"world file {src}: keys 'boxes' and 'walls' must be lists")
    if not boxes and not walls:
        raise WorldError(f"world file {src}: no 'boxes' or 'walls': a world needs obstacles")
    rows = [_numbers(b, 5, f"world file {src}: boxes[{i}]") for i, b in enumerate(boxes)]
    wall_rows = [_numbers(w, 5, f"world file {src}: walls[{i}]") for i, w in enumerate(walls)]
    for i, (x1, y1, x2, y2, _) in enumerate(rows):
        if x1 == x2 or y1 == y2:
            raise WorldError(f"world file {src}: boxes[{i}] has zero width or height")

    # Screen frame (y down, rotation clockwise on screen): mirror y about the top of the
    # world so that the layout keeps its handedness, and negate rotations.
    flip_y = None
    if frame == "screen":
        ys = [v for r in rows for v in (r[1], r[3])] + [v for w in wall_rows for v in (w[1], w[3])]
        flip_y = max(ys)

    def fy(y):
        return (flip_y - y) if flip_y is not None else y

    def fr(r):
        return -r if flip_y is not None else r

    quads = [box_corners(x1 * unit, fy(y1) * unit, x2 * unit, fy(y2) * unit, fr(r)) for x1, y1, x2, y2, r in rows]
    quads += [
        _wall_quad(x1 * unit, fy(y1) * unit, x2 * unit, fy(y2) * unit, t * unit, f"world file {src}: walls[{i}]")
        for i, (x1, y1, x2, y2, t) in enumerate(wall_rows)
    ]

    landmarks = []
    for i, lm in enumerate(data.get("landmarks", []) or []):
        where = f"world file {src}: landmarks[{i}]"
        lm = _mapping(lm, LANDMARK_KEYS, where, required=("x", "y", "radius"))
        color = lm.get("color", [0, 200, 0])
        color = tuple(int(c) for c in _numbers(color, 3, f"{where}.color"))
        if any(not 0 <= c <= 255 for c in color):
            raise WorldError(f"{where}.color: RGB values must be 0..255, got {color}")
        radius = _number(lm["radius"], f"{where}.radius") * unit
        height = _number(lm.get("height", 2 * WALL_HEIGHT_M / unit), f"{where}.height") * unit
        if radius <= 0 or height <= 0:
            raise WorldError(f"{where}: radius and height must be > 0")
        landmarks.append(
            Landmark(
                _number(lm["x"], f"{where}.x") * unit, fy(_number(lm["y"], f"{where}.y")) * unit, radius, height, color
            )
        )

    ball = None
    if data.get("ball") is not None:
        where = f"world file {src}: ball"
        b = _mapping(data["ball"], BALL_KEYS, where, required=("x", "y", "radius"))
        radius = _number(b["radius"], f"{where}.radius") * unit
        mass = _number(b.get("mass_kg", 0.02), f"{where}.mass_kg")
        if radius <= 0 or mass <= 0:
            raise WorldError(f"{where}: radius and mass_kg must be > 0")
        ball = Ball(_number(b["x"], f"{where}.x") * unit, fy(_number(b["y"], f"{where}.y")) * unit, radius, mass)

    start = (0.0, 0.0, 0.0)
    if data.get("start") is not None:
        where = f"world file {src}: start"
        s = _mapping(data["start"], START_KEYS, where, required=("x", "y"))
        theta = _number(s.get("theta", 0.0), f"{where}.theta")
        start = (_number(s["x"], f"{where}.x") * unit, fy(_number(s["y"], f"{where}.y")) * unit, fr(theta))

    if not np.all(np.isfinite(np.asarray(quads, dtype=float))):
        raise WorldError(f"world file {src}: box or wall coordinates overflow once scaled by unit_m={unit:g}")
    return World(
        name=str(data.get("name", pathlib.Path(src).stem)),
        quads=np.array(quads),
        landmarks=tuple(landmarks),
        ball=ball,
        start=start,
        source=src,
    )
