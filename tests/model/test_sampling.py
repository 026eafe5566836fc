"""The network's input sampling: random, farthest-point and voxel sampling, a lead, the sampler
of a model config."""

import numpy as np
import pytest

from hapose.model import ModelConfig, ScanSampler
from hapose.model.sampling import farthest_point_indices, sample_points, sample_scans, voxel_sample


def test_sample_points_with_and_without_replacement():
    rng = np.random.default_rng(0)
    pts = np.arange(20, dtype=np.float32).reshape(10, 2)
    few = sample_points(pts, 4, rng)
    assert len(np.unique(few[:, 0])) == 4
    many = sample_points(pts, 25, rng)
    assert many.shape == (25, 2) and set(many[:, 0]) <= set(pts[:, 0])
    assert sample_points(pts[:0], 3, rng).shape == (3, 2)


def test_sample_points_within_a_range():
    rng = np.random.default_rng(0)
    # points 1, 2, ..., 10 m out along x, then the normal columns
    pts = np.zeros((10, 6), np.float32)
    pts[:, 0] = np.arange(1, 11)
    near = sample_points(pts, 4, rng, max_range=6.0)  # 5 points lie nearer than 6 m
    assert len(np.unique(near[:, 0])) == 4 and near[:, 0].max() < 6.0
    # fewer than M within range: the M nearest
    assert sample_points(pts, 4, rng, max_range=2.5)[:, 0].tolist() == [1.0, 2.0, 3.0, 4.0]
    # a scan of M points or fewer is returned whole whatever the range
    assert sorted(sample_points(pts[:3], 3, rng, max_range=1.5)[:, 0]) == [1.0, 2.0, 3.0]


def test_farthest_point_indices_on_a_line():
    # x = 0, 1, ..., 10: from 0 the farthest is 10, then the middle 5, then 2 or 3 (ties: the first)
    line = np.zeros((2, 11, 3), np.float32)
    line[:, :, 0] = np.arange(11)
    idx = farthest_point_indices(line, 4, np.array([0, 10]))
    assert idx.tolist() == [[0, 10, 5, 2], [10, 0, 5, 2]]


def test_farthest_sampling_keeps_isolated_objects_that_random_draws_miss():
    rng = np.random.default_rng(0)
    # a 20 m facade of 2,000 points and 4 poles of 3 points each, 8 to 20 m away from it
    facade = np.c_[rng.uniform(0, 20, 2000), np.zeros(2000), rng.uniform(0, 5, 2000)]
    poles = np.repeat(np.array([[0.0, 8, 0], [7, 12, 0], [14, 16, 0], [20, 20, 0]]), 3, axis=0)
    poles[:, 2] = np.tile([0.5, 1.5, 2.5], 4)
    scan = np.c_[np.r_[facade, poles], np.zeros((2012, 3))].astype(np.float32)
    is_pole = lambda pts: pts[:, 1] > 1  # noqa: E731
    far = sample_points(scan, 32, rng, method="farthest", pool=100)
    assert far.shape == (32, 6) and len(np.unique(far, axis=0)) == 32
    assert {tuple(p) for p in far[is_pole(far), :2]} == {(0.0, 8.0), (7.0, 12.0), (14.0, 16.0), (20.0, 20.0)}
    # random draws of 32 of 2,012 rows take a pole point 0.2 times in a scan on average
    assert np.mean([is_pole(sample_points(scan, 32, rng)).sum() for _ in range(200)]) < 0.5


def test_voxel_sampling_takes_cell_means():
    # cell (0, 0, 0) of a 3 m grid: three points; cell (3, 0, 0): one point
    pts = np.array([[0.5, 0.5, 0.5, 0, 0, 1], [1.5, 1.5, 0.5, 0, 1, 0], [2.5, 0.5, 2.0, 0, 0, 1],
                    [10.0, 1.0, 1.0, 1, 0, 0]], np.float32)
    out = voxel_sample(pts, 4, 3.0)
    np.testing.assert_allclose(out[0], [1.5, 2.5 / 3, 1.0, 0, 1 / np.sqrt(5), 2 / np.sqrt(5)], atol=1e-6)
    np.testing.assert_allclose(out[1], pts[3], atol=1e-6)
    np.testing.assert_array_equal(out[2:], out[:2])  # fewer cells than M: they repeat


def test_voxel_sampling_keeps_the_same_cells_as_the_scan_changes():
    rng = np.random.default_rng(4)
    pts = np.c_[rng.uniform(-60, 60, (400, 2)), rng.uniform(0, 3, 400), np.tile([0, 0, 1.0], (400, 1))].astype(
        np.float32
    )
    kept = voxel_sample(pts, 64, 3.0)
    np.testing.assert_array_equal(voxel_sample(pts, 64, 3.0), kept)  # no randomness
    cells = lambda q: {tuple(c) for c in np.floor(q[:, :3] / 3.0).astype(int)}  # noqa: E731
    assert len(cells(kept)) == 64
    # rows of cells that were not kept can come and go: the kept cells stay the same
    gone = ~np.isin(
        np.floor(pts[:, :3] / 3.0).astype(int).view([("", int)] * 3).ravel(),
        np.array(sorted(cells(kept))).view([("", int)] * 3).ravel(),
    )
    assert gone.sum() > 100
    np.testing.assert_array_equal(voxel_sample(pts[~gone | (np.arange(400) % 2 == 0)], 64, 3.0), kept)
    assert cells(sample_points(pts, 64, rng, method="voxel", voxel=3.0)) == cells(kept)


def test_farthest_sampling_of_small_scans_and_unknown_methods():
    rng = np.random.default_rng(1)
    pts = np.c_[np.arange(40.0), np.zeros((40, 5))].astype(np.float32)
    # fewer rows than the pool (40 < 4 * 16): pooled with repeats, still 16 distinct rows
    out = sample_scans([pts, pts[:10], pts[:0]], 16, rng, method="farthest")
    assert len(np.unique(out[0][:, 0])) == 16 and {0.0, 39.0} <= set(out[0][:, 0])
    assert out[1].shape == (16, 6) and set(out[1][:, 0]) <= set(range(10))  # M or fewer: drawn with replacement
    assert not out[2].any()
    with pytest.raises(ValueError, match="unknown sampling method 'grid'; expected random, farthest or voxel"):
        sample_points(pts, 4, rng, method="grid")


def test_a_lead_keeps_the_first_rows_a_sample_of_their_own():
    rng = np.random.default_rng(5)
    pts = np.c_[np.arange(1000.0), rng.uniform(-60, 60, (1000, 2)), np.tile([0, 0, 1.0], (1000, 1))].astype(np.float32)
    # random: 400 distinct rows; the first 100 drawn first, in row order, spread over the whole scan
    out = sample_points(pts, 400, rng, lead=100)
    assert len(np.unique(out[:, 0])) == 400
    assert (np.diff(out[:100, 0]) > 0).all() and (np.diff(out[100:, 0]) > 0).all()
    assert out[:100, 0].max() > 800 and out[:100, 0].min() < 200
    # voxel: the first 16 are exactly the 16-cell sample, the rest the next cells by priority
    xyz = np.c_[pts[:, 1:3], np.zeros(1000), pts[:, 3:]].astype(np.float32)
    dense = voxel_sample(xyz, 64, 10.0, lead=16)
    np.testing.assert_array_equal(dense[:16], voxel_sample(xyz, 16, 10.0))
    cells = lambda q: {tuple(c) for c in np.floor(q[:, :3] / 10.0).astype(int)}  # noqa: E731
    assert cells(dense) == cells(voxel_sample(xyz, 64, 10.0)) and len(cells(dense)) == 64
    # farthest: the first 8 taken are spread like a farthest-point sample of 8 (from a pool of 4 x 32)
    line = np.c_[np.arange(1000.0), np.zeros((1000, 5))].astype(np.float32)
    far = sample_points(line, 32, rng, method="farthest", lead=8)
    assert np.diff(np.sort(far[:8, 0])).min() > 60 and len(np.unique(far[:, 0])) == 32


def test_the_sampler_of_a_model_with_a_denser_reference_splits_one_sampling():
    rng = np.random.default_rng(2)
    scans = [
        np.c_[rng.uniform(-30, 30, (500, 3)), np.tile([0, 0, 1.0], (500, 1)), rng.uniform(0, 1, 500)].astype(np.float32)
        for _ in range(3)
    ]
    cfg = ModelConfig.model_validate(
        {"sampling": {"num_points": 32}, "encoder": {"k": 8}, "extensions": {"cross_scan": {"reference_points": 128}}}
    )
    sampler = ScanSampler(cfg)
    out = sampler.sample(scans, np.random.default_rng(7))
    assert out.points.shape == (3, 32, 6) and out.reference.shape == (3, 128, 6)
    rows = sample_scans([s[:, :6] for s in scans], 128, np.random.default_rng(7), lead=32)
    np.testing.assert_array_equal(out.reference, np.stack(rows))  # one sampling, the lead's rows first
    np.testing.assert_array_equal(out.points, out.reference[:, :32])
    # without a denser reference (or without cross-scan edges) no reference rows are sampled
    for ext in ({"cross_scan": {}}, {}):
        plain = ScanSampler(
            ModelConfig.model_validate({"sampling": {"num_points": 32}, "encoder": {"k": 8}, "extensions": ext})
        )
        got = plain.sample(scans, np.random.default_rng(7))
        assert got.reference is None and got.points.shape == (3, 32, 6)
        np.testing.assert_array_equal(
            got.points, np.stack(sample_scans([s[:, :6] for s in scans], 32, np.random.default_rng(7)))
        )
    # reflectance is read when the encoder takes it
    refl = ScanSampler(
        ModelConfig.model_validate({"sampling": {"num_points": 32}, "encoder": {"k": 8, "use_reflectance": True}})
    )
    assert refl.sample(scans, rng).points.shape == (3, 32, 7)


def test_mirrored_scans_are_the_mirrored_drives_scans():
    """A scan mirrored left to right (y and ny negated) is what the mirrored drive's scan sees from
    the mirrored pose M T M: the identity behind averaging a mirrored pass with a plain one."""
    from scipy.spatial.transform import Rotation

    from hapose.geometry import inverse, make_se3
    from hapose.model import SampledScans
    from hapose.model.sampling import MIRROR

    rng = np.random.default_rng(0)
    world = rng.normal(0, 10, (50, 3))
    normals = rng.normal(0, 1, (50, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    T = make_se3(Rotation.from_euler("zyx", [0.3, 0.02, -0.01]).as_matrix(), [4.0, 1.5, 0.1])

    def seen(T_world_scan, pts, nrm):
        T_scan_world = inverse(T_world_scan)
        return np.hstack([pts @ T_scan_world[:3, :3].T + T_scan_world[:3, 3], nrm @ T_scan_world[:3, :3].T])

    scan = np.hstack([seen(T, world, normals), rng.uniform(0, 1, (50, 1))])  # x y z nx ny nz reflectance
    got = SampledScans(scan.astype(np.float32)[None]).mirrored().points[0]
    M = MIRROR[:3, :3]
    expected = seen(MIRROR @ T @ MIRROR, world @ M, normals @ M)
    np.testing.assert_allclose(got[:, :6], expected, atol=1e-4)
    np.testing.assert_array_equal(got[:, 6], scan[:, 6].astype(np.float32))
    np.testing.assert_array_equal(SampledScans(got[None]).mirrored().points[0], scan.astype(np.float32))
