"""The ego drive: a right-hand-traffic route along the streets, its speed profile and body motion.

World frame: z up, x east, metres. The LiDAR sits ``SENSOR_HEIGHT`` above the road along the
car's up axis and is sampled once per scan (``SCAN_PERIOD``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hapose.datasets.sim.streets import StreetGrid, Terrain
from hapose.geometry import make_se3, relative_to_first

SENSOR_HEIGHT = 1.73  # m, KITTI's Velodyne above the road
SCAN_PERIOD = 0.1  # s, 10 Hz
MAX_SPEED = 15.0  # m/s

_DIRS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # E, N, W, S


@dataclass(frozen=True)
class Trajectory:
    """An ego drive sampled at the scan times.

    Attributes:
        T_world_velo: ``(F, 4, 4)`` LiDAR poses in the scene's world frame (z up, x east).
        times: ``(F,)`` s, ``0.0, 0.1, ...``.
        speed: ``(F,)`` m/s.
        yaw_rate: ``(F,)`` rad/s, positive turning left.
        path_xy: ``(S, 2)`` the route's lane centre line (0.5 m steps), for building the scene.
        length: metres driven over the ``F`` scans.
    """

    T_world_velo: np.ndarray
    times: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    path_xy: np.ndarray
    length: float

    @property
    def poses_velo(self) -> np.ndarray:
        """``(F, 4, 4)`` ``T_velo_0_velo_i``, the GT a KITTI reader gives back (pose 0 = identity)."""
        P = relative_to_first(self.T_world_velo)
        P[0] = np.eye(4)
        return P


def _lane_line(grid: StreetGrid, heading: int, street: int) -> float:
    """Coordinate of the lane centre line across the street (y for E/W, x for N/S)."""
    right = np.array([_DIRS[heading][1], -_DIRS[heading][0]])
    if heading in (0, 2):
        return float(grid.ys[street] + right[1] * grid.lane_offset(1, street))
    return float(grid.xs[street] + right[0] * grid.lane_offset(0, street))


def _plan_route(grid: StreetGrid, rng: np.random.Generator, length: float) -> dict:
    """Corners and junction events of a route at least ``length`` m long.

    Starts on the E-W street through the grid origin, heading east, 8-60 m before a junction; at
    each junction goes straight (50 %), left or right (25 % each), never off the grid.
    """
    i, j = grid.origin
    heading = 0
    street = j  # index of the street being driven (ys for E/W, xs for N/S)
    y0 = _lane_line(grid, 0, j)
    cross_edge = grid.xs[i] - grid.x_half[i] - grid.x_side[i]
    start = np.array([cross_edge - rng.uniform(8.0, 60.0), y0])
    corners = [start]  # polyline vertices: start, turn corners..., end
    radii = [0.0]
    junctions = []  # (corner index before it, point of junction centre, turn, half width of cross street)
    run = 0.0
    pos = start.copy()
    while run < length:
        jx, jy = grid.xs[i], grid.ys[j]
        centre = np.array([jx, jy])
        lane_in = _lane_line(grid, heading, street)
        cross_half = grid.x_half[i] + grid.x_side[i] if heading in (0, 2) else grid.y_half[j] + grid.y_side[j]
        u = rng.uniform()
        turn = 0 if u < 0.5 else (1 if u < 0.75 else -1)  # +1 left, -1 right
        new_heading = (heading + turn) % 4
        ni, nj = i + int(_DIRS[new_heading][0]), j + int(_DIRS[new_heading][1])
        if not (0 <= ni < grid.xs.size and 0 <= nj < grid.ys.size):
            turn = 1 if turn != 1 else -1
            new_heading = (heading + turn) % 4
            ni, nj = i + int(_DIRS[new_heading][0]), j + int(_DIRS[new_heading][1])
        if turn:
            new_street = i if new_heading in (1, 3) else j
            lane_out = _lane_line(grid, new_heading, new_street)
            q = np.array([lane_out, lane_in]) if heading in (0, 2) else np.array([lane_in, lane_out])
            # Square kerb corners: a right turn needs about 10 m radius to clear them.
            R = rng.uniform(10.0, 12.5) if turn < 0 else rng.uniform(11.0, 16.0)
            run += float(np.abs(q - pos).sum())
            pos = q
            corners.append(q)
            radii.append(R)
            street = new_street
        junctions.append(
            {
                "centre": centre,
                "turn": turn,
                "corner": len(corners) - 1 if turn else None,
                "cross_half": float(cross_half),
                "stop": bool(rng.uniform() < 0.25),
                "dwell": float(rng.uniform(1.0, 4.0)),
            }
        )
        heading = new_heading
        i, j = ni, nj
        next_centre = np.array([grid.xs[i], grid.ys[j]])
        if not turn:
            run += float(np.abs(next_centre - pos).sum())
            pos = pos + _DIRS[heading] * float(np.abs(next_centre - pos).sum())
    end = pos + _DIRS[heading] * 150.0
    corners.append(end)
    radii.append(0.0)
    return {"corners": np.array(corners), "radii": np.array(radii), "junctions": junctions}


def _sample_path(corners: np.ndarray, radii: np.ndarray, ds: float):
    """Fillet a right-angled polyline and sample it every ``ds`` m.

    Returns:
        ``xy (S, 2)``, ``heading (S,)`` unwrapped rad, ``curvature (S,)`` 1/m, ``s (S,)`` m, and
        per corner the arc's ``(s_start, s_end)``.
    """
    pieces_xy = []
    arcs = {}
    s_total = 0.0
    cur = corners[0].astype(np.float64)
    n = len(corners)
    for c in range(1, n):
        d_in = corners[c] - corners[c - 1]
        d_in = d_in / np.linalg.norm(d_in)
        R = radii[c] if c < n - 1 else 0.0
        t_in = corners[c] - d_in * R
        seg = float(np.linalg.norm(t_in - cur))
        m = max(int(round(seg / ds)), 1)
        u = np.arange(m)[:, None] / m
        pieces_xy.append(cur + u * (t_in - cur))
        s_total += seg
        cur = t_in
        if R > 0:
            d_out = corners[c + 1] - corners[c]
            d_out = d_out / np.linalg.norm(d_out)
            side = float(np.sign(d_in[0] * d_out[1] - d_in[1] * d_out[0]))  # +1 left turn
            normal = np.array([-d_in[1], d_in[0]]) * side
            centre = t_in + normal * R
            arc_len = 0.5 * np.pi * R
            m = max(int(round(arc_len / ds)), 1)
            phi = np.arange(m) / m * 0.5 * np.pi * side
            a0 = math.atan2(t_in[1] - centre[1], t_in[0] - centre[0])
            pieces_xy.append(centre + R * np.stack([np.cos(a0 + phi), np.sin(a0 + phi)], axis=1))
            arcs[c] = (s_total, s_total + arc_len)
            s_total += arc_len
            cur = corners[c] + d_out * R
    pieces_xy.append(cur[None])
    xy = np.concatenate(pieces_xy)
    # Arcs met straight lines with a jump in curvature; a moving average over 6 m turns the joins
    # into smooth transitions (as steering does) while staying within centimetres of the lane.
    w = max(int(round(6.0 / ds)) | 1, 3)
    pad = np.pad(xy, ((w // 2, w // 2), (0, 0)), mode="reflect", reflect_type="odd")
    kernel = np.ones(w) / w
    xy = np.stack([np.convolve(pad[:, 0], kernel, mode="valid"), np.convolve(pad[:, 1], kernel, mode="valid")], axis=1)
    seglen = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seglen)])
    d = np.gradient(xy, s, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    curvature = np.gradient(heading, s)
    return xy, heading, curvature, s, arcs


def simulate_trajectory(
    grid: StreetGrid, terrain: Terrain, rng: np.random.Generator, num_frames: int
) -> Trajectory:
    """A KITTI-like ego drive of ``num_frames`` scans at 10 Hz along ``grid``'s streets.

    Cruise speeds of 6-14.5 m/s a street, acceleration up to 1.5 m/s^2, braking up to 2.5 m/s^2,
    turns at 2 m/s^2 lateral, stops of 1-4 s at a quarter of the junctions; 30 % of drives start
    from rest. Pitch and roll follow the ground slope under the car, plus braking dive (0.3 deg per
    m/s^2), cornering roll (0.45 deg per m/s^2) and a little suspension motion.
    """
    T = (num_frames - 1) * SCAN_PERIOD
    need = MAX_SPEED * T + 60.0
    route = _plan_route(grid, rng, need)
    ds = 0.05
    xy, heading, curvature, s, arcs = _sample_path(route["corners"], route["radii"], ds)

    # Speed caps along the path: a cruise speed per leg, slow turns, then braking distances.
    cap = np.full(s.size, MAX_SPEED)
    leg_edges = [0.0] + [a for a, _ in arcs.values()] + [s[-1]]
    for a, b in zip(leg_edges[:-1], leg_edges[1:]):
        cap[(s >= a) & (s <= b)] = rng.uniform(6.0, 14.5)
    a_lat, a_acc, a_brake = 2.0, 1.5, 2.5
    cap = np.minimum(cap, np.sqrt(a_lat / np.maximum(np.abs(curvature), 1e-6)))
    for k in range(s.size - 2, -1, -1):  # backward pass: brake in time for every cap
        cap[k] = min(cap[k], math.sqrt(cap[k + 1] ** 2 + 2.0 * a_brake * (s[k + 1] - s[k])))

    stops = []
    s_corner = {c: a for c, (a, _) in arcs.items()}
    for jn in route["junctions"]:
        if not jn["stop"]:
            continue
        if jn["turn"]:
            s_stop = s_corner[jn["corner"]] - 2.0
        else:
            d = np.linalg.norm(xy - jn["centre"], axis=1)
            s_stop = s[int(np.argmin(d))] - jn["cross_half"] - 2.0
        stops.append((s_stop, jn["dwell"]))
    stops.sort()

    dt = 0.01
    steps_per_frame = int(round(SCAN_PERIOD / dt))
    pos, v = 0.0, (0.0 if rng.uniform() < 0.3 else float(cap[0]))
    stops = [st for st in stops if st[0] > v * v / (2.0 * a_brake) + 5.0]  # no stop it cannot make
    wait_until = -1.0
    acc_f = 0.0
    s_frames, v_frames, acc_frames = [], [], []
    t = 0.0
    for step in range(steps_per_frame * (num_frames - 1) + 1):
        if step % steps_per_frame == 0:
            s_frames.append(pos)
            v_frames.append(v)
            acc_frames.append(acc_f)
        t = step * dt
        if t < wait_until:
            v_new = 0.0
        else:
            c = float(np.interp(pos, s, cap))
            if stops:
                gap = stops[0][0] - pos
                c = min(c, math.sqrt(0.0025 + 2.0 * a_brake * max(gap, 0.0)))
                if gap <= 0.0:
                    wait_until = t + stops[0][1]
                    stops.pop(0)
                    c = 0.0
            v_new = min(v + a_acc * dt, c)
            v_new = max(v_new, 0.0)
        acc = (v_new - v) / dt
        acc_f += (acc - acc_f) * (dt / 0.4)  # the body lags the wheels
        v = v_new
        pos += v * dt

    s_f = np.asarray(s_frames)
    x = np.interp(s_f, s, xy[:, 0])
    y = np.interp(s_f, s, xy[:, 1])
    yaw = np.interp(s_f, s, heading)
    kappa = np.interp(s_f, s, curvature)
    speed = np.asarray(v_frames)
    yaw_rate = speed * kappa
    acc_long = np.asarray(acc_frames)

    # Slope of the ground under the car (1.4 m either way along and across its heading).
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    h = 1.4
    z = terrain.height(x, y)
    dz_f = terrain.height(x + h * fwd[:, 0], y + h * fwd[:, 1]) - terrain.height(x - h * fwd[:, 0], y - h * fwd[:, 1])
    dz_l = terrain.height(x + h * left[:, 0], y + h * left[:, 1]) - terrain.height(x - h * left[:, 0], y - h * left[:, 1])
    t_f = np.arange(num_frames) * SCAN_PERIOD
    ph = rng.uniform(0, 2 * np.pi, size=4)
    pitch = -np.arctan(dz_f / (2 * h)) + np.radians(0.3) * acc_long + np.radians(0.05) * np.sin(2 * np.pi * 1.3 * t_f + ph[0]) * np.minimum(speed / 5.0, 1.0)
    roll = np.arctan(dz_l / (2 * h)) + np.radians(0.45) * speed * yaw_rate + np.radians(0.04) * np.sin(2 * np.pi * 0.9 * t_f + ph[1]) * np.minimum(speed / 5.0, 1.0)

    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((num_frames, 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    base = np.stack([x, y, z], axis=1)
    T_world_velo = make_se3(R, base + R[:, :, 2] * SENSOR_HEIGHT)
    keep = s <= s_f[-1] + 1.0
    path = xy[keep][:: int(round(0.5 / ds))]
    if path.shape[0] == 0 or not np.allclose(path[-1], xy[keep][-1]):
        path = np.concatenate([path, xy[keep][-1:]])
    return Trajectory(T_world_velo, t_f, speed, yaw_rate, path, float(s_f[-1]))
