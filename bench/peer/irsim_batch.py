#!/usr/bin/env python3
"""The peer side of bench/bench_irsim_peer.py, run by the peer's own interpreter (a venv
with irsim-x, which this project does not depend on): irsim-x's C++ BatchSimWorld (the
engine behind irsim.env.batch_env_base.BatchEnvBase) on the arrays the bench wrote.

    python irsim_batch.py IN.npz OUT.json REPEATS

IN.npz: quads (N, 4, 2) the world's boxes, circles (K, 3) x, y, r; vertices (2, 8) the
robot's octagon; poses (B, 3); actions (T, B, 3) [v m/s, 0, omega rad/s]; dt s; angles
(8,) and (24,) beam angles; range_max m. Times T calls of step() + batch_raycast() per
beam set, the world rebuilt (poses reset) before each timed run; OpenMP threads from
OMP_NUM_THREADS. Writes {"beams_8": [s, ...], "beams_24": [...], "version": ...}.
"""

import json
import sys
import time

import numpy as np

import cpp  # irsim-x's C++ core
import irsim


def build(a):
    cfg = cpp.BatchConfig()
    cfg.batch_size = int(a["poses"].shape[0])
    cfg.share_obstacles = True
    w = cpp.BatchSimWorld(cfg)
    w.set_step_time(float(a["dt"]))
    w.set_robot_kinematics(0)  # differential drive
    big = np.full(3, 1e3, dtype=np.float32)
    w.set_robot_limits(-big, big, big * 1e3)  # no clipping: the commands are the bench's
    w.set_robot_vertices(np.asarray(a["vertices"], dtype=np.float32).ravel())
    w.set_initial_poses(np.asarray(a["poses"], dtype=np.float32).ravel())
    for q in a["quads"]:
        lo, hi = q.min(axis=0), q.max(axis=0)
        if all(np.isclose(v, lo[k]) or np.isclose(v, hi[k]) for p in q for k, v in enumerate(p)):
            # axis-aligned: irsim-x's rect, the obstacle type its lidar grid indexes
            c, h = (lo + hi) / 2, (hi - lo) / 2
            w.add_obstacle(
                {"type": "rect", "x": float(c[0]), "y": float(c[1]), "half_w": float(h[0]), "half_h": float(h[1])}
            )
        else:
            w.add_obstacle({"type": "polygon", "x": 0, "y": 0, "vertices": [[float(x), float(y)] for x, y in q]})
    for x, y, r in a["circles"]:
        w.add_obstacle({"type": "circle", "x": float(x), "y": float(y), "radius": float(r)})
    return w


def main():
    src, out, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
    a = dict(np.load(src))
    actions = np.ascontiguousarray(a["actions"], dtype=np.float32)
    res = {"version": irsim.__version__}
    for name, angles in (("beams_8", a["angles8"]), ("beams_24", a["angles24"])):
        ang = np.asarray(angles, dtype=np.float32)
        times = []
        for _ in range(repeats + 1):  # the first run warms up (not kept)
            w = build(a)
            t0 = time.perf_counter()
            for t in range(actions.shape[0]):
                w.step(actions[t].ravel(), 3)
                w.batch_raycast(ang, float(a["range_max"]))
            times.append(time.perf_counter() - t0)
        res[name] = times[1:]
    with open(out, "w") as f:
        json.dump(res, f)


if __name__ == "__main__":
    main()
