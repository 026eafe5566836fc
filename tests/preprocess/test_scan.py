import warnings

import numpy as np
import pytest

from hapose.datasets import open_kitti
from hapose.errors import ConfigError
from hapose.preprocess import CHANNELS, PreprocessConfig, load_preprocess_config, preprocess_scan, too_few_points
from hapose.preprocess.steps import crop_range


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
    assert str(exc.value) == (
        "nosuch is neither a YAML file nor a preprocessing preset; preprocessing presets: fast, paper, sim"
    )
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config("cpu")
    assert str(exc.value) == (
        "cpu is a training preset ('hapose train --preset cpu'), not a preprocessing one; preprocessing presets: "
        "fast, paper, sim"
    )


def test_config_defaults_are_the_paper_preset():
    # but for normals.method and ground.keep_points: the defaults are what stores hold that were
    # written before those fields
    paper = load_preprocess_config("paper")
    assert paper.normals.method == "open3d-zorder" and PreprocessConfig().normals.method == "open3d"
    assert paper.ground.keep_points == 16384 and PreprocessConfig().ground.keep_points == 0
    assert PreprocessConfig.model_validate(
        {"normals": {"method": "open3d-zorder"}, "ground": {"keep_points": 16384}}) == paper


def test_min_points_default_floor_and_presets(tmp_path):
    assert PreprocessConfig().padding.min_points == 256
    assert {load_preprocess_config(n).padding.min_points for n in ("paper", "fast", "sim")} == {256}
    bad = tmp_path / "bad.yaml"
    bad.write_text("preprocess:\n  padding:\n    min_points: 8\n")
    with pytest.raises(ConfigError) as exc:
        load_preprocess_config(str(bad))
    assert str(exc.value) == f"{bad}: padding.min_points: Input should be greater than or equal to 32"
    # A scan that fills P_max is usable whatever min_points (stores of tiny P_max, tests).
    tiny = PreprocessConfig.model_validate({"padding": {"max_points": 16}})
    assert tiny.padding.usable_points == 16


def test_min_points_at_its_default_keeps_the_config_fingerprint_of_before():
    """The default is left out of the dump: stores of a default config keep the config fingerprint
    they had before the field (this one is the paper preset's, as commit 586643a computed it)."""
    from hapose.config import config_fingerprint

    assert "min_points" not in PreprocessConfig().model_dump(mode="json")["padding"]
    assert config_fingerprint(PreprocessConfig()) == (
        "sha256:2a2864cee02f5b45de096d90f1d7755d37ba8d4828396df8435b0ec0a6484d51"
    )
    other = PreprocessConfig.model_validate({"padding": {"min_points": 300}})
    assert other.model_dump(mode="json")["padding"]["min_points"] == 300
    assert PreprocessConfig.model_validate(other.model_dump(mode="json")) == other
    assert config_fingerprint(other) != config_fingerprint(PreprocessConfig())


def _ring(rng, n=3000):
    """Points on walls 5-20 m around the sensor, above the ground."""
    a = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(5, 20, n)
    return np.stack([r * np.cos(a), r * np.sin(a), rng.uniform(-1, 3, n), rng.uniform(0, 1, n)], 1).astype(np.float32)


def test_scans_without_usable_points_say_why():
    cfg = load_preprocess_config("sim")
    rng = np.random.default_rng(0)
    good = preprocess_scan(_ring(rng), 0, cfg)
    assert good.num_points >= 256 and too_few_points(good, cfg) is None

    nan = np.full((500, 4), np.nan, dtype=np.float32)
    r = preprocess_scan(nan, 1, cfg)
    assert (r.num_points, too_few_points(r, cfg)) == (
        0, "keeps 0 points after preprocessing, fewer than padding.min_points 256 (all 500 are NaN, inf or farther "
        "than 10000 m)"
    )
    near = _ring(rng, 500)
    near[:, :3] *= 0.1  # all within 2 m: inside the crop's 2.5 m
    r = preprocess_scan(near, 2, cfg)
    assert too_few_points(r, cfg) == (
        "keeps 0 points after preprocessing, fewer than padding.min_points 256 "
        "(none of its 500 points lies in the crop range 2.5-80 m)"
    )
    ground = rng.uniform([-20, -20, -1.73, 0], [20, 20, -1.73, 1], size=(3000, 4)).astype(np.float32)
    r = preprocess_scan(ground, 3, cfg)
    c = r.counts
    assert c["ground"] == 0 and c["voxel"] > 256
    assert too_few_points(r, cfg) == (
        "keeps 0 points after preprocessing, fewer than padding.min_points 256 "
        f"({c['read']} read, {c['crop']} after the crop, {c['voxel']} after the voxel grid, 0 after ground removal)"
    )
    one = preprocess_scan(np.array([[5, 5, 0, 0.5]], np.float32), 4, cfg)
    assert too_few_points(one, cfg).startswith("keeps 1 point after preprocessing, fewer than padding.min_points 256")
    # The threshold is the config's.
    stricter = cfg.model_copy(update={"padding": cfg.padding.model_copy(update={"min_points": good.num_points + 1})})
    assert too_few_points(good, stricter).startswith(
        f"keeps {good.num_points} points after preprocessing, fewer than padding.min_points {good.num_points + 1} ("
    )


def test_damaged_scan_values_raise_no_numpy_warning():
    """A scan of random bytes (a damaged file of the right size) holds NaN, inf and huge values:
    they are dropped by the crop without a RuntimeWarning on the way."""
    garbage = np.frombuffer(np.random.default_rng(0).bytes(16 * 2000), dtype=np.float32).reshape(-1, 4).copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = preprocess_scan(garbage, 0, load_preprocess_config("paper"))
        kept = crop_range(garbage)
    assert np.isfinite(r.points).all() and too_few_points(r, load_preprocess_config("paper")) is not None
    assert np.isfinite(kept).all() and np.linalg.norm(kept[:, :3], axis=1).max() < 10_000
    with np.errstate(all="ignore"):
        near = np.linalg.norm(garbage[:, :3].astype(np.float64), axis=1) < 10_000
    assert len(kept) == (near & np.isfinite(garbage[:, 3])).sum() > 0
