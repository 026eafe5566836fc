"""normals.method: the Z-order method against Open3D's order (today's), its config field and how
stores and models tell the two apart."""

from __future__ import annotations

from typing import get_args

import numpy as np
import pytest

from hapose.config import config_fingerprint
from hapose.datasets import open_kitti
from hapose.errors import ConfigError, StoreMismatchError
from hapose.preprocess import PreprocessConfig, load_preprocess_config, preprocess_scan
from hapose.preprocess.config import NormalsConfig, model_input_differences, preset_for
from hapose.preprocess.steps import NORMALS_METHODS, estimate_normals, zorder_permutation


def with_method(config: PreprocessConfig, method: str) -> PreprocessConfig:
    return config.model_copy(update={"normals": config.normals.model_copy(update={"method": method})})


def angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between matching normals, orientation included (a flipped normal is 180)."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


@pytest.fixture(scope="module")
def paper_scan(kitti_sample):
    """A real scan at the paper preset, with today's method and with the Z-order one."""
    paper = load_preprocess_config("paper")
    raw = open_kitti(kitti_sample, "07")[0].load_scan(0)
    return raw, paper, preprocess_scan(raw, 0, with_method(paper, "open3d")), preprocess_scan(raw, 0, paper)


@pytest.mark.kitti
def test_zorder_normals_match_open3d_on_a_real_scan(paper_scan):
    _, _, old, new = paper_scan
    assert new.num_points == old.num_points > 55_000
    n = old.num_points
    # the same points in the same order (the voxel and ground steps do not depend on the method)
    np.testing.assert_array_equal(new.points[:, [0, 1, 2, 6]], old.points[:, [0, 1, 2, 6]])
    np.testing.assert_array_equal(new.points[n:], 0)
    ang = angles_deg(old.points[:n, 3:6], new.points[:n, 3:6])
    assert np.mean(ang <= 2.0) >= 0.99  # the requirement
    # what is measured: the same neighbourhoods, so bit-identical normals (ties could differ)
    assert np.mean((old.points[:n, 3:6] == new.points[:n, 3:6]).all(axis=1)) >= 0.99


@pytest.mark.kitti
def test_zorder_normals_are_deterministic_on_a_real_scan(paper_scan):
    raw, paper, _, new = paper_scan
    again = preprocess_scan(raw, 0, paper)
    assert again.points.tobytes() == new.points.tobytes() and again.num_points == new.num_points


def _walls_and_strays(rng) -> np.ndarray:
    """A road 1.73 m under the sensor, a wall at y = 8 m, and four isolated points (no neighbour
    within the radius) above and below the sensor."""
    road = np.column_stack([rng.uniform(-20, 20, 3000), rng.uniform(-6, 6, 3000), np.full(3000, -1.73)])
    wall = np.column_stack([rng.uniform(-20, 20, 1500), np.full(1500, 8.0), rng.uniform(-1.5, 4, 1500)])
    strays = np.array([[40.0, 40.0, 5.0], [-40.0, 40.0, 7.0], [40.0, -40.0, -6.0], [-40.0, -40.0, -9.0]])
    xyz = np.vstack([road, wall, strays])
    return np.hstack([xyz, rng.uniform(0, 1, (len(xyz), 1))]).astype(np.float32)


def test_zorder_normals_face_the_sensor_as_open3d_does():
    pts = _walls_and_strays(np.random.default_rng(0))
    new = estimate_normals(pts, radius=1.0, max_nn=20, method="open3d-zorder")
    old = estimate_normals(pts, radius=1.0, max_nn=20)
    np.testing.assert_array_equal(new, old)
    np.testing.assert_array_equal(new[:, [0, 1, 2, 6]], pts)  # rows in the order they came
    n = new[:, 3:6].astype(np.float64)
    # Every normal points towards the sensor at the origin: n . (0 - p) >= 0.
    assert np.all(np.sum(n * -pts[:, :3], axis=1) >= 0)
    inner = np.abs(pts[:3000, 0]) < 18  # away from the road's ends
    assert np.median(n[:3000][inner, 2]) > 0.99  # the road faces up
    assert np.median(n[3000:4500, 1]) < -0.99  # the wall at y = 8 faces -y
    # Fewer than 3 neighbours: Open3D's fallback (0, 0, 1), turned towards the sensor.
    np.testing.assert_array_equal(n[4500:], [[0, 0, -1], [0, 0, -1], [0, 0, 1], [0, 0, 1]])


def test_zorder_normals_are_deterministic_and_ignore_the_input_order():
    import open3d as o3d

    pts = _walls_and_strays(np.random.default_rng(1))
    a = estimate_normals(pts, radius=1.0, max_nn=20, method="open3d-zorder")
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(2)
    try:
        b = estimate_normals(pts, radius=1.0, max_nn=20, method="open3d-zorder")
    finally:
        o3d.utility.set_max_threads(threads)
    assert a.tobytes() == b.tobytes()
    shuffle = np.random.default_rng(2).permutation(len(pts))
    np.testing.assert_array_equal(estimate_normals(pts[shuffle], 1.0, 20, method="open3d-zorder"), a[shuffle])
    with pytest.raises(ValueError, match="unknown normals method 'scipy'"):
        estimate_normals(pts, 1.0, 20, method="scipy")
    assert estimate_normals(np.zeros((0, 4), np.float32), 1.0, 20, method="open3d-zorder").shape == (0, 7)


def test_zorder_permutation_walks_cells_in_morton_order():
    # One point per cell of a 2 x 2 x 2 block, listed backwards; Morton order is x, then y, then z.
    cells = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)])[::-1]
    xyz = cells * 0.5 + 0.25 + 100.0  # cells of 0.5 m anywhere in space
    np.testing.assert_array_equal(zorder_permutation(xyz, 0.5), np.arange(8)[::-1])
    # A cell's points keep their order (a stable sort); past 2**21 cells (2 km at 1 mm) an axis
    # is clipped, so the two far points share the last cell and keep their order too.
    xyz = np.array([[0.3, 0.1, 0.1], [0.1, 0.1, 0.1], [9e3, 0, 0], [0.2, 0.2, 0.2], [1.2, 0.1, 0.1], [8e3, 0, 0]])
    np.testing.assert_array_equal(zorder_permutation(xyz, 1.0), [0, 1, 3, 4, 5, 2])
    np.testing.assert_array_equal(zorder_permutation(xyz, 0.001), [1, 0, 3, 4, 2, 5])


def test_normals_method_field(tmp_path):
    assert get_args(NormalsConfig.model_fields["method"].annotation) == NORMALS_METHODS
    bad = tmp_path / "bad.yaml"
    bad.write_text("preprocess:\n  normals:\n    method: scipy\n")
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config(str(bad))
    assert str(exc.value) == f"{bad}: normals.method: Input should be 'open3d' or 'open3d-zorder'"
    # At its default the field is left out, so the stores of before keep their config and
    # fingerprint: the fast preset's (the bundled model's) is the one it had before the field.
    # (ground.keep_points, which the preset sets since, is left out here the same way at its default 0)
    fast = load_preprocess_config("fast")
    fast = fast.model_copy(update={"ground": fast.ground.model_copy(update={"keep_points": 0})})
    assert fast.normals.method == "open3d" and "method" not in fast.model_dump(mode="json")["normals"]
    assert "keep_points" not in fast.model_dump(mode="json")["ground"]
    assert config_fingerprint(fast) == "sha256:ece4890319f5328d93a6b0e2d2d35c45402a6aafc0b18aa60778c606c657544d"
    # A config recorded before the field means today's method; the paper preset records its own.
    recorded = {"radius": 0.5, "max_nn": 30}
    assert NormalsConfig.model_validate(recorded).method == "open3d"
    paper = load_preprocess_config("paper")
    assert paper.model_dump(mode="json")["normals"] == {**recorded, "method": "open3d-zorder"}
    assert PreprocessConfig.model_validate(paper.model_dump(mode="json")) == paper
    assert config_fingerprint(paper) != config_fingerprint(with_method(paper, "open3d"))


def test_a_model_reads_a_store_of_either_method():
    # the same normals, found faster: a model trained on one method's stores reads the other's
    paper = load_preprocess_config("paper").model_dump(mode="json")
    before = with_method(load_preprocess_config("paper"), "open3d").model_dump(mode="json")
    assert model_input_differences(before, paper) == {}
    assert preset_for(paper) == "paper" and preset_for(before) == "paper"


def test_a_store_of_one_method_is_not_resumed_with_the_other(tmp_path):
    from hapose.store import StoreWriter

    tiny = PreprocessConfig.model_validate({"padding": {"max_points": 16}, "store": {"scans_per_shard": 2}})
    with StoreWriter(tmp_path, tiny):
        pass
    with pytest.raises(StoreMismatchError) as exc:
        StoreWriter(tmp_path, with_method(tiny, "open3d-zorder"))
    assert str(exc.value) == (
        f"{tmp_path} was written with another preprocessing config (normals.method is '<unset>' in the store, "
        "'open3d-zorder' now); write to a new store or pass --overwrite to replace it"
    )
    with StoreWriter(tmp_path / "z", with_method(tiny, "open3d-zorder")):
        pass
    with pytest.raises(StoreMismatchError) as exc:
        StoreWriter(tmp_path / "z", tiny)
    assert "(normals.method is 'open3d-zorder' in the store, '<unset>' now)" in str(exc.value)


def test_preprocess_scan_estimates_normals_with_the_configured_method(monkeypatch):
    import hapose.preprocess.scan as scan

    seen = []
    real = scan.estimate_normals

    def spy(points, radius, max_nn, method):
        seen.append((radius, max_nn, method))
        return real(points, radius, max_nn, method)

    monkeypatch.setattr(scan, "estimate_normals", spy)
    pts = _walls_and_strays(np.random.default_rng(3))
    for method in NORMALS_METHODS:
        cfg = PreprocessConfig.model_validate({"voxel": {"size": None}, "ground": {"enabled": False},
                                               "normals": {"radius": 1.0, "max_nn": 20, "method": method}})
        r = preprocess_scan(pts, 0, cfg)
        np.testing.assert_array_equal(r.points[: len(pts)], estimate_normals(pts, 1.0, 20))
    assert seen == [(1.0, 20, "open3d"), (1.0, 20, "open3d-zorder")]
