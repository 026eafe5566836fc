import numpy as np
import pytest

from hapose.datasets import open_kitti
from hapose.errors import ConfigError
from hapose.preprocess import CHANNELS, PreprocessConfig, load_preprocess_config, preprocess_scan


@pytest.mark.kitti
def test_paper_preset_on_a_real_scan(kitti_sample):
    cfg = load_preprocess_config("paper")
    seq = open_kitti(kitti_sample, "07")[0]
    raw = seq.load_scan(0)
    r = preprocess_scan(raw, 0, cfg)
    assert r.points.shape == (cfg.padding.max_points, len(CHANNELS))
    # The paper: about 70k points survive voxel 0.05 m + ground removal on a KITTI scan.
    assert 55_000 <= r.num_points <= 80_000
    valid = r.points[: r.num_points]
    np.testing.assert_allclose(np.linalg.norm(valid[:, 3:6], axis=1), 1.0, atol=1e-4)
    np.testing.assert_array_equal(r.points[r.num_points :], 0)
    # The ground plane lies ~1.73 m under the sensor and its points are gone.
    assert r.ground_plane[3] == pytest.approx(1.73, abs=0.1)
    dist = valid[:, :3] @ r.ground_plane[:3] + r.ground_plane[3]
    assert np.all(np.abs(dist) >= cfg.ground.distance_threshold - 1e-4)
    assert set(r.seconds) == {"crop", "correction", "voxel", "ground", "normals", "padding"}


@pytest.mark.kitti
def test_preprocess_is_deterministic(kitti_sample):
    cfg = load_preprocess_config("fast")
    seq = open_kitti(kitti_sample, "05")[0]
    raw = seq.load_scan(3)
    a = preprocess_scan(raw, 3, cfg)
    b = preprocess_scan(raw, 3, cfg)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.num_points == b.num_points


def test_presets_load_and_unknown_keys_fail(tmp_path):
    assert load_preprocess_config("paper").voxel.size == 0.05
    assert load_preprocess_config("fast").padding.max_points == 8192
    bad = tmp_path / "bad.yaml"
    bad.write_text("preprocess:\n  voxel:\n    sise: 0.1\n")
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config(str(bad))
    assert str(exc.value) == f"{bad}: voxel.sise: Extra inputs are not permitted"
    bad.write_text("preprocess:\n  crop:\n    min_range: 5\n    max_range: 2\n")
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config(str(bad))
    assert str(exc.value) == f"{bad}: crop: Value error, max_range must be larger than min_range"
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config("nosuch")
    assert str(exc.value) == "nosuch is neither a YAML file nor a preset; presets: cpu, cpu-paper, fast, paper, sim"


def test_config_defaults_are_the_paper_preset():
    assert PreprocessConfig() == load_preprocess_config("paper")
