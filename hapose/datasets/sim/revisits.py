"""Drives that come back over streets they drove, on purpose (``hapose simulate --revisits N``).

The :class:`Navigator` chooses the turn at each junction of the route that :mod:`.route` lays out:
it explores as the plain route does (straight on 50 %, left or right 25 % each) and, when a
stretch of street it drove can be reached late enough, takes the shortest way back over the grid
(Dijkstra over junction and heading; no U-turns, so an opposite-direction return goes around a
block) and drives the stretch again, in the same lane or in the other one, then explores on.

Topology only: junctions, headings and distances between junction centres. :mod:`.route` turns
the moves into lanes, turns and a speed profile, and the passages into scan ranges
(:class:`Revisit`).
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hapose.datasets.sim.streets import HEADINGS, StreetGrid

#: A revisit starts at least this many scans after the first pass over its stretch ended.
MIN_REVISIT_GAP_SCANS = 300
#: A revisited stretch is at least this long (m, junction centre to junction centre).
MIN_REVISIT_LENGTH = 100.0
#: How far (m, at most) the way back to a stretch may be.
_MAX_APPROACH = 3000.0
#: Metres a turn may take off the distance between junction centres (the lane corner cuts up to
#: 4.4 m, the turn's arc up to 6.9 m, the smoothing of the line a few decimetres).
_TURN_SLACK = 12.0
#: Metres the two ends of a gap may take off it (a passage through a turn sits mid-arc).
_END_SLACK = 20.0
#: Metres driven after the last revisit before the route may end.
_TAIL_AFTER = 250.0
#: The way back prefers fewer turns: metres a turn costs in the search (not in the gap).
_TURN_COST = 5.0
#: Junctions a route may pass while it still owes revisits, before the search gives up.
_MAX_PASSAGES = 20_000

Junction = tuple[int, int]
Edge = tuple[Junction, Junction]
Direction = Literal["same", "opposite"]


def _edge(a: Junction, b: Junction) -> Edge:
    """The street segment between junctions ``a`` and ``b``, either way round."""
    return (a, b) if a <= b else (b, a)


@dataclass(frozen=True)
class Stretch:
    """Consecutive street segments driven straight on, in one heading.

    Attributes:
        junctions: ``J_1 .. J_m+1``, in the order the first pass drove them.
        heading: the first pass's heading (index into ``HEADINGS``).
        first_entry: passage index (the route's junction number) of the first pass at ``J_1``.
        first_exit: passage index of the first pass at ``J_m+1``.
        exit_centre: metres (between junction centres, along the route) at ``J_m+1``.
        length: metres from ``J_1`` to ``J_m+1``.
    """

    junctions: tuple[Junction, ...]
    heading: int
    first_entry: int
    first_exit: int
    exit_centre: float
    length: float

    @property
    def edges(self) -> list[Edge]:
        return [_edge(a, b) for a, b in zip(self.junctions[:-1], self.junctions[1:])]


@dataclass(frozen=True)
class RevisitPlan:
    """A revisit as the navigator drove it: the stretch, the direction, and the passage indices at
    which the revisit entered (``entry``) and left (``exit``) it."""

    stretch: Stretch
    direction: Direction
    entry: int
    exit: int


@dataclass(frozen=True)
class Revisit:
    """A stretch of street driven again on purpose, in scans of the drive.

    Attributes:
        direction: ``"same"`` (the same lane, the same way) or ``"opposite"`` (the other lane).
        scans: ``(start, stop)``, half-open: the scans of the drive back over the stretch.
        first_pass: ``(start, stop)``, half-open: the scans of the first drive over it; ``start``
            of ``scans`` is at least ``MIN_REVISIT_GAP_SCANS`` after ``stop - 1``.
        length: metres of the stretch, junction centre to junction centre.
        junctions: grid junctions ``(i, j)`` along the stretch, in the first pass's order.
    """

    direction: Direction
    scans: tuple[int, int]
    first_pass: tuple[int, int]
    length: float
    junctions: tuple[Junction, ...]

    def to_dict(self) -> dict:
        """The record ``simulate/XX.json`` keeps of it."""
        return {
            "direction": self.direction,
            "scans": list(self.scans),
            "first_pass_scans": list(self.first_pass),
            "length_m": round(self.length, 1),
            "junctions": [list(j) for j in self.junctions],
        }


@dataclass(frozen=True)
class _Passage:
    """The route at a junction: where, arriving in which heading, the turn taken, the metres
    (between junction centres) from the first junction, turns taken before it."""

    junction: Junction
    heading: int
    turn: int
    centre: float
    turns_before: int


class Navigator:
    """The turns of a route that explores and comes back over ``revisits`` stretches it drove.

    Each revisit drives a stretch of at least ``MIN_REVISIT_LENGTH`` m that the route has driven
    once, straight on, and starts ``gap_m[k]`` m or more (revisit ``k``) after that first pass
    left it: metres between junction centres, less ``_TURN_SLACK`` a turn and ``_END_SLACK``, so
    that the lane line is at least that long.
    The directions alternate, the first drawn from ``rng``. The route may end (:meth:`done`) once
    every revisit is driven, ``_TAIL_AFTER`` m have followed the last, and at least ``min_length``
    m have been driven; nothing else depends on ``min_length``, so a longer route begins as a
    shorter one does.

    Args:
        grid: the street grid.
        rng: the navigator's own stream (exploring turns, the first direction).
        revisits: how many stretches to drive again (``>= 1``).
        gap_m: metres of lane line between a first pass and its revisit, at least, one a revisit.
        min_length: metres the route drives at least (a lower bound on its lane line).
    """

    def __init__(
        self,
        grid: StreetGrid,
        rng: np.random.Generator,
        revisits: int,
        *,
        gap_m: Sequence[float],
        min_length: float,
    ) -> None:
        self.grid = grid
        self.rng = rng
        self.revisits = int(revisits)
        if len(gap_m) != revisits:
            raise ValueError(f"{revisits} revisits need as many gaps, got {len(gap_m)}")
        self.gap_m = [float(g) for g in gap_m]
        self.min_length = float(min_length)
        first = int(rng.integers(2))
        self.directions: list[Direction] = [("same", "opposite")[(first + k) % 2] for k in range(self.revisits)]
        self.plans: list[RevisitPlan] = []
        self._passages: list[_Passage] = []
        self._counts: dict[Edge, int] = {}
        self._candidates: list[Stretch] = []
        self._queue: deque[int] = deque()
        self._run_start = 0  # passage index where the current straight run began

    # -- the route's side ---------------------------------------------------------------------

    def turn(self, i: int, j: int, heading: int) -> int:
        """The turn (+1 left, -1 right, 0 straight on) at junction ``(i, j)``, reached in ``heading``."""
        here = (i, j)
        p = len(self._passages)
        if p >= _MAX_PASSAGES and len(self.plans) < self.revisits:
            raise RuntimeError(f"no way back to a driven street found in {p} junctions")
        centre = 0.0
        turns_before = 0
        if p:
            last = self._passages[-1]
            centre = last.centre + self._distance(last.junction, here)
            turns_before = last.turns_before + (last.turn != 0)
        if not self._queue and len(self.plans) < self.revisits and (not self.plans or self.plans[-1].exit <= p):
            self._plan(p, here, heading, centre, turns_before)
        t = self._queue.popleft() if self._queue else self._explore(i, j, heading)
        self._passages.append(_Passage(here, heading, t, centre, turns_before))
        new_heading = (heading + t) % 4
        nxt = (i + HEADINGS[new_heading][0], j + HEADINGS[new_heading][1])
        e = _edge(here, nxt)
        self._counts[e] = self._counts.get(e, 0) + 1
        if t != 0:
            self._run_start = p
        self._add_candidate(p, new_heading)
        return t

    def done(self) -> bool:
        """Whether the route may end after the junction last passed."""
        if len(self.plans) < self.revisits or not self._passages:
            return False
        last_exit = self.plans[-1].exit
        if last_exit >= len(self._passages):
            return False
        last = self._passages[-1]
        driven = last.centre - _TURN_SLACK * (last.turns_before + (last.turn != 0)) - _END_SLACK
        return driven >= self.min_length and last.centre >= self._passages[last_exit].centre + _TAIL_AFTER

    # -- exploring ----------------------------------------------------------------------------

    def _on_grid(self, i: int, j: int) -> bool:
        return 0 <= i < self.grid.xs.size and 0 <= j < self.grid.ys.size

    def _explore(self, i: int, j: int, heading: int) -> int:
        """Straight on (50 %), left or right (25 % each); off the grid, the first other way on it."""
        u = self.rng.uniform()
        turn = 0 if u < 0.5 else (1 if u < 0.75 else -1)
        for t in (turn, 1 if turn != 1 else -1, 0 if turn else -1):
            h = (heading + t) % 4
            if self._on_grid(i + HEADINGS[h][0], j + HEADINGS[h][1]):
                return t
        raise RuntimeError(f"junction {(i, j)} has no street on the grid to go on by")

    def _distance(self, a: Junction, b: Junction) -> float:
        """Metres from the centre of junction ``a`` to that of ``b`` along the grid (the street
        between them where they are neighbours, a lower bound on any way between them)."""
        g = self.grid
        return float(abs(g.xs[b[0]] - g.xs[a[0]]) + abs(g.ys[b[1]] - g.ys[a[1]]))

    def _add_candidate(self, p: int, heading: int) -> None:
        """Register the shortest stretch of the current straight run that ends with move ``p``."""
        here = self._passages[p].junction
        ends = [here, (here[0] + HEADINGS[heading][0], here[1] + HEADINGS[heading][1])]
        length = self._distance(ends[0], ends[1])
        k = p
        while length < MIN_REVISIT_LENGTH and k > self._run_start:
            k -= 1
            ends.insert(0, self._passages[k].junction)
            length += self._distance(ends[0], ends[1])
        if length < MIN_REVISIT_LENGTH:
            return
        exit_centre = self._passages[p].centre + self._distance(ends[-2], ends[-1])
        self._candidates.append(Stretch(tuple(ends), heading, k, p + 1, exit_centre, length))

    # -- coming back --------------------------------------------------------------------------

    def _plan(self, p: int, here: Junction, heading: int, centre: float, turns_before: int) -> None:
        """Queue the turns back to a stretch far enough behind, if there is one.

        A stretch is a candidate once the route has left it so far behind that even the straight
        way back (metres between junction centres) would make the gap; of the candidates whose
        shortest way back (no segment of the stretch on it) does make the gap, the nearest wins.
        """
        direction = self.directions[len(self.plans)]
        gap_m = self.gap_m[len(self.plans)]
        options = []
        for st in self._candidates:
            if st.first_exit >= p or any(self._counts.get(e, 0) != 1 for e in st.edges):
                continue  # not passed yet, or driven again since: not a first pass any more
            js = st.junctions if direction == "same" else st.junctions[::-1]
            known_turns = turns_before - self._passages[st.first_exit].turns_before + 1
            lower = self._distance(here, js[0])
            if centre + lower - st.exit_centre - _TURN_SLACK * known_turns - _END_SLACK < gap_m:
                continue
            if lower <= _MAX_APPROACH:
                options.append((lower, st, js, known_turns))
        options.sort(key=lambda o: o[0])  # stable: first passes in route order break ties
        best: tuple[float, Stretch, list[int]] | None = None
        for lower, st, js, known_turns in options:
            if best is not None and lower >= best[0]:
                break
            h = st.heading if direction == "same" else (st.heading + 2) % 4
            found = self._shortest_way(
                (here[0], here[1], heading), (js[1][0], js[1][1], h), forbidden=set(st.edges), first=(js[0], js[1])
            )
            if found is None:
                continue
            turns, metres = found
            approach = metres - self._distance(js[0], js[1])
            slack = _TURN_SLACK * (known_turns + sum(t != 0 for t in turns)) + _END_SLACK
            if centre + approach - st.exit_centre - slack < gap_m:
                continue
            if best is None or approach < best[0]:
                best = (approach, st, turns)
        if best is None:
            return
        _, st, turns = best
        entry = p + len(turns) - 1
        self._queue.extend(turns + [0] * (len(st.junctions) - 2))
        self.plans.append(RevisitPlan(st, direction, entry, entry + len(st.junctions) - 1))

    def _shortest_way(
        self, start: tuple[int, int, int], goal: tuple[int, int, int], *, forbidden: set[Edge], first: Edge
    ) -> tuple[list[int], float] | None:
        """The turns from junction ``start[:2]`` (reached in heading ``start[2]``) that end driving
        from ``first[0]`` to ``first[1]`` (arriving in heading ``goal[2]``), shortest in metres
        between junction centres (a turn counts ``_TURN_COST`` more), over no ``forbidden``
        segment before that last one; and its metres. ``None`` beyond ``_MAX_APPROACH``."""
        heap: list[tuple[float, int, tuple[int, int, int]]] = [(0.0, 0, start)]
        best = {start: 0.0}
        back: dict[tuple[int, int, int], tuple[tuple[int, int, int], int, float]] = {}
        count = 1
        while heap:
            cost, _, state = heapq.heappop(heap)
            if cost > best.get(state, np.inf):
                continue
            if state == goal and state in back:
                turns, metres = [], 0.0
                while state != start:
                    prev, t, d = back[state]
                    turns.append(t)
                    metres += d
                    state = prev
                return turns[::-1], metres
            i, j, h = state
            for t in (0, 1, -1):
                h2 = (h + t) % 4
                i2, j2 = i + HEADINGS[h2][0], j + HEADINGS[h2][1]
                if not self._on_grid(i2, j2):
                    continue
                nxt = (i2, j2, h2)
                e = _edge((i, j), (i2, j2))
                if e in forbidden and not (nxt == goal and ((i, j), (i2, j2)) == first):
                    continue
                d = self._distance((i, j), (i2, j2))
                c = cost + d + _TURN_COST * (t != 0)
                if c > _MAX_APPROACH or c >= best.get(nxt, np.inf):
                    continue
                best[nxt] = c
                back[nxt] = (state, t, d)
                heapq.heappush(heap, (c, count, nxt))
                count += 1
        return None
