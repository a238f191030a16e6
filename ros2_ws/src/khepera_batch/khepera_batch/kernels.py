"""Numba kernels of the batch engine: geometry, IR sensing and one robot's step.

Every function here works on one robot and is called from the parallel loops of
episodes.py (prange over robots). They repeat, operation for operation, the reference
code of the pymunk simulator (kinematics.arc_displacement, geometry.ray_segments,
ray_circles, circle_clearance, ir_sensor.reading_from_distance), so that the same pose,
command and noise give the same numbers; tests/test_batch_agreement.py holds them to it.

Array layouts (built by engine.py):
  geo  = WorldSet.kernel_args(): (edge_a, edge_e, circles, radii, circ_range, grid_origin,
         grid_shape, cell_base, cell_ptr, cell_quads, cell_m, quad_box)
  mc   = model constants, float64, indices below (MC_*)
  irg  = (sensor_cs (8, 2), ray_cs (8, n_rays, 2), curve_x (n,), curve_y (n,)): cos/sin of
         the sensor angles and of sensor angle + ray offset, and the IR curve (m, value)
  dp   = per-robot disturbance, (B, DP_SIZE), indices below (DP_*)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Model constants (mc).
MC_RADIUS, MC_WHEEL_BASE, MC_SPEED_UNIT, MC_DT, MC_SUBSTEPS = 0, 1, 2, 3, 4
MC_PULSE_FACTOR, MC_IR_RANGE, MC_IR_FLOOR, MC_IR_SD, MC_WHEEL_SD = 5, 6, 7, 8, 9
MC_SPEED_LIMIT, MC_IR_MAX, MC_TOL = 10, 11, 12
MC_COMMAND_MODE, MC_COVER_R = 13, 14  # profiles.COMMAND_MODE_CODE; coverage disc radius (0: centre)
MC_SIZE = 15
# Per-robot disturbance (dp), disturbances.Disturbance in numbers.
DP_OFF_L, DP_OFF_R, DP_WEAR_L, DP_WEAR_R, DP_TAU, DP_T_THR = 0, 1, 2, 3, 4, 5
DP_KICK_THR, DP_KICK_HEADING_SD, DP_KICK_SLIDE_SD, DP_HAS_KICKS = 6, 7, 8, 9
DP_SIZE = 10

# The helpers below allocate nothing, so they are compiled without numba's reference
# counting (_nrt=False, a private flag, tested with numba 0.68): with refcounting, every
# array argument costs an atomic incref/decref pair per call that LLVM can't always
# remove, ~20 ns on each of the millions of calls (doc/batch_engine.md, measurements).
# error_model="numpy": no ZeroDivisionError check per division (the divisions that could
# see a zero are guarded).
HOT = dict(cache=True, _nrt=False, error_model="numpy")

# Ray prefilter slack: a segment is skipped without division only when it is missed by
# more than this relative margin; the rest are tested with the reference's divisions.
_SLACK = 1e-9
_FAN_MARGIN = 1e-6  # m, around a sensor's fan of rays (see sense())


@njit(**HOT)
def arc_factor(h):
    """sin(h)/h, 1 - h^2/6 below 1e-6 rad (kinematics.arc_factor)."""
    if abs(h) < 1e-6:
        return 1.0 - h * h / 6.0
    return math.sin(h) / h


@njit(**HOT)
def quantise(c, mode):
    """What the robot executes of command c (profiles.quantise): mode 0 rint (half to
    even), 1 trunc (towards zero), 2 the float itself (thesis §3.3.4 float runs)."""
    if mode == 0.0:
        return np.rint(c)
    if mode == 1.0:
        return float(math.trunc(c))
    return c


@njit(**HOT)
def cell_range(x, y, w, geo):
    """(lo, hi) into cell_quads of the grid cell holding (x, y) in world w; (0, 0) outside."""
    origin, shape, base, ptr, cell_m = geo[5], geo[6], geo[7], geo[8], geo[10]
    fx = (x - origin[w, 0]) / cell_m
    fy = (y - origin[w, 1]) / cell_m
    if not (fx >= 0.0 and fy >= 0.0):  # also false for NaN
        return 0, 0
    ix, iy = int(fx), int(fy)
    nx, ny = shape[w, 0], shape[w, 1]
    if ix >= nx or iy >= ny:
        return 0, 0
    c = base[w] + iy * nx + ix
    return ptr[c], ptr[c + 1]


@njit(**HOT)
def clearance(x, y, w, geo, radius):
    """Free distance (m) between the robot disc at (x, y) and the static obstacles of
    world w: negative on overlap, -(distance + radius) with the centre inside a box
    (geometry.circle_clearance, which expects counter-clockwise corners; here either
    orientation); inf with nothing within the grid's reach."""
    edge_a, edge_e, circles, radii, circ_range, cell_quads = geo[0], geo[1], geo[2], geo[3], geo[4], geo[9]
    lo, hi = cell_range(x, y, w, geo)
    best = np.inf
    inside = False
    for k in range(lo, hi):
        q = cell_quads[k]
        all_in = True
        for j in range(4):
            ax, ay = edge_a[q, j, 0], edge_a[q, j, 1]
            ex, ey = edge_e[q, j, 0], edge_e[q, j, 1]
            apx, apy = x - ax, y - ay
            len2 = ex * ex + ey * ey
            u = (apx * ex + apy * ey) / (len2 if len2 > 0 else 1.0)
            u = min(max(u, 0.0), 1.0)
            dx, dy = x - (ax + u * ex), y - (ay + u * ey)
            d = math.sqrt(dx * dx + dy * dy)
            if d < best:
                best = d
            if (ex * apy - ey * apx) * geo[11][q, 4] < 0:  # times the corner orientation
                all_in = False
        inside = inside or all_in
    clear = np.inf
    if hi > lo:
        clear = best - radius
        if inside:
            clear = -radius - clear - radius
    for c in range(circ_range[w, 0], circ_range[w, 1]):
        dx, dy = x - circles[c, 0], y - circles[c, 1]
        gap = math.sqrt(dx * dx + dy * dy) - radius - radii[c]
        if gap < clear:
            clear = gap
    return clear


@njit(**HOT)
def fan_quad(ox, oy, c, s, rays, q, edge_a, edge_e, box, t_max, best):
    """min(best, distance to box q along the nearest of a sensor's unit rays from (ox, oy)):
    rays (n, 2) are the cos/sin of sensor angle + ray offset, turned by the heading
    (c, s) = cos/sin(theta). Each ray's hit with the arithmetic of geometry.ray_segments;
    hits beyond t_max may be left out.

    From outside a convex box the nearest hit is where the ray enters, on an edge that
    faces it (outward normal . d < 0, i.e. denom * orientation < 0): the other edges are
    skipped. A sensor never starts inside a box (the robot never overlaps one). Edge by
    edge, what does not depend on the ray (a - o, tn) is computed once, and an edge whose
    line has the sensor on the box's side (tn * orientation > 0) is skipped for all rays:
    a facing ray has denom of sign -orientation, so its t = tn / denom would be < 0.
    It takes the three arrays it reads (geo[0], geo[1], geo[11]), not the whole geo tuple:
    passing the 12 arrays' structures on each of a sensing's ~5 calls cost a fifth of the
    sensing (doc/batch_engine.md, measurements)."""
    orient = box[q, 4]  # +1 counter-clockwise corners, -1 clockwise
    for j in range(4):
        ex, ey = edge_e[q, j, 0], edge_e[q, j, 1]
        aox, aoy = edge_a[q, j, 0] - ox, edge_a[q, j, 1] - oy
        tn = aox * ey - aoy * ex
        if tn * orient > 0:
            continue
        for r in range(rays.shape[0]):
            rc, rs = rays[r, 0], rays[r, 1]
            dx, dy = c * rc - s * rs, s * rc + c * rs
            denom = dx * ey - dy * ex
            if denom * orient >= 0:
                continue
            un = aox * dy - aoy * dx
            # Skip without dividing what the divisions below would reject anyway.
            t_lim = min(best, t_max) * (1.0 + _SLACK)
            if denom > 0:
                if tn < 0 or un < 0 or un > denom * (1.0 + _SLACK) or tn > t_lim * denom:
                    continue
            elif tn > 0 or un > 0 or un < denom * (1.0 + _SLACK) or tn < t_lim * denom:
                continue
            t = tn / denom
            u = un / denom
            if t >= 0 and u >= 0 and u <= 1 and t < best:
                best = t
    return best


@njit(**HOT)
def ray_circle(ox, oy, dx, dy, cx, cy, radius, best):
    """min(best, distance along the ray to the circle) (geometry.ray_circles: 0 from inside)."""
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    cc = (fx * fx + fy * fy) - radius**2
    disc = b * b - cc
    t = 0.0 if cc <= 0 else -b - math.sqrt(max(disc, 0.0))
    if disc >= 0 and t >= 0 and t < best:
        return t
    return best


@njit(**HOT)
def reading(d, xp, fp, mc, z):
    """Raw IR value (float, integer-valued) for distance d (m) and standard normal z
    (ir_sensor.reading_from_distance with reflectivity 1; np.interp's arithmetic) on the IR
    curve xp (m), fp (irg[2], irg[3]; passed alone, not in irg: see fan_quad)."""
    n = xp.shape[0]
    if d < xp[0]:
        refl = mc[MC_IR_MAX]
    elif d > xp[n - 1]:
        refl = 0.0
    elif d == xp[n - 1]:
        refl = fp[n - 1]
    else:
        j = 0
        while xp[j + 1] <= d:
            j += 1
        if xp[j] == d:
            refl = fp[j]
        else:
            slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
            refl = slope * (d - xp[j]) + fp[j]
    value = max(refl * 1.0, mc[MC_IR_FLOOR])
    if mc[MC_IR_SD] > 0:
        value = value + mc[MC_IR_SD] * z
    return min(max(np.rint(value), 0.0), mc[MC_IR_MAX])


@njit(**HOT)
def sense(b, w, pose, geo, mc, irg, z, prox, dist):
    """IR readings prox[b] (8,) and distances dist[b] (m, inf beyond the IR range) of
    robot b at pose[b]; z (8,) standard normals (used only if the noise sd > 0).

    A sensor's rays start on the body edge and matter up to the IR range: the boxes of
    the robot's grid cell are tested only where their bounding box meets the bounding
    box of the sensor's fan of rays."""
    x, y, th = pose[b, 0], pose[b, 1], pose[b, 2]
    r, t_max = mc[MC_RADIUS], mc[MC_IR_RANGE]
    c, s = math.cos(th), math.sin(th)
    sensor_cs, ray_cs, curve_x, curve_y = irg[0], irg[1], irg[2], irg[3]
    edge_a, edge_e, circles, radii, circ_range = geo[0], geo[1], geo[2], geo[3], geo[4]
    cell_quads, box = geo[9], geo[11]
    n_rays = ray_cs.shape[1]
    lo, hi = cell_range(x, y, w, geo)
    for i in range(sensor_cs.shape[0]):
        sc, ss = sensor_cs[i, 0], sensor_cs[i, 1]
        ox = x + r * (c * sc - s * ss)
        oy = y + r * (s * sc + c * ss)
        fx0, fy0, fx1, fy1 = ox, oy, ox, oy  # bounding box of the fan of rays
        for j in range(n_rays):
            ex = ox + t_max * (c * ray_cs[i, j, 0] - s * ray_cs[i, j, 1])
            ey = oy + t_max * (s * ray_cs[i, j, 0] + c * ray_cs[i, j, 1])
            fx0, fx1, fy0, fy1 = min(fx0, ex), max(fx1, ex), min(fy0, ey), max(fy1, ey)
        fx0, fy0, fx1, fy1 = fx0 - _FAN_MARGIN, fy0 - _FAN_MARGIN, fx1 + _FAN_MARGIN, fy1 + _FAN_MARGIN
        # d = the nearest hit over the fan's rays and the boxes: a min, so the boxes and
        # rays may come in any order, each from the best so far (fan_quad then rejects
        # more hits before dividing), and the fan test is made once per box.
        d = np.inf
        for k in range(lo, hi):
            q = cell_quads[k]
            if box[q, 0] <= fx1 and box[q, 2] >= fx0 and box[q, 1] <= fy1 and box[q, 3] >= fy0:
                d = fan_quad(ox, oy, c, s, ray_cs[i], q, edge_a, edge_e, box, t_max, d)
        for k in range(circ_range[w, 0], circ_range[w, 1]):
            for j in range(n_rays):
                rc, rs = ray_cs[i, j, 0], ray_cs[i, j, 1]
                d = ray_circle(ox, oy, c * rc - s * rs, s * rc + c * rs, circles[k, 0], circles[k, 1], radii[k], d)
        dist[b, i] = d if d <= t_max else np.inf
        prox[b, i] = reading(d, curve_x, curve_y, mc, z[i])


@njit(**HOT)
def wheel_offsets(d, time_s):
    """(left, right) speed offsets (units) at time_s of a robot with disturbance row d
    (DP_SIZE,): calibration + wear (disturbances.wheel_offsets_units)."""
    off_l, off_r = d[DP_OFF_L], d[DP_OFF_R]
    wl, wr = d[DP_WEAR_L], d[DP_WEAR_R]
    if wl == 0.0 and wr == 0.0:
        return off_l, off_r
    tau = d[DP_TAU]
    f = min(1.0, math.log1p(max(time_s, 0.0) / tau) / math.log1p(d[DP_T_THR] / tau))
    return off_l + wl * f, off_r + wr * f


@njit(**HOT)
def path_blocked(x0, y0, th0, v, omega, w, geo, mc, clear0, clear1, limit):
    """True when one of the pymunk simulator's substep poses (the arc at k dt / substeps,
    k = 1 .. substeps - 1) overlaps an obstacle by more than -limit. Skipped, as it can't
    overlap, when clearance is 1-Lipschitz: clear0 + clear1 > arc length."""
    dt, n = mc[MC_DT], int(mc[MC_SUBSTEPS])
    cap = mc[MC_IR_RANGE]  # clearances beyond the grid's reach are only bounds
    if min(clear0, cap) + min(clear1, cap) > abs(v) * dt:
        return False
    h = dt / n
    for k in range(1, n):
        tk = k * h
        half = 0.5 * (omega * tk)
        chord = v * tk * arc_factor(half)
        xk = x0 + chord * math.cos(th0 + half)
        yk = y0 + chord * math.sin(th0 + half)
        if clearance(xk, yk, w, geo, mc[MC_RADIUS]) < limit:
            return True
    return False


@njit(**HOT)
def step(b, w, cmd_l, cmd_r, time_s, zw, zk, geo, mc, d, pose, clear, enc, exe):
    """One control period of robot b, steps 1-4 of the simulator's order (module
    docstring of simulator.py), the batch way: the robot moves only if it can.

    cmd_l, cmd_r: wheel command, speed units; zw (2,), zk (3,): standard normals; d: the
    robot's disturbance row (DP_SIZE,).
    Updates pose[b] (x m, y m, theta rad unwrapped), clear[b] (clearance of the new pose,
    m), enc[b] (encoder pulses), exe[b] (rim speed, units). Returns the contact flag: the
    commanded arc would overlap an obstacle (at its end or at a substep pose, as
    simulator.commanded_path_clearances) deeper than the robot already is; the robot
    then keeps its position and turns on the spot by the commanded rotation (thesis
    A.1: "movements if possible").
    """
    lim, mode = mc[MC_SPEED_LIMIT], mc[MC_COMMAND_MODE]
    ql = quantise(min(max(cmd_l, -lim), lim), mode)  # the robot runs integers (or floats)
    qr = quantise(min(max(cmd_r, -lim), lim), mode)
    sd = mc[MC_WHEEL_SD]
    nl = sd * zw[0] if sd > 0 else 0.0
    nr = sd * zw[1] if sd > 0 else 0.0
    off_l, off_r = wheel_offsets(d, time_s)
    rim_l, rim_r = (ql + nl) + off_l, (qr + nr) + off_r
    exe[b, 0], exe[b, 1] = rim_l, rim_r
    enc[b, 0] = enc[b, 0] + (ql + nl) * mc[MC_PULSE_FACTOR]  # encoders: no disturbance
    enc[b, 1] = enc[b, 1] + (qr + nr) * mc[MC_PULSE_FACTOR]
    left, right = rim_l * mc[MC_SPEED_UNIT], rim_r * mc[MC_SPEED_UNIT]
    v, omega = 0.5 * (left + right), (right - left) / mc[MC_WHEEL_BASE]
    dt = mc[MC_DT]
    x0, y0, th0 = pose[b, 0], pose[b, 1], pose[b, 2]
    dth = omega * dt
    half = 0.5 * dth
    chord = v * dt * arc_factor(half)
    x1, y1 = x0 + chord * math.cos(th0 + half), y0 + chord * math.sin(th0 + half)
    r = mc[MC_RADIUS]
    clear1 = clearance(x1, y1, w, geo, r)
    limit = min(0.0, clear[b]) - mc[MC_TOL]
    contact = clear1 < limit or path_blocked(x0, y0, th0, v, omega, w, geo, mc, clear[b], clear1, limit)
    if contact:
        pose[b, 2] = th0 + dth
    else:
        pose[b, 0], pose[b, 1], pose[b, 2] = x1, y1, th0 + dth
        clear[b] = clear1
    if d[DP_HAS_KICKS] > 0:
        kick(b, w, zk, geo, mc, d, pose, clear)
    return contact


@njit(**HOT)
def kick(b, w, zk, geo, mc, d, pose, clear):
    """An isolated kick (disturbances.kick_from_draws): heading jump, and the sideways
    slide only where it leaves the robot free (it never pushes it into a wall)."""
    if not abs(zk[0]) > d[DP_KICK_THR]:
        return
    th = pose[b, 2]
    slide = d[DP_KICK_SLIDE_SD] * zk[2]
    dx, dy = -slide * math.sin(th), slide * math.cos(th)
    pose[b, 2] = th + d[DP_KICK_HEADING_SD] * zk[1]
    if dx != 0 or dy != 0:
        x, y = pose[b, 0] + dx, pose[b, 1] + dy
        c = clearance(x, y, w, geo, mc[MC_RADIUS])
        if c >= 0:
            pose[b, 0], pose[b, 1], clear[b] = x, y, c
