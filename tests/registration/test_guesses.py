"""Robust initialization: where the first guess is spoiled, the other guesses carry the drive; where
no guess registers, the drive stays connected and its scans are marked; the choice's rules alone."""

from __future__ import annotations

import numpy as np
import pytest
from street import drive, pose_errors

from hapose.geometry import inverse, make_se3
from hapose.registration.guesses import GuessPolicy, choose_step, needs_others
from hapose.registration.icp import PairResult
from hapose.registration.refine import RefineConfig, refine_trajectory


@pytest.fixture(scope="module")
def street_drive():
    poses, scans = drive(40, np.random.default_rng(11), yaw=0.004)
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    return truth, scans


def _spoiled(truth: np.ndarray, bad: set[int], offset=(3.0, 0.0, 0.0)) -> np.ndarray:
    """``truth`` re-chained with the steps into the scans ``bad`` moved ``offset`` m (a network
    that is 3 m off a step)."""
    out = [np.eye(4)]
    for k in range(1, len(truth)):
        step = inverse(truth[k - 1]) @ truth[k]
        if k in bad:
            step = step @ make_se3(np.eye(3), offset)
        out.append(out[-1] @ step)
    return np.stack(out)


def test_a_spoiled_first_guess_is_carried_by_the_others(street_drive):
    truth, scans = street_drive
    cfg = RefineConfig(threads=2)
    clean = refine_trajectory(lambda k: scans[k], len(scans), truth, cfg, poses_name="network")
    # a third of the steps 3 m off: ICP from there is refused (correction over 2 m) or lands elsewhere
    bad = set(range(2, 40, 3))
    start = _spoiled(truth, bad)
    assert pose_errors(start, truth)[0] > 30
    res = refine_trajectory(lambda k: scans[k], len(scans), start, cfg, poses_name="network")
    t_clean, r_clean = pose_errors(clean.poses_velo, truth)
    t_err, r_err = pose_errors(res.poses_velo, truth)
    assert t_clean < 0.1 and r_clean < 0.002, (t_clean, r_clean)
    assert t_err < t_clean + 0.01 and r_err < r_clean + 0.001, (t_err, r_err, t_clean, r_clean)
    won = res.summary()["guesses_won"]
    assert {"constant-velocity", "network"} <= set(won) <= {"constant-velocity", "identity", "network"}
    # every spoiled step was won by another guess, every clean one kept the network's
    by_scan = {c.pair.j: c.guess for c in res.steps}
    assert all(by_scan[k] != "network" for k in bad)
    assert won["network"] == 39 - len(bad)
    # the clean run tried nothing else where the network's step agreed with constant velocity: the
    # identity for the drive's first pair only (no constant velocity to check it against), which
    # converged to the same place and left the network's step in place
    assert clean.summary()["guesses_tried"] == {"network": 39, "identity": 1}
    assert clean.summary()["guesses_won"] == {"network": 39}
    assert clean.summary()["weak_scans"] == [] and res.summary()["weak_scans"] == []


def test_the_first_guess_alone_when_the_others_are_off(street_drive):
    truth, scans = street_drive
    start = _spoiled(truth, {5})
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(threads=2, guesses=()))
    # without the other guesses, the spoiled step stays wrong: the old behaviour
    assert pose_errors(res.poses_velo, truth)[0] > 1.0
    assert res.summary()["guesses_won"] == {"poses": 39}


def test_a_run_where_no_guess_registers_stays_connected():
    # a straight run of scans with 30 points each: every pair is below min_correspondences
    poses, scans = drive(12, np.random.default_rng(5), yaw=0.0)
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    sparse = [s[:30] for s in scans]
    res = refine_trajectory(lambda k: sparse[k], len(sparse), truth, RefineConfig(threads=1, offsets=(1, 2)))
    s = res.summary()
    assert s["pairs_accepted"] == 0
    # the guesses' chain: the drive goes on with the first guess (here the truth) at every step
    assert np.isfinite(res.poses_velo).all()
    t_err, r_err = pose_errors(res.poses_velo, truth)
    assert t_err < 1e-6 and r_err < 1e-6
    assert s["weak_scans"] == list(range(1, 12))
    assert s["guesses_won"] == {"poses": 11}
    # the identity was tried where the first failed; constant velocity never: on a steady drive it is
    # the first guess again (the previous step kept its guess), a near-duplicate; then both again
    # with a coarse stage first, which does not register 30 points either
    assert s["guesses_tried"] == {"poses": 11, "identity": 11, "poses (coarse)": 11, "identity (coarse)": 11}
    q = res.quality()
    assert q["registered"].tolist() == [1] + [0] * 11 and q["weak"].tolist() == [0] + [1] * 11


def _pair(T: np.ndarray, init: np.ndarray, fitness: float, accepted: bool = True) -> PairResult:
    return PairResult(0, 1, T, init, np.eye(6), fitness, 0.1, 500, accepted, 0.0)


POLICY = GuessPolicy(alternates=("constant-velocity", "identity"), retry_fitness=0.5, basin=(0.5, 0.05),
                     duplicate=(0.1, 0.01), max_distance=1.0)


def test_the_rules_of_the_choice():
    v = make_se3(np.eye(3), [1.0, 0, 0])
    good = _pair(make_se3(np.eye(3), [1.1, 0, 0]), v, 0.9)
    # agrees with constant velocity and registers well: nothing else is tried
    assert not needs_others(good, v, POLICY)
    calls = []
    c = choose_step(good, "network", v, POLICY, lambda T: calls.append(T) or good)
    assert c.guess == "network" and c.tried == ("network",) and calls == []
    # a guess 2 m off whose ICP came back next to constant velocity is still checked against the
    # others (ICP from metres off can land on a wrong place that registers well)
    assert needs_others(_pair(good.T_i_j, make_se3(np.eye(3), [3.0, 0, 0]), 0.9), v, POLICY)
    # another guess that registers as well (within MARGIN) leaves the first in place
    c = choose_step(good, "network", None, POLICY, lambda T: _pair(good.T_i_j, T, 0.905))
    assert c.guess == "network" and c.tried == ("network", "identity")
    # a result 2 m from constant velocity tries both others; the one that registers better wins
    off = _pair(make_se3(np.eye(3), [3.0, 0, 0]), make_se3(np.eye(3), [3.2, 0, 0]), 0.7)
    better = {1.0: 0.9, 0.0: 0.6}
    c = choose_step(off, "network", v, POLICY, lambda T: _pair(T, T, better[T[0, 3]]))
    assert c.guess == "constant-velocity" and c.tried == ("network", "constant-velocity", "identity")
    # a guess next to one already tried is not registered again (the network's guess was constant velocity)
    low = _pair(v, v, 0.3)
    calls.clear()
    c = choose_step(low, "network", v, POLICY, lambda T: calls.append(T) or _pair(T, T, 0.2, accepted=False))
    assert c.tried == ("network", "identity") and len(calls) == 1 and c.guess == "network"
    # the drive's first pair has no constant velocity: the identity only
    c = choose_step(low, "network", None, POLICY, lambda T: _pair(T, T, 0.8))
    assert c.tried == ("network", "identity") and c.guess == "identity"


def test_a_first_step_out_of_every_basin_is_found_by_the_coarse_stage():
    # 4 m a step (a low scan rate at speed): the identity is 4 m off, the network's first step 3 m
    # the other way, and the drive's first pair has no constant velocity
    poses, scans = drive(8, np.random.default_rng(9), step=4.0, yaw=0.0)
    truth = np.einsum("ab,kbc->kac", inverse(poses[0]), poses)
    start = _spoiled(truth, {1}, offset=(0.0, 3.0, 0.0))
    without = refine_trajectory(lambda k: scans[k], len(scans), start,
                                RefineConfig(threads=1, offsets=(1,), coarse_distance=0.0))
    assert not without.steps[0].pair.accepted  # neither guess registered: the network's step stays
    res = refine_trajectory(lambda k: scans[k], len(scans), start, RefineConfig(threads=1, offsets=(1,)))
    first = res.steps[0]
    assert first.pair.accepted and first.tried[-2:] == ("poses (coarse)", "identity (coarse)"), first.tried
    assert pose_errors(res.poses_velo[:2], truth[:2])[0] < 0.05 < pose_errors(without.poses_velo[:2], truth[:2])[0]
