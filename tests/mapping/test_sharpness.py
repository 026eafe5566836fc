"""The sharpness metric: zero on a plane, the noise's sigma on a noisy plane, larger for a doubled wall."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.mapping import local_plane_spread, plane_spread


def _plane(n=40, spacing=0.2):
    u, v = np.meshgrid(np.arange(n) * spacing, np.arange(n) * spacing)
    return np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], axis=1)


def test_a_plane_has_no_spread_in_any_orientation():
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    pts = _plane() @ q.T + [3.0, -2.0, 1.0]
    assert plane_spread(pts, max_queries=None) == pytest.approx(0.0, abs=1e-9)


def test_noise_across_the_plane_is_what_it_measures():
    rng = np.random.default_rng(1)
    pts = _plane(60)
    pts[:, 2] = rng.normal(scale=0.02, size=len(pts))
    # the fitted plane absorbs a little of the noise: the RMS spread is just under sigma
    assert 0.016 < plane_spread(pts, k=30) < 0.02


def test_a_doubled_wall_is_less_sharp_than_one_wall():
    one = _plane()
    two = np.concatenate([one, one + [0.1, 0.1, 0.3]])  # a copy 0.3 m off, as a bad pose puts it
    s1, s2 = plane_spread(one), plane_spread(two)
    assert s1 < 1e-9
    # a share p of the neighbours on one copy spreads them 0.3 * sqrt(p (1 - p)) about the fitted
    # plane, 0.15 m at most (an even split); the nearer copy holds a few more of the 20
    assert 0.12 < s2 <= 0.15


def test_sampled_queries_and_chunks():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(3000, 3))
    full = local_plane_spread(pts, k=10)
    assert full.shape == (3000,)
    np.testing.assert_allclose(local_plane_spread(pts, k=10, chunk=7), full, rtol=1e-12)
    sampled = plane_spread(pts, k=10, max_queries=500, seed=4)
    assert sampled == plane_spread(pts, k=10, max_queries=500, seed=4)
    assert sampled == pytest.approx(full.mean(), rel=0.1)


def test_bad_arguments():
    with pytest.raises(ValueError, match="at least 3 neighbours"):
        plane_spread(_plane(), k=2)
    with pytest.raises(ValueError, match="5 points: the spread needs at least k = 20"):
        plane_spread(np.zeros((5, 3)))
