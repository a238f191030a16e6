"""Several worlds packed into flat arrays, each with a uniform grid of candidate boxes.

The batch engine steps robots that may each live in their own world (the open Tolman
comb draws a new maze per epoch, thesis §5.2.2), so the static geometry of all worlds is
concatenated and every robot carries a world index.

Spatial index: each world gets a grid of square cells (cell_m a side) covering its
bounds grown by `reach` = body radius + IR range. A cell lists every box whose bounding
box, grown by `reach`, overlaps the cell. Anything a robot centred in the cell can touch
or see (IR rays start on the body edge and matter up to the IR range) is within `reach`
of its centre, so testing the cell's boxes gives the same answers as testing all boxes.
A centre outside the grid is farther than `reach` from every box: it sees none.
Landmarks (static circles) are few and are all tested.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

from khepera_common.model import DEFAULT_MODEL, KheperaModel
from khepera_common.world import World

DEFAULT_CELL_M = 0.05  # chosen by measurement, see doc/batch_engine.md
REACH_MARGIN_M = 1e-6  # rounding slack on the grid's conservative test


@njit(cache=True)
def _fill_grid(quads, origin, nx, ny, cell_m, reach, count_only, ptr, items):
    """Count (count_only) or write the boxes of every cell; quads (Q, 4, 2) of one world.

    With count_only, ptr[c + 1] receives the count of cell c; otherwise items receives
    the box indices at ptr[c] + k (ptr already a prefix sum)."""
    fill = np.zeros(nx * ny, dtype=np.int64)
    for q in range(quads.shape[0]):
        x0 = quads[q, :, 0].min() - reach
        x1 = quads[q, :, 0].max() + reach
        y0 = quads[q, :, 1].min() - reach
        y1 = quads[q, :, 1].max() + reach
        ix0 = max(0, int(math.floor((x0 - origin[0]) / cell_m)))
        ix1 = min(nx - 1, int(math.floor((x1 - origin[0]) / cell_m)))
        iy0 = max(0, int(math.floor((y0 - origin[1]) / cell_m)))
        iy1 = min(ny - 1, int(math.floor((y1 - origin[1]) / cell_m)))
        for iy in range(iy0, iy1 + 1):
            for ix in range(ix0, ix1 + 1):
                c = iy * nx + ix
                if count_only:
                    ptr[c + 1] += 1
                else:
                    items[ptr[c] + fill[c]] = q
                    fill[c] += 1


def build_grid(quads: np.ndarray, bounds, cell_m: float, reach: float):
    """(origin (2,), nx, ny, ptr (nx*ny + 1,), items) of one world's grid; items are
    indices into `quads`."""
    xmin, ymin, xmax, ymax = bounds
    origin = np.array([xmin - reach - cell_m, ymin - reach - cell_m])
    nx = int(math.ceil((xmax - xmin + 2 * (reach + cell_m)) / cell_m)) + 1
    ny = int(math.ceil((ymax - ymin + 2 * (reach + cell_m)) / cell_m)) + 1
    ptr = np.zeros(nx * ny + 1, dtype=np.int64)
    quads = np.ascontiguousarray(quads, dtype=float).reshape(-1, 4, 2)
    items = np.zeros(0, dtype=np.int64)
    _fill_grid(quads, origin, nx, ny, cell_m, reach, True, ptr, items)
    np.cumsum(ptr, out=ptr)
    items = np.zeros(ptr[-1], dtype=np.int64)
    _fill_grid(quads, origin, nx, ny, cell_m, reach, False, ptr, items)
    return origin, nx, ny, ptr, items


class WorldSet:
    """Static geometry of W worlds as flat arrays for the kernels (all lengths in m).

    quads (Q, 4, 2) of all worlds, with edge starts `edge_a` and vectors `edge_e` (the
    segments of world.segments, end - start), quad_box (Q, 5): bounding box and orientation; circles (C, 2) and radii (C,); per world:
    circle range `circ_range` (W, 2), bounds (W, 4) = xmin, ymin, xmax, ymax, start (W, 3)
    and its grid (origin (W, 2), shape (W, 2) = nx, ny, first cell `cell_base` (W,));
    the cells of all grids in CSR form: cell_ptr, cell_quads (global box indices).
    """

    def __init__(
        self, worlds: World | Sequence[World], cell_m: float = DEFAULT_CELL_M, model: KheperaModel = DEFAULT_MODEL
    ):
        worlds = [worlds] if isinstance(worlds, World) else list(worlds)
        if not worlds:
            raise ValueError("a WorldSet needs at least 1 world, got 0")
        if not (isinstance(cell_m, (int, float)) and cell_m > 0 and math.isfinite(cell_m)):
            raise ValueError(f"cell_m must be a finite number > 0 m, got {cell_m!r}")
        # A world's movable ball is left out: the batch engine has no movable objects
        # (doc/batch_engine.md); landmarks, which are static, are kept.
        self.worlds, self.cell_m, self.model = worlds, float(cell_m), model
        self.reach_m = model.body_radius_m + model.ir_range_m + REACH_MARGIN_M
        self._pack(worlds)

    def __len__(self) -> int:
        return len(self.worlds)

    def _pack(self, worlds):
        quads, circles, radii, circ_range, ptrs, items = [], [], [], [], [], []
        origins, shapes, bases = [], [], []
        n_quads = n_circ = n_cells = n_items = 0
        for w in worlds:
            q = np.asarray(w.quads, dtype=float).reshape(-1, 4, 2)
            origin, nx, ny, ptr, it = build_grid(q, w.bounds, self.cell_m, self.reach_m)
            quads.append(q)
            ptrs.append(ptr[:-1] + n_items)
            items.append(it + n_quads)
            origins.append(origin)
            shapes.append((nx, ny))
            bases.append(n_cells)
            c, r = w.circle_obstacles
            circles.append(c.reshape(-1, 2))
            radii.append(r)
            circ_range.append((n_circ, n_circ + len(r)))
            n_quads, n_circ = n_quads + len(q), n_circ + len(r)
            n_cells, n_items = n_cells + nx * ny, n_items + len(it)
        self.quads = np.ascontiguousarray(np.concatenate(quads))
        # Same edges, in the same order and arithmetic, as geometry.polygons_to_segments.
        self.edge_a = np.ascontiguousarray(self.quads)
        self.edge_e = np.ascontiguousarray(np.roll(self.quads, -1, axis=1) - self.quads)
        # Bounding box (xmin, ymin, xmax, ymax) and corner orientation (+1 counter-clockwise).
        area2 = (
            self.quads[:, :, 0] * np.roll(self.quads[:, :, 1], -1, axis=1)
            - np.roll(self.quads[:, :, 0], -1, axis=1) * self.quads[:, :, 1]
        ).sum(axis=1)
        self.quad_box = np.ascontiguousarray(
            np.concatenate(
                [self.quads.min(axis=1), self.quads.max(axis=1), np.where(area2 >= 0, 1.0, -1.0)[:, None]], axis=1
            )
        )
        self.circles = np.ascontiguousarray(np.concatenate(circles)).reshape(-1, 2)
        self.radii = np.ascontiguousarray(np.concatenate(radii), dtype=float)
        self.circ_range = np.array(circ_range, dtype=np.int64).reshape(-1, 2)
        self.cell_ptr = np.concatenate(ptrs + [np.array([n_items])]).astype(np.int64)
        self.cell_quads = np.concatenate(items).astype(np.int64)
        self.grid_origin = np.array(origins, dtype=float)
        self.grid_shape = np.array(shapes, dtype=np.int64)
        self.cell_base = np.array(bases, dtype=np.int64)
        self.bounds = np.array([w.bounds for w in worlds], dtype=float)
        self.starts = np.array([w.start for w in worlds], dtype=float)

    def kernel_args(self) -> tuple:
        """The geometry tuple every kernel takes (order fixed in kernels.py)."""
        return (
            self.edge_a,
            self.edge_e,
            self.circles,
            self.radii,
            self.circ_range,
            self.grid_origin,
            self.grid_shape,
            self.cell_base,
            self.cell_ptr,
            self.cell_quads,
            self.cell_m,
            self.quad_box,
        )

    def check_index(self, world_index, n_robots: int) -> np.ndarray:
        """(B,) int64 world index per robot: None -> all 0; a scalar broadcasts."""
        if world_index is None:
            return np.zeros(n_robots, dtype=np.int64)
        idx = np.asarray(world_index)
        if idx.ndim == 0:
            idx = np.full(n_robots, int(idx))
        idx = idx.reshape(-1)
        if len(idx) != n_robots:
            raise ValueError(f"world_index has {len(idx)} entries for {n_robots} robots")
        if not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"world_index must be integers, got dtype {idx.dtype}")
        if len(idx) and (idx.min() < 0 or idx.max() >= len(self.worlds)):
            raise ValueError(
                f"world_index must be in [0, {len(self.worlds)}) for {len(self.worlds)} worlds, "
                f"got range [{idx.min()}, {idx.max()}]"
            )
        return idx.astype(np.int64)
