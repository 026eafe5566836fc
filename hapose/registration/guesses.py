"""Robust initialization of the consecutive pairs: several guesses a pair, the one that registers best.

No single guess holds everywhere: the network's step can be metres off on a scene unlike its
training drives, the constant-velocity step (the previous refined step) fails where the car brakes
or turns hard at a low scan rate, and the identity fails at speed. Each consecutive pair ``(i, i +
1)`` is registered from its first guess (the initial trajectory's step, or constant velocity); only
where that registers poorly (not accepted, or a fitness under ``retry_fitness``), where the guess or
its result disagrees with the constant-velocity step by more than ICP's basin, or where there is no
constant-velocity step yet (the drive's first pair) are the other guesses tried, near-duplicates of
a guess already tried dropped. The result kept is the one that registers best
(:func:`score`: accepted first, then fitness and inlier RMSE, with a penalty for disagreeing with
the constant-velocity step that decides between the positions a corridor leaves free); where no
guess registers, each is registered again coarse then fine (a wider basin: a first window of a
low scan rate can have every guess metres off), and where none registers even so, the first guess
stays, as a weak edge.

ICP from a guess metres off can converge to a wrong place that still registers well (fitness
0.78 for a step 3 m off on a simulated street), so a guess outside the basin is tried against
the others even where its own result looks good; the score then decides.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hapose.registration.icp import PairResult, correction_size

#: How much better (in :func:`score`) another guess must register to replace the first: guesses
#: that converge to one place score within noise of each other, and the first then stays.
MARGIN = 0.01

#: The guesses a consecutive pair can start from, by name. ``poses``: the step of the initial
#: trajectory (the network's, in ``hapose predict``); ``constant-velocity``: the previous scan's
#: refined step; ``identity``: no motion.
GUESS_NAMES = ("poses", "constant-velocity", "identity")


@dataclass(frozen=True)
class StepChoice:
    """What became of one consecutive pair.

    Attributes:
        pair: the registration kept (its ``init_T_i_j`` is the guess it started from).
        guess: the name of that guess (:data:`GUESS_NAMES`).
        tried: the guesses registered, in order (the first is the pair's first guess).
    """

    pair: PairResult
    guess: str
    tried: tuple[str, ...]

    @property
    def step(self) -> np.ndarray:
        """``(4, 4)`` the step the drive goes on with: ICP's result, or its guess where no guess
        registered (a weak edge)."""
        return self.pair.T_i_j if self.pair.accepted else self.pair.init_T_i_j


@dataclass(frozen=True)
class GuessPolicy:
    """When to try the other guesses, and how to choose (``RefineConfig``'s guess settings).

    Attributes:
        alternates: the guesses tried after the first, in order.
        retry_fitness: a first guess registering below this fitness tries the others.
        basin: ``(m, rad)``: a first result further than this from the constant-velocity step
            tries the others.
        duplicate: ``(m, rad)``: a guess this close to one already tried is not registered again.
        max_distance: the pairs' ICP correspondence distance (m), which scales the RMSE in :func:`score`.
    """

    alternates: tuple[str, ...]
    retry_fitness: float
    basin: tuple[float, float]
    duplicate: tuple[float, float]
    max_distance: float


def score(p: PairResult, velocity: np.ndarray | None, policy: GuessPolicy) -> float:
    """How well a registration holds, higher is better: accepted results above all others, then
    fitness less half the RMSE's share of the correspondence distance, less up to 0.05 for
    disagreeing with the constant-velocity step ``velocity`` (a full basin away or more: 0.05).
    Fitness differences of a few per cent decide between guesses that converged to different
    places; the agreement term decides where the scene leaves ICP free (a corridor)."""
    s = p.fitness - 0.5 * min(p.rmse / policy.max_distance, 1.0)
    if velocity is not None:
        dt, dr = correction_size(velocity, p.T_i_j)
        s -= 0.05 * min(max(dt / policy.basin[0], dr / policy.basin[1]), 1.0)
    return s + (2.0 if p.accepted else 0.0)


def _close(a: np.ndarray, b: np.ndarray, tol: tuple[float, float]) -> bool:
    dt, dr = correction_size(a, b)
    return dt <= tol[0] and dr <= tol[1]


def needs_others(first: PairResult, velocity: np.ndarray | None, policy: GuessPolicy) -> bool:
    """Whether the first guess's registration calls for the other guesses (the module docstring):
    it registered poorly, or it or its guess is further than the basin from the constant-velocity
    step, or there is no such step to check it against (the drive's first pair)."""
    if not first.accepted or first.fitness < policy.retry_fitness or velocity is None:
        return True
    return not (_close(velocity, first.T_i_j, policy.basin) and _close(velocity, first.init_T_i_j, policy.basin))


def choose_step(
    first: PairResult,
    first_guess: str,
    velocity: np.ndarray | None,
    policy: GuessPolicy,
    register: Callable[[np.ndarray], PairResult],
    register_coarse: Callable[[np.ndarray], PairResult] | None = None,
) -> StepChoice:
    """The registration a consecutive pair keeps.

    Args:
        first: the pair registered from its first guess, named ``first_guess``.
        velocity: ``(4, 4)`` the constant-velocity step (the previous refined step); None for the
            drive's first pair.
        policy: when to try the others and how to choose.
        register: ``register(T_guess)`` -> the pair registered from another guess.
        register_coarse: ``register_coarse(T_guess)`` -> the pair registered coarse then fine
            from a guess, with a wider basin: tried from each guess, in order, where none of them
            registered at all; None: not tried.

    Returns:
        The :class:`StepChoice`: the first guess's where no other guess registers better, and
        where none registers at all (the drive goes on with the first guess as a weak edge: an
        unaccepted registration's fitness says nothing of its guess).
    """
    if not policy.alternates or not needs_others(first, velocity, policy):
        return StepChoice(first, first_guess, (first_guess,))
    guesses = {"constant-velocity": velocity, "identity": np.eye(4)}
    tried_T = [first.init_T_i_j]
    tried = [first_guess]
    best, best_name, best_score = first, first_guess, score(first, velocity, policy)
    for name in policy.alternates:
        T = guesses.get(name)
        if name == first_guess or T is None or any(_close(T, U, policy.duplicate) for U in tried_T):
            continue
        p = register(T)
        tried_T.append(T)
        tried.append(name)
        s = score(p, velocity, policy)
        if p.accepted and s > best_score + (MARGIN if best is first else 0.0):
            best, best_name, best_score = p, name, s
    if not best.accepted and register_coarse is not None:
        # no guess within ICP's basin: each again with a wider one, the best that registers kept
        names = list(tried)
        for name, T in zip(names, tried_T, strict=True):
            p = register_coarse(T)
            tried.append(f"{name} (coarse)")
            s = score(p, velocity, policy)
            if p.accepted and (not best.accepted or s > best_score):
                best, best_name, best_score = p, name, s
    return StepChoice(best, best_name, tuple(tried))
