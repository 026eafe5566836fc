"""What of a preprocessing config a trained model depends on (hapose predict's check)."""

from __future__ import annotations

from hapose.preprocess import PreprocessConfig, load_preprocess_config
from hapose.preprocess.config import model_input_differences, preset_for


def cfg(**sections) -> dict:
    return PreprocessConfig.model_validate(sections).model_dump(mode="json")


def test_model_input_differences():
    assert model_input_differences(cfg(), cfg()) == {}
    # the store's layout and the subsample's seed change no value a model reads
    assert model_input_differences(cfg(), cfg(store={"codec": "blosc-lz4", "scans_per_shard": 2},
                                              padding={"seed": 9})) == {}
    assert model_input_differences(cfg(), cfg(voxel={"size": None}, padding={"max_points": 100})) == {
        "padding.max_points": (80000, 100), "voxel.size": (0.05, None)}
    # a step that is off: only its switch counts
    off = cfg(ground={"enabled": False, "distance_threshold": 0.3})
    assert model_input_differences(off, cfg(ground={"enabled": False})) == {}
    assert model_input_differences(off, cfg()) == {"ground.enabled": (False, True)}
    assert model_input_differences(cfg(correction={"angle_deg": 0.3}), cfg()) == {}
    assert model_input_differences(cfg(correction={"kitti_vertical_angle": True, "angle_deg": 0.3}),
                                   cfg(correction={"kitti_vertical_angle": True})) == {
        "correction.angle_deg": (0.3, 0.205)}
    # a config recorded before a field existed: that field's default
    old = cfg()
    del old["ground"]["max_candidates"]
    assert model_input_differences(old, cfg()) == {}


def test_preset_for():
    for name in ("fast", "paper", "sim"):
        assert preset_for(load_preprocess_config(name).model_dump(mode="json")) == name
    assert preset_for(cfg(voxel={"size": 0.3})) is None
