"""The beam model of the simulated LiDAR."""

from __future__ import annotations

import numpy as np

from hapose.datasets import sim


def test_beam_model_is_an_hdl64e():
    beams = sim.BeamModel()
    el = np.asarray(beams.elevations_deg)
    assert el.size == 64 and el[0] == 2.0 and el[-1] == -24.8
    assert np.all(np.diff(el) < 0)
    assert beams.num_azimuth == 2000 and beams.max_range == 120.0 and beams.range_sigma == 0.02
    d = beams.directions()
    assert d.shape == (64 * 2000, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    o, d_kept = beams.rays()
    blocked = 1 - d_kept.shape[0] / d.shape[0]
    assert 0.03 < blocked < 0.15  # the ego car hides the lowest beams, mostly ahead and behind
    assert np.degrees(np.arcsin(d_kept[:, 2])).min() < -24.0  # but not to the sides


def test_cast_scan_sees_flat_ground_from_the_sensor_height():
    """One scan over a 400 m square of road at z = 0, the LiDAR 1.73 m above it, level."""
    beams = sim.BeamModel(num_azimuth=200)
    v = np.array([[-200.0, -200.0, 0.0], [200.0, -200.0, 0.0], [200.0, 200.0, 0.0], [-200.0, 200.0, 0.0]])
    road = sim.CLASS_ID["road"]
    mesh = sim.Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), np.full(2, road, np.int16), np.full(2, 0.42), np.zeros(3))
    setup = sim.ScanSetup(sim.Raycaster(mesh), beams, beams.rays())
    T_world_velo = np.eye(4)
    T_world_velo[:3, 3] = (5.0, -3.0, sim.SENSOR_HEIGHT)
    pts = sim.cast_scan(setup, T_world_velo, np.random.default_rng(0))
    assert pts.dtype == np.float32 and pts.shape[1] == 4 and pts.shape[0] > 1000
    np.testing.assert_allclose(pts[:, 2], -sim.SENSOR_HEIGHT, atol=0.15)  # 2 cm range noise, steep beams
    assert pts[:, 3].min() >= 0.0 and pts[:, 3].max() <= 1.0
    np.testing.assert_array_equal(pts, sim.cast_scan(setup, T_world_velo, np.random.default_rng(0)))
