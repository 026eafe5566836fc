"""The ego drive: a right-hand-traffic route along the streets, its speed profile and body motion.

World frame: z up, x east, metres. The LiDAR sits ``SENSOR_HEIGHT`` above the road along the
car's up axis and is sampled once per scan (``SCAN_PERIOD``).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hapose.datasets.sim.revisits import MIN_REVISIT_GAP_SCANS, Navigator, Revisit, RevisitPlan
from hapose.datasets.sim.streets import HEADINGS, StreetGrid, Terrain
from hapose.geometry import make_se3, relative_to_first

SENSOR_HEIGHT = 1.73  # m, KITTI's Velodyne above the road
SCAN_PERIOD = 0.1  # s, 10 Hz
MAX_SPEED = 15.0  # m/s
#: Metres of lane line between a first pass and its revisit that the route is planned with, tried
#: in turn until the drive takes ``MIN_REVISIT_GAP_SCANS`` scans or more over them; the last takes
#: that long even at ``MAX_SPEED``.
REVISIT_GAPS_M = (0.0, 100.0, 200.0, 300.0, 400.0, MIN_REVISIT_GAP_SCANS * SCAN_PERIOD * MAX_SPEED)

_DIRS = np.array(HEADINGS, dtype=np.float64)  # E, N, W, S
_PATH_STEP = 0.05  # m between samples of the lane centre line
_A_LAT, _A_ACC, _A_BRAKE = 2.0, 1.5, 2.5  # m/s^2: in turns, speeding up, braking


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
        revisits: the stretches of street driven again on purpose (``revisits=`` of
            :func:`simulate_trajectory`), those that end within the ``F`` scans.
        revisit_frames: the fewest scans that hold every revisit asked for (0 when none is).
    """

    T_world_velo: np.ndarray
    times: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    path_xy: np.ndarray
    length: float
    revisits: tuple[Revisit, ...] = ()
    revisit_frames: int = 0

    @property
    def poses_velo(self) -> np.ndarray:
        """``(F, 4, 4)`` ``T_velo_0_velo_i``, the GT a KITTI reader gives back (pose 0 = identity)."""
        P = relative_to_first(self.T_world_velo)
        P[0] = np.eye(4)
        return P


@dataclass(frozen=True)
class _Junction:
    """A junction the route passes, and what the car does there.

    Attributes:
        centre: ``(2,)`` world xy of the junction centre.
        turn: +1 left, -1 right, 0 straight on.
        corner: index into the route's corners of the turn taken here (None going straight).
        cross_half: half width (m) of the crossing street, sidewalks included.
        stop: whether the car stops before the junction.
        dwell: how long (s) it stands there if it stops.
    """

    centre: np.ndarray
    turn: int
    corner: int | None
    cross_half: float
    stop: bool
    dwell: float


@dataclass(frozen=True)
class _Route:
    """A right-angled route: ``corners (C, 2)`` world xy (start, turns..., end), ``radii (C,)`` m of
    the turn at each corner (0 at the ends), and the junctions passed, in order."""

    corners: np.ndarray
    radii: np.ndarray
    junctions: list[_Junction]


@dataclass(frozen=True)
class _Path:
    """A route's lane centre line, filleted and smoothed, sampled every few centimetres.

    Attributes:
        xy: ``(S, 2)`` world positions.
        heading: ``(S,)`` unwrapped rad.
        curvature: ``(S,)`` 1/m.
        s: ``(S,)`` arc length (m).
        arcs: corner index -> ``(s_start, s_end)`` of its turn, in arc length along the filleted
            line before smoothing (``u``).
        u: ``(S,)`` arc length (m) of each sample along the filleted line before smoothing.
    """

    xy: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    s: np.ndarray
    arcs: dict[int, tuple[float, float]]
    u: np.ndarray


def _lane_line(grid: StreetGrid, heading: int, street: int) -> float:
    """Coordinate of the lane centre line across the street (y for E/W, x for N/S)."""
    right = np.array([_DIRS[heading][1], -_DIRS[heading][0]])
    if heading in (0, 2):
        return float(grid.ys[street] + right[1] * grid.lane_offset(1, street))
    return float(grid.xs[street] + right[0] * grid.lane_offset(0, street))


def _random_turn(grid: StreetGrid, rng: np.random.Generator, i: int, j: int, heading: int) -> int:
    """Straight on (50 %), left or right (25 % each) at junction ``(i, j)``; where that leaves the
    grid, left (or right, if left was the choice)."""
    u = rng.uniform()
    turn = 0 if u < 0.5 else (1 if u < 0.75 else -1)  # +1 left, -1 right
    new_heading = (heading + turn) % 4
    ni, nj = i + int(_DIRS[new_heading][0]), j + int(_DIRS[new_heading][1])
    if not (0 <= ni < grid.xs.size and 0 <= nj < grid.ys.size):
        turn = 1 if turn != 1 else -1
    return turn


def _plan_route(
    grid: StreetGrid, rng: np.random.Generator, length: float, *, navigator: Navigator | None = None
) -> _Route:
    """Corners and junction events of a route at least ``length`` m long.

    Starts on the E-W street through the grid origin, heading east, 8-60 m before a junction; at
    each junction goes straight (50 %), left or right (25 % each), never off the grid. With a
    ``navigator``, it chooses the turns and says when the route is long enough (``length`` is
    not used); ``rng`` still draws the start, the turn radii and the stops.
    """
    i, j = grid.origin
    heading = 0
    street = j  # index of the street being driven (ys for E/W, xs for N/S)
    y0 = _lane_line(grid, 0, j)
    cross_edge = grid.xs[i] - grid.x_half[i] - grid.x_side[i]
    start = np.array([cross_edge - rng.uniform(8.0, 60.0), y0])
    corners = [start]  # polyline vertices: start, turn corners..., end
    radii = [0.0]
    junctions = []
    run = 0.0
    pos = start.copy()
    while (run < length) if navigator is None else not navigator.done():
        jx, jy = grid.xs[i], grid.ys[j]
        centre = np.array([jx, jy])
        lane_in = _lane_line(grid, heading, street)
        cross_half = grid.x_half[i] + grid.x_side[i] if heading in (0, 2) else grid.y_half[j] + grid.y_side[j]
        turn = _random_turn(grid, rng, i, j, heading) if navigator is None else navigator.turn(i, j, heading)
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
            _Junction(
                centre=centre,
                turn=turn,
                corner=len(corners) - 1 if turn else None,
                cross_half=float(cross_half),
                stop=bool(rng.uniform() < 0.25),
                dwell=float(rng.uniform(1.0, 4.0)),
            )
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
    return _Route(np.array(corners), np.array(radii), junctions)


def _sample_path(corners: np.ndarray, radii: np.ndarray, ds: float) -> _Path:
    """Fillet a right-angled polyline (``corners (C, 2)``, turn ``radii (C,)``) and sample it every
    ``ds`` m."""
    pieces_xy = []
    pieces_u = []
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
        pieces_u.append(s_total + u[:, 0] * seg)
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
            pieces_u.append(s_total + np.arange(m) / m * arc_len)
            arcs[c] = (s_total, s_total + arc_len)
            s_total += arc_len
            cur = corners[c] + d_out * R
    pieces_xy.append(cur[None])
    pieces_u.append(np.array([s_total]))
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
    return _Path(xy, heading, curvature, s, arcs, np.concatenate(pieces_u))


def _speed_caps(path: _Path, rng: np.random.Generator) -> np.ndarray:
    """``(S,)`` the highest speed (m/s) allowed at each path sample: a cruise speed per leg, slow
    turns, then braking in time for every cap."""
    s = path.s
    cap = np.full(s.size, MAX_SPEED)
    leg_edges = [0.0] + [a for a, _ in path.arcs.values()] + [s[-1]]
    for a, b in zip(leg_edges[:-1], leg_edges[1:]):
        cap[(s >= a) & (s <= b)] = rng.uniform(6.0, 14.5)
    cap = np.minimum(cap, np.sqrt(_A_LAT / np.maximum(np.abs(path.curvature), 1e-6)))
    for k in range(s.size - 2, -1, -1):  # backward pass: brake in time for every cap
        cap[k] = min(cap[k], math.sqrt(cap[k + 1] ** 2 + 2.0 * _A_BRAKE * (s[k + 1] - s[k])))
    return cap


def _junction_stops(
    route: _Route, path: _Path, passage_s: Callable[[int], float] | None = None
) -> list[tuple[float, float]]:
    """``[(s_stop, dwell), ...]`` sorted: where (m along the path) the car stops, and for how long (s).

    Before a junction it goes straight through, the stop is placed from the path's point nearest
    the junction's centre, wherever along the path that is; given ``passage_s`` (:func:`_passage_s`),
    from this passage's own point. A route that passes a junction twice needs the latter (the
    former can stop the car at the other passage); routes without revisits keep the former, so
    that they stay the drives they were.
    """
    stops = []
    s_corner = {c: a for c, (a, _) in path.arcs.items()}
    for p, jn in enumerate(route.junctions):
        if not jn.stop:
            continue
        if jn.turn:
            if jn.corner is None:  # a junction turned at always has its corner (_plan_route)
                raise KeyError(None)
            s_stop = s_corner[jn.corner] - 2.0
        elif passage_s is not None:
            s_stop = passage_s(p) - jn.cross_half - 2.0
        else:
            d = np.linalg.norm(path.xy - jn.centre, axis=1)
            s_stop = path.s[int(np.argmin(d))] - jn.cross_half - 2.0
        stops.append((s_stop, jn.dwell))
    stops.sort()
    return stops


def _drive_along(
    s: np.ndarray, cap: np.ndarray, stops: list[tuple[float, float]], rng: np.random.Generator, *, num_frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the car along the path at 100 Hz under the caps, stopping at ``stops``.

    Returns:
        At each of the ``num_frames`` scans: ``(F,)`` arc length (m), speed (m/s) and the
        longitudinal acceleration the body feels (m/s^2, low-passed).
    """
    dt = 0.01
    steps_per_frame = int(round(SCAN_PERIOD / dt))
    pos, v = 0.0, (0.0 if rng.uniform() < 0.3 else float(cap[0]))
    stops = [st for st in stops if st[0] > v * v / (2.0 * _A_BRAKE) + 5.0]  # no stop it cannot make
    wait_until = -1.0
    acc_f = 0.0
    s_frames, v_frames, acc_frames = [], [], []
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
                c = min(c, math.sqrt(0.0025 + 2.0 * _A_BRAKE * max(gap, 0.0)))
                if gap <= 0.0:
                    wait_until = t + stops[0][1]
                    stops.pop(0)
                    c = 0.0
            v_new = min(v + _A_ACC * dt, c)
            v_new = max(v_new, 0.0)
        acc = (v_new - v) / dt
        acc_f += (acc - acc_f) * (dt / 0.4)  # the body lags the wheels
        v = v_new
        pos += v * dt
    return np.asarray(s_frames), np.asarray(v_frames), np.asarray(acc_frames)


def _rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from ``(F,)`` angles (rad)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((yaw.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R


def simulate_trajectory(
    grid: StreetGrid, terrain: Terrain, rng: np.random.Generator, *, num_frames: int, revisits: int = 0
) -> Trajectory:
    """A KITTI-like ego drive of ``num_frames`` scans at 10 Hz along ``grid``'s streets.

    Cruise speeds of 6-14.5 m/s a street, acceleration up to 1.5 m/s^2, braking up to 2.5 m/s^2,
    turns at 2 m/s^2 lateral, stops of 1-4 s at a quarter of the junctions; 30 % of drives start
    from rest. Pitch and roll follow the ground slope under the car, plus braking dive (0.3 deg per
    m/s^2), cornering roll (0.45 deg per m/s^2) and a little suspension motion.

    With ``revisits`` N > 0 the route comes back N times over a stretch of at least
    ``MIN_REVISIT_LENGTH`` m it drove, at least ``MIN_REVISIT_GAP_SCANS`` scans after it left it,
    in the same and in the opposite direction by turns (:class:`~.revisits.Navigator`); the
    returned ``revisits`` say where, ``revisit_frames`` how many scans hold them all. Each
    revisit's route is planned with the shortest gap of ``REVISIT_GAPS_M`` whose drive keeps it
    ``MIN_REVISIT_GAP_SCANS`` scans from its first pass. Such a drive draws its route, speeds and
    body motion from streams of their own, and its route does not depend on ``num_frames``: its
    first F scans are the same whatever number of scans is asked for. ``revisits=0`` draws as
    SIM_VERSION 1 did, from one stream in turn.
    """
    T = (num_frames - 1) * SCAN_PERIOD
    plans: list[RevisitPlan] = []
    if revisits:
        streams = rng.spawn(4)
        gaps = _revisit_gaps(grid, streams, revisits)
        route, path, cap, stops, plans = _revisit_route(grid, streams, gaps, min_length=MAX_SPEED * T + 150.0)
        drive_rng = copy.deepcopy(streams[3])
    else:
        route = _plan_route(grid, rng, MAX_SPEED * T + 60.0)
        path = _sample_path(route.corners, route.radii, _PATH_STEP)
        cap = _speed_caps(path, rng)
        stops = _junction_stops(route, path)
        drive_rng = rng
    s, xy = path.s, path.xy
    s_f, speed, acc_long = _drive_along(s, cap, stops, drive_rng, num_frames=num_frames)

    x = np.interp(s_f, s, xy[:, 0])
    y = np.interp(s_f, s, xy[:, 1])
    yaw = np.interp(s_f, s, path.heading)
    kappa = np.interp(s_f, s, path.curvature)
    yaw_rate = speed * kappa

    # Slope of the ground under the car (1.4 m either way along and across its heading).
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    h = 1.4
    z = terrain.height(x, y)
    dz_f = terrain.height(x + h * fwd[:, 0], y + h * fwd[:, 1]) - terrain.height(x - h * fwd[:, 0], y - h * fwd[:, 1])
    dz_l = (
        terrain.height(x + h * left[:, 0], y + h * left[:, 1]) - terrain.height(x - h * left[:, 0], y - h * left[:, 1])
    )
    t_f = np.arange(num_frames) * SCAN_PERIOD
    ph = drive_rng.uniform(0, 2 * np.pi, size=4)
    pitch = (
        -np.arctan(dz_f / (2 * h))
        + np.radians(0.3) * acc_long
        + np.radians(0.05) * np.sin(2 * np.pi * 1.3 * t_f + ph[0]) * np.minimum(speed / 5.0, 1.0)
    )
    roll = (
        np.arctan(dz_l / (2 * h))
        + np.radians(0.45) * speed * yaw_rate
        + np.radians(0.04) * np.sin(2 * np.pi * 0.9 * t_f + ph[1]) * np.minimum(speed / 5.0, 1.0)
    )

    R = _rotation(yaw, pitch, roll)
    base = np.stack([x, y, z], axis=1)
    T_world_velo = make_se3(R, base + R[:, :, 2] * SENSOR_HEIGHT)
    keep = s <= s_f[-1] + 1.0
    path_xy = xy[keep][:: int(round(0.5 / _PATH_STEP))]
    if path_xy.shape[0] == 0 or not np.allclose(path_xy[-1], xy[keep][-1]):
        path_xy = np.concatenate([path_xy, xy[keep][-1:]])
    found: tuple[Revisit, ...] = ()
    needed = 0
    if revisits:
        found, needed = _revisit_scans(route, path, plans, s_f, _longer_drive(path, cap, stops, streams[3]))
    return Trajectory(T_world_velo, t_f, speed, yaw_rate, path_xy, float(s_f[-1]), found, needed)


def _revisit_route(
    grid: StreetGrid, streams: list[np.random.Generator], gaps: list[float], *, min_length: float
) -> tuple[_Route, _Path, np.ndarray, list[tuple[float, float]], list[RevisitPlan]]:
    """A route with revisits planned with ``gaps`` (m, one a revisit), drawn from copies of
    ``streams`` (navigator, route, speed caps, drive): its path, speed caps, stops and revisits."""
    nav_rng, route_rng, cap_rng = (copy.deepcopy(g) for g in streams[:3])
    navigator = Navigator(grid, nav_rng, len(gaps), gap_m=gaps, min_length=min_length)
    route = _plan_route(grid, route_rng, 0.0, navigator=navigator)
    path = _sample_path(route.corners, route.radii, _PATH_STEP)
    cap = _speed_caps(path, cap_rng)
    return route, path, cap, _junction_stops(route, path, _passage_s(route, path)), navigator.plans


def _longer_drive(
    path: _Path, cap: np.ndarray, stops: list[tuple[float, float]], drive_rng: np.random.Generator
) -> Callable[[float], np.ndarray]:
    """``drive(s_end)``: the drive's ``s_f`` (m along the path at each scan) over as many scans as
    it takes to pass ``s_end`` (a copy of ``drive_rng`` for each)."""

    def drive(s_end: float) -> np.ndarray:
        n = 512
        while True:
            s_f = _drive_along(path.s, cap, stops, copy.deepcopy(drive_rng), num_frames=n)[0]
            if s_f[-1] >= s_end:
                return s_f
            n *= 2

    return drive


def _revisit_gaps(grid: StreetGrid, streams: list[np.random.Generator], revisits: int) -> list[float]:
    """For each revisit in turn, the shortest of ``REVISIT_GAPS_M`` that keeps it
    ``MIN_REVISIT_GAP_SCANS`` scans or more from its first pass (the last always does)."""
    gaps = [REVISIT_GAPS_M[0]] * revisits
    for k in range(revisits):
        for g in REVISIT_GAPS_M:
            gaps[k] = g
            route, path, cap, stops, plans = _revisit_route(grid, streams, gaps, min_length=0.0)
            s_at = _passage_s(route, path)
            s_f = _longer_drive(path, cap, stops, streams[3])(s_at(plans[k].entry))
            entry = int(np.searchsorted(s_f, s_at(plans[k].entry)))
            first_exit = int(np.searchsorted(s_f, s_at(plans[k].stretch.first_exit)))
            if entry - (first_exit - 1) >= MIN_REVISIT_GAP_SCANS:
                break
    return gaps


def _passage_u(route: _Route, path: _Path, turns_before: int, p: int) -> float:
    """Where (``u``, m along the filleted line) the route passes its ``p``-th junction: mid-turn
    where it turns, level with the junction centre where it goes straight on (``turns_before``
    turns before it)."""
    jn = route.junctions[p]
    if jn.corner is not None:
        a, b = path.arcs[jn.corner]
        return 0.5 * (a + b)
    c = turns_before  # the corner the current leg starts from
    d = route.corners[c + 1] - route.corners[c]
    along = float(np.dot(jn.centre - route.corners[c], d / np.linalg.norm(d)))
    return (path.arcs[c][1] if c else 0.0) + along - float(route.radii[c])


def _passage_s(route: _Route, path: _Path) -> Callable[[int], float]:
    """``s_at(p)``: metres along the (smoothed) path where the route passes its ``p``-th junction."""
    turns_before = np.concatenate([[0], np.cumsum([jn.turn != 0 for jn in route.junctions])])

    def s_at(p: int) -> float:
        return float(np.interp(_passage_u(route, path, int(turns_before[p]), p), path.u, path.s))

    return s_at


def _revisit_scans(
    route: _Route,
    path: _Path,
    plans: list[RevisitPlan],
    s_f: np.ndarray,
    longer: Callable[[float], np.ndarray],
) -> tuple[tuple[Revisit, ...], int]:
    """The navigator's revisits in scans: those within the drive's ``s_f (F,)`` (m along the path
    at each scan), and the fewest scans that hold them all (``longer(s)`` drives past ``s``)."""
    s_at = _passage_s(route, path)
    found = []
    for plan in plans:
        st = plan.stretch
        first = (s_at(st.first_entry), s_at(st.first_exit))
        again = (s_at(plan.entry), s_at(plan.exit))
        if s_f[-1] < again[1]:
            break  # ends after the last scan
        first_scans = (int(np.searchsorted(s_f, first[0])), int(np.searchsorted(s_f, first[1])))
        scans = (int(np.searchsorted(s_f, again[0])), int(np.searchsorted(s_f, again[1])))
        if scans[0] - (first_scans[1] - 1) < MIN_REVISIT_GAP_SCANS:  # _revisit_gaps rules it out
            raise RuntimeError(f"revisit at scans {scans} comes too soon after its first pass at {first_scans}")
        found.append(Revisit(plan.direction, scans, first_scans, st.length, st.junctions))
    end = s_at(plans[-1].exit)
    if s_f[-1] < end:
        s_f = longer(end)
    return tuple(found), int(np.searchsorted(s_f, end)) + 1
