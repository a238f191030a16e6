"""Camera detection latency: frames from the red ball entering the field of view to its
detection by khepera_common.camera_features.ball_x on the Kalman-filtered image, against
the turn rate (the teleop's left key at each speed scale) and the distance to the ball,
for a grid of (KALMAN_Q, KALMAN_R) settings.

Set-up: the `arena` world (walls behind the ball as in the find-and-reach task), the robot
in one corner, the ball `distance` away along the diagonal; the robot turns on the spot at
the left key's turn rate ((1, 2) x scale speed units: (2 - 1) x scale x 8 mm/s over the
53 mm wheel base, 0.87 degrees per 0.1 s step per scale unit), starting far enough right of
the ball for the filter to settle on the walls, so the ball enters at the left edge of the
view as it does when the teacher searches. Only the rotation is kept (the key's forward
creep would change the distance during a measurement). "Entering" = the first frame with
any pixel of the ball; each case is run from --phases start headings spread over one
step's rotation (seeded), and the median latency is printed. A ball still undetected
--max-frames after entering, or gone out of view again first, is "never" (the filter hid
it all the way across).

Beside each setting: the filter's steady-state gain k (the fraction of each new frame taken
in) and the noise left on a still image, sqrt(k / (2 - k)) of the camera's (a first-order
filter on white noise), the price paid for speed.

Usage: source activate.sh && python bench/bench_camera_latency.py [--phases 5] [--camera 80x60]
       [--q 1e-3,1e-2,2e-2,1e-1,1] [--r 1e-3,1e-2,1e-1] [--distances 0.2,0.35,0.5,0.65,0.8] [--seed 0]
Nothing is asserted.
"""

import argparse
import math
import statistics

import numpy as np

from khepera_common import camera_features as cf
from khepera_common.model import DEFAULT_MODEL, CameraModel
from khepera_sim.camera import render_camera
from khepera_sim.simulator import BALL_COLOR_RGB
from khepera_common.world import load_world
from lbd_recorder.teleop_core import MOTION, SCALES

ROBOT_XY = (0.12, 0.12)  # m, one corner of the 1 m arena; the ball along the diagonal
WARM_FRAMES = 20  # frames of walls only before the ball can enter


def turn_rate_rad_step(scale: int) -> float:
    """Heading change per control step of the left key at speed `scale`."""
    left, right = MOTION["left"]
    model = DEFAULT_MODEL
    omega = (right - left) * scale * model.speed_unit_m_s / model.wheel_base_m
    return omega * 0.1


def ball_in_view(pose, ball_xy, radius, cam) -> bool:
    """Any part of the ball within the horizontal field of view."""
    dx, dy = ball_xy[0] - pose[0], ball_xy[1] - pose[1]
    bearing = (math.atan2(dy, dx) - pose[2] + math.pi) % (2 * math.pi) - math.pi
    half = math.asin(min(1.0, radius / math.hypot(dx, dy)))
    return abs(bearing) - half < 0.5 * cam.hfov_rad


def latency(q, r, scale, distance, phase, world, cam, max_frames) -> float:
    """Frames from the ball's entry into the view to its first detection (inf if none)."""
    radius = world.ball.radius
    a = math.pi / 4
    ball = (ROBOT_XY[0] + distance * math.cos(a), ROBOT_XY[1] + distance * math.sin(a))
    circles = [(ball[0], ball[1], radius, 2 * radius, BALL_COLOR_RGB, "ball")]
    step = turn_rate_rad_step(scale)
    edge = 0.5 * cam.hfov_rad + math.asin(radius / distance)
    heading = a - edge - (WARM_FRAMES + phase) * step  # ball to the left, out of view
    pipe = cf.CameraPipeline(q, r)
    entered = None
    for k in range(WARM_FRAMES + 4 + 2 * max_frames + int(2 * edge / step)):
        pose = (ROBOT_XY[0], ROBOT_XY[1], heading + k * step)
        _, x = pipe(render_camera(pose, world.segments, circles, cam))
        seen = ball_in_view(pose, ball, radius, cam)
        if entered is None and seen:
            entered = k
        if entered is not None:
            if x > cf.UNSEEN_X:
                return k - entered
            if not seen or k - entered >= max_frames:
                return math.inf
    return math.inf


def steady_gain(q, r) -> float:
    """Steady-state Kalman gain of the random-walk filter: p = p_prior r / (p_prior + r)."""
    p_prior = 0.5 * (q + math.sqrt(q * q + 4 * q * r))
    return p_prior / (p_prior + r)


def parse():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--phases", type=int, default=5, help="start headings per case (median)")
    ap.add_argument("--camera", default="80x60", help="WxH pixels (the teacher's and evaluation's 80x60)")
    ap.add_argument("--q", default="1e-3,1e-2,2e-2,1e-1,1", help="KALMAN_Q values")
    ap.add_argument("--r", default="1e-3,1e-2,1e-1", help="KALMAN_R values")
    ap.add_argument("--distances", default="0.2,0.35,0.5,0.65,0.8", help="m")
    ap.add_argument("--scales", default=",".join(map(str, SCALES)), help="teleop speed scales")
    ap.add_argument("--max-frames", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    return ap.parse_args()


def main():
    args = parse()
    w, h = (int(v) for v in args.camera.lower().split("x"))
    cam = CameraModel(width=w, height=h)
    world = load_world("arena")
    qs = [float(v) for v in args.q.split(",")]
    rs = [float(v) for v in args.r.split(",")]
    dists = [float(v) for v in args.distances.split(",")]
    scales = [int(v) for v in args.scales.split(",")]
    phases = np.random.default_rng(args.seed).uniform(0.0, 1.0, args.phases)
    print(
        f"camera {w}x{h}, {args.phases} phases per case; median frames from entry to detection "
        f"(never = not detected within {args.max_frames} frames in view); distances {dists} m"
    )
    print(
        "left-key turn per step (deg): " + ", ".join(f"x{s} {math.degrees(turn_rate_rad_step(s)):.2f}" for s in scales)
    )
    head = "| q | r | gain k | noise left | scale | " + " | ".join(f"{d:g} m" for d in dists) + " | worst |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for q in qs:
        for r in rs:
            k = steady_gain(q, r)
            for s in scales:
                meds = [
                    statistics.median(latency(q, r, s, d, p, world, cam, args.max_frames) for p in phases)
                    for d in dists
                ]
                cells = ["never" if math.isinf(m) else f"{m:g}" for m in meds]
                worst = cells[int(np.argmax(meds))]
                print(
                    f"| {q:g} | {r:g} | {k:.2f} | {math.sqrt(k / (2 - k)):.2f} | x{s} | "
                    + " | ".join(cells)
                    + f" | {worst} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
