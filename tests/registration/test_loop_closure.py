"""Loop closure on a synthetic round trip (out along a street, back in the other lane): the
candidates, their verification on local maps, false loops injected, and the whole refinement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from street import pose_errors, round_trip

from hapose.geometry import inverse, make_se3
from hapose.registration.icp import PairResult
from hapose.registration.loops import (
    LoopConfig,
    LoopResult,
    close_loops,
    consistent_loops,
    position_candidates,
    solve_with_loops,
)
from hapose.registration.pose_graph import PoseEdge
from hapose.registration.refine import RefineConfig, refine_trajectory

CONFIG = LoopConfig(min_separation=20, min_path_m=20, stride=3, map_half=4, map_step=1, min_correspondences=500,
                    neighbours=12)
INFO = np.diag([3e3, 3e3, 3e3, 30.0, 30.0, 30.0])  # a pair's information: (rotation, translation)


@pytest.fixture(scope="module")
def trip():
    truth, scans = round_trip(30, np.random.default_rng(4))
    truth = np.einsum("ab,kbc->kac", inverse(truth[0]), truth)
    # odometry that drifts: every step turns 1.2 mrad too far left, so the return lane is metres off
    steps = [inverse(truth[k]) @ truth[k + 1] for k in range(len(truth) - 1)]
    bias = make_se3(Rotation.from_euler("z", 0.0012).as_matrix(), [0.0, 0.0, 0.0])
    drifted = [np.eye(4)]
    for S in steps:
        drifted.append(drifted[-1] @ S @ bias)
    drifted = np.stack(drifted)
    edges = [PoseEdge(k, k + 1, inverse(drifted[k]) @ drifted[k + 1], INFO) for k in range(len(truth) - 1)]
    return truth, scans, drifted, edges


def test_candidates_are_the_scans_of_the_other_pass_nearby(trip):
    truth, _, drifted, _ = trip
    cands = position_candidates(truth, CONFIG)
    assert cands, "the return lane is 4 m from the first"
    for i, j in cands:
        assert i < 30 <= j and j - i >= CONFIG.min_separation
        assert np.linalg.norm(truth[i, :3, 3] - truth[j, :3, 3]) < 4.5
    # every third scan of the way back that has a scan of the way out within the radius, once
    assert [j for _, j in cands] == sorted({j for _, j in cands})
    assert all(j % 3 == 0 for _, j in cands)
    # already tried pairs (and their neighbours) are not candidates again
    assert position_candidates(truth, CONFIG, tried=cands) == []


def _drifted(truth: np.ndarray, yaw: dict[int, float]) -> tuple[np.ndarray, list[PoseEdge]]:
    """``truth`` re-chained with the steps ``k`` in ``yaw`` turned that many rad too far left."""
    steps = [inverse(truth[k]) @ truth[k + 1] for k in range(len(truth) - 1)]
    out = [np.eye(4)]
    for k, S in enumerate(steps):
        out.append(out[-1] @ S @ make_se3(Rotation.from_euler("z", yaw.get(k, 0.0)).as_matrix(), [0.0, 0.0, 0.0]))
    drifted = np.stack(out)
    return drifted, [PoseEdge(k, k + 1, inverse(drifted[k]) @ drifted[k + 1], INFO) for k in range(len(truth) - 1)]


def test_a_revisit_after_a_large_heading_error_is_closed(trip):
    # the U-turn's steps turn 0.1 rad too far in all: the way back is metres off, and its loops'
    # corrections grow along it with the lever arm (from 0.5 m to over 4 m), so no two are alike;
    # the cycle through two neighbouring loops (their short stretches of exact odometry) still
    # closes, so they are kept
    truth, scans, _, _ = trip
    drifted, edges = _drifted(truth, {k: 0.025 for k in range(29, 33)})
    before = pose_errors(drifted, truth)[0]
    assert before > 4.0, before
    res = close_loops(lambda k: scans[k], drifted, edges, CONFIG, point_sigma=0.1, graph_iterations=30)
    assert len(res.loops) >= 6 and "inconsistent" not in res.rejected, res.summary()
    assert pose_errors(res.poses, truth)[0] < 0.1 * before


def test_loops_remove_the_drift_of_a_round_trip(trip):
    truth, scans, drifted, edges = trip
    before = pose_errors(drifted, truth)[0]
    assert before > 1.5, before
    res = close_loops(lambda k: scans[k], drifted, edges, CONFIG, point_sigma=0.1, graph_iterations=30)
    after = pose_errors(res.poses, truth)[0]
    assert len(res.loops) >= 5, res.summary()
    assert after < 0.2 * before, (before, after)
    # every accepted loop is a true one: the two scans' local maps registered to where the truth has them
    for r in res.loops:
        dt, _ = _offset(inverse(truth[r.pair.i]) @ truth[r.pair.j], r.pair.T_i_j)
        assert dt < 0.1, (r.pair.i, r.pair.j, dt)
    s = res.summary()
    assert s["candidates"] >= len(res.loops) and s["rounds"] >= 1
    assert s["loops"][0].keys() == {"scans", "correction_m", "correction_rad", "overlap", "rmse_m"}


def _offset(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    from hapose.registration.icp import correction_size

    return correction_size(a, b)


def _false_loop(i: int, j: int, T: np.ndarray) -> LoopResult:
    pair = PairResult(i, j, T, T, np.diag([0.3, 0.3, 0.3, 1 / 3, 1 / 3, 1 / 3]), 0.9, 0.05, 5000, True, 0.0)
    return LoopResult(pair, (0.0, 0.0), 0.9)


def test_false_loops_injected_do_not_bend_the_drive(trip):
    truth, scans, drifted, edges = trip
    found = close_loops(lambda k: scans[k], drifted, edges, CONFIG, point_sigma=0.1, graph_iterations=30).loops
    clean, _, _, _ = solve_with_loops(drifted, edges, [], found, CONFIG, point_sigma=0.1, graph_iterations=30)
    err_clean = pose_errors(clean, truth)[0]
    # three false loops beside the true ones, each saying two scans of the trip are 3 m from where
    # the truth has them: a registration that locked onto the wrong pole
    shift = make_se3(np.eye(3), [3.0, 0.0, 0.0])
    false = [_false_loop(i, j, inverse(truth[i]) @ truth[j] @ shift) for i, j in [(5, 52), (12, 45), (20, 37)]]
    poses, kept, rejected, _ = solve_with_loops(drifted, edges, [], found + false, CONFIG, point_sigma=0.1,
                                                graph_iterations=30)
    assert not any(r in kept for r in false), rejected
    assert pose_errors(poses, truth)[0] < err_clean + 0.02, (pose_errors(poses, truth)[0], err_clean)
    # and alone, with no true loop to outvote them, each 3 m off in its own direction: they disagree
    # with each other, so none is kept and the drive is as its odometry had it. (False loops that
    # agree with each other, a whole street matched onto another, are for the verification to
    # stop: test_a_candidate_between_different_places_is_rejected.)
    false = [_false_loop(i, j, inverse(truth[i]) @ truth[j] @ make_se3(np.eye(3), 3.0 * u))
             for (i, j), u in zip([(5, 52), (12, 45), (20, 37)], np.eye(3), strict=True)]
    poses, kept, rejected, pending = solve_with_loops(drifted, edges, [], false, CONFIG, point_sigma=0.1,
                                                      graph_iterations=30)
    assert poses is None and kept == [] and rejected == {"inconsistent": 3} and pending == false


def test_a_candidate_between_different_places_is_rejected(trip):
    from hapose.registration.loops import local_map, verify_loop

    truth, scans, _, _ = trip
    # scan 25 (x = 37.5 m, the way out) and scan 60 (x = 4.5 m, the way back), 33 m apart, given a
    # guess that puts them at one place: the maps do not overlap there
    i, j = 25, 60
    guess = make_se3(Rotation.from_euler("z", np.pi).as_matrix(), [0.0, 4.0, 0.0])
    maps = [local_map(lambda k: scans[k], truth, c, CONFIG) for c in (i, j)]
    r = verify_loop(i, j, *maps, guess, 60.0, CONFIG)
    assert not r.accepted and r.reason in {"overlap", "correction"}, (r.reason, r.overlap, r.correction)
    # the same pair's true relative pose, spoiled by 1.5 m: ICP on the maps finds the truth again
    i, j = 20, 44
    true = inverse(truth[i]) @ truth[j]
    maps = [local_map(lambda k: scans[k], truth, c, CONFIG) for c in (i, j)]
    r = verify_loop(i, j, *maps, true @ make_se3(np.eye(3), [1.5, 0.0, 0.0]), 60.0, CONFIG)
    assert r.accepted, (r.reason, r.overlap)
    assert _offset(true, r.pair.T_i_j)[0] < 0.05


def test_an_isolated_loop_is_kept_only_if_its_correction_is_small(trip):
    truth, _, _, _ = trip
    near = _false_loop(5, 52, inverse(truth[5]) @ truth[52] @ make_se3(np.eye(3), [0.3, 0, 0]))
    far = _false_loop(5, 52, inverse(truth[5]) @ truth[52] @ make_se3(np.eye(3), [1.0, 0, 0]))
    assert consistent_loops([near], truth, CONFIG) == ([near], [])
    assert consistent_loops([far], truth, CONFIG) == ([], [far])
    # a loop already kept is not judged again; a new one beside it is judged by the cycle through both
    true = _false_loop(8, 49, inverse(truth[8]) @ truth[49])
    assert consistent_loops([far], truth, CONFIG, kept=[true]) == ([], [far])
    assert consistent_loops([near], truth, CONFIG, kept=[true]) == ([near], [])  # its cycle misses by 0.3 m



def test_the_refinement_closes_the_loop_and_marks_its_scans(trip):
    truth, scans, drifted, _ = trip
    cfg = RefineConfig(threads=2, offsets=(1, 2), loops=CONFIG)
    res = refine_trajectory(lambda k: scans[k], len(scans), drifted, cfg)
    off = refine_trajectory(lambda k: scans[k], len(scans), drifted, cfg.model_copy(
        update={"loops": CONFIG.model_copy(update={"enabled": False})}))
    s = res.summary()["loop_closure"]
    assert len(s["loops"]) >= 3 and off.summary()["loop_closure"] is None
    assert s["candidates"] == len(s["loops"]) + s["rejected_count"]
    q = res.quality()
    looped = set(np.flatnonzero(q["loop"]))
    for i, j in (lp["scans"] for lp in s["loops"]):
        assert {i, j} <= looped
    assert off.quality()["loop"].sum() == 0
