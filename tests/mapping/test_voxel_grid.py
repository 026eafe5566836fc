"""The running voxel grid: exact means and counts, merging in pieces, bounded memory."""

from __future__ import annotations

import numpy as np
import pytest

from hapose.mapping import VoxelGrid, max_coordinate


def test_means_and_counts_of_hand_made_points():
    # dyadic coordinates, so sums and means are exact in float64
    pts = np.array([
        [0.25, 0.25, 0.25],   # voxel (0, 0, 0)
        [0.75, 0.5, 0.0],     # voxel (0, 0, 0)
        [0.5, 0.75, 0.5],     # voxel (0, 0, 0)
        [-0.5, 0.25, 0.25],   # voxel (-1, 0, 0)
        [1.0, 0.0, 0.0],      # voxel (1, 0, 0): the lower face belongs to the voxel
        [0.0, -0.25, 3.5],    # voxel (0, -1, 3)
    ])
    refl = np.array([0.0, 0.5, 1.0, 0.25, 0.75, 0.125])
    g = VoxelGrid(1.0, with_values=True)
    g.add(pts, refl)
    ijk, counts = g.voxels()
    means, values = g.means()
    # sorted by (i, j, k)
    np.testing.assert_array_equal(ijk, [[-1, 0, 0], [0, -1, 3], [0, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(counts, [1, 1, 3, 1])
    np.testing.assert_array_equal(means, [[-0.5, 0.25, 0.25], [0.0, -0.25, 3.5], [0.5, 0.5, 0.25], [1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(values, [0.25, 0.125, 0.5, 0.75])
    assert len(g) == 4 and g.num_points == 6


def test_voxel_size_scales_the_keys():
    g = VoxelGrid(0.25)
    g.add(np.array([[0.1, 0.3, -0.1], [0.2, 0.4, -0.2], [0.6, 0.3, -0.1]]))
    ijk, counts = g.voxels()
    np.testing.assert_array_equal(ijk, [[0, 1, -1], [2, 1, -1]])
    np.testing.assert_array_equal(counts, [2, 1])
    means, values = g.means()
    np.testing.assert_allclose(means, [[0.15, 0.35, -0.15], [0.6, 0.3, -0.1]], rtol=0, atol=1e-15)
    assert values is None


def test_non_finite_rows_are_dropped():
    g = VoxelGrid(1.0, with_values=True)
    g.add(np.array([[0.5, 0.5, 0.5], [np.nan, 0, 0], [2.5, 0.5, 0.5], [0.5, np.inf, 0]]),
          np.array([1.0, 1.0, np.nan, 1.0]))
    assert len(g) == 1 and g.num_points == 1
    np.testing.assert_array_equal(g.means()[0], [[0.5, 0.5, 0.5]])


@pytest.mark.parametrize("flush_rows", [1, 50, 10**9])
def test_merging_in_several_calls_equals_one_call(flush_rows):
    rng = np.random.default_rng(3)
    pts = rng.uniform(-5, 5, size=(3000, 3))
    refl = rng.uniform(0, 1, size=3000)
    one = VoxelGrid(0.7, with_values=True)
    one.add(pts, refl)
    many = VoxelGrid(0.7, with_values=True, flush_rows=flush_rows)
    for part in np.array_split(np.arange(3000), [5, 6, 400, 1500, 1501, 2999]):  # an empty part among them
        many.add(pts[part], refl[part])
    ijk1, c1 = one.voxels()
    ijk2, c2 = many.voxels()
    np.testing.assert_array_equal(ijk1, ijk2)
    np.testing.assert_array_equal(c1, c2)
    assert c1.sum() == 3000 and len(one) > 500  # many voxels, several points in most
    (m1, v1), (m2, v2) = one.means(), many.means()
    np.testing.assert_allclose(m2, m1, rtol=0, atol=1e-12)  # the sums' order differs, nothing else
    np.testing.assert_allclose(v2, v1, rtol=0, atol=1e-12)
    # ... and the means are the points' own means per voxel
    keys = np.floor(pts / 0.7).astype(np.int64)
    first = np.all(keys == ijk1[0], axis=1)
    np.testing.assert_allclose(m1[0], pts[first].mean(axis=0), rtol=0, atol=1e-12)


def test_memory_is_bounded_when_the_same_voxels_repeat():
    rng = np.random.default_rng(0)
    centres = (rng.integers(-20, 20, size=(5000, 3)) + 0.5) * 0.5
    voxels = len(np.unique(np.floor(centres / 0.5), axis=0))
    g = VoxelGrid(0.5, flush_rows=6000)
    sizes, nbytes = [], []
    for _ in range(40):
        # the same voxels each time (each point jittered inside its own voxel), in another order
        g.add(rng.permutation(centres + rng.uniform(-0.2, 0.2, size=centres.shape)))
        sizes.append(len(g))  # merges the pending rows
        nbytes.append(g.nbytes)
    assert g.num_points == 40 * 5000
    assert sizes == [voxels] * 40
    assert nbytes == [voxels * (8 + 24 + 8)] * 40  # keys, sums, counts: nothing grows with the scans
    np.testing.assert_array_equal(g.voxels()[1].sum(), 40 * 5000)

    # merged only every flush_rows pending rows: memory stays below the grid plus flush_rows rows
    # plus one call's reduction
    g = VoxelGrid(0.5, flush_rows=6000)
    held = []
    for _ in range(40):
        g.add(centres)
        held.append(g.nbytes)
    assert g.merged_voxels == voxels
    assert max(held) <= (voxels + 6000 + voxels) * (8 + 24 + 8)


def test_points_beyond_the_grid_reach_are_refused():
    g = VoxelGrid(0.01)
    assert max_coordinate(0.01) == pytest.approx(10485.74)
    g.add(np.array([[max_coordinate(0.01), -max_coordinate(0.01), 0.0]]))  # the edge itself fits
    with pytest.raises(ValueError, match="beyond 10486 m of the origin, the reach of a 0.01 m voxel grid"):
        g.add(np.array([[0.0, 0.0, 10500.0]]))


def test_bad_arguments():
    with pytest.raises(ValueError, match="voxel_size 0"):
        VoxelGrid(0)
    g = VoxelGrid(1.0)
    with pytest.raises(ValueError, match=r"points must be \(N, 3\)"):
        g.add(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="with_values"):
        g.add(np.zeros((4, 3)), np.zeros(4))
    with pytest.raises(ValueError, match=r"values must be \(4,\)"):
        VoxelGrid(1.0, with_values=True).add(np.zeros((4, 3)), np.zeros(3))


def test_the_mapping_layer_is_numpy_and_scipy_only():
    import ast
    from pathlib import Path

    import hapose.mapping

    found = set()
    for path in Path(hapose.mapping.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                found.add(node.module)
    top = {n.split(".")[0] for n in found if not n.startswith("hapose.")}
    assert top <= {"__future__", "numpy", "scipy"}, top
    assert {n for n in found if n.startswith("hapose.")} <= {"hapose.mapping.sharpness", "hapose.mapping.voxel_grid",
                                                            "hapose.geometry"}
