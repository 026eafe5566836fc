"""The two protocols on one sequence, the report's table and JSON, and the plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from drives import chain

from hapose.errors import ConfigError
from hapose.eval import EvaluationReport, evaluate_sequence, evaluate_windows
from hapose.eval.report import render_table, report_json


def test_window_protocol_counts_and_spacing():
    gt = chain(4541, step_m=0.8, yaw_rad=0.001)
    w = evaluate_windows(gt, gt, window=10, num_windows=100)
    assert w.count == 100
    assert w.starts[0] == 0 and w.starts[-1] == 4541 - 10
    assert np.all(np.diff(w.starts) > 0)
    np.testing.assert_allclose(w.translation_m, 0.0, atol=1e-9)


def test_window_protocol_is_fewer_on_short_sequences_and_deterministic():
    gt = chain(50, step_m=1.0)
    est = chain(50, step_m=1.1)
    a = evaluate_windows(est, gt, window=10, num_windows=100)
    b = evaluate_windows(est, gt, window=10, num_windows=100)
    assert a.count == 41 and a.starts == list(range(41))
    assert a.starts == b.starts
    np.testing.assert_array_equal(a.translation_m, b.translation_m)
    # A 10% scale error over a 10-scan window: errors 0.1 k m, k = 0..9.
    np.testing.assert_allclose(a.translation_m, 0.1 * np.sqrt(np.mean(np.arange(10.0) ** 2)))
    assert evaluate_windows(est[:9], gt[:9], window=10, num_windows=5).count == 0


def test_identity_estimate_all_protocols():
    gt = chain(200, step_m=1.0, yaw_rad=0.01)
    est = np.tile(np.eye(4), (200, 1, 1))
    res = evaluate_sequence("00", gt, est, protocol="all", window=10, num_windows=5)
    assert res.windows.count == 5
    t = np.linalg.norm(gt[:, :3, 3], axis=1)
    assert res.ape_anchored.translation_m.rmse == pytest.approx(np.sqrt(np.mean(t**2)))
    assert res.ape_anchored.rotation_rad.max == pytest.approx(0.01 * 199)
    assert res.rpe.translation_m.rmse == pytest.approx(1.0)
    assert res.rpe.rotation_rad.rmse == pytest.approx(0.01)
    # An estimate that never moves leaves no direction to align: Umeyama is skipped, with a note.
    assert res.ape_aligned is None and "no Umeyama alignment" in res.notes[0]
    assert res.kitti.t_rel_percent is not None and len(res.kitti.segments) > 0
    assert res.length_m == pytest.approx(199.0)


def test_short_sequence_notes_instead_of_crashing():
    gt = chain(5, step_m=1.0)
    res = evaluate_sequence("03", gt, gt, protocol="all", window=10, num_windows=100)
    assert res.windows.count == 0 and res.windows.mean_translation_m is None
    assert res.kitti.t_rel_percent is None
    assert res.ape_aligned is None  # a straight line: the alignment's rotation is not unique
    assert res.notes == [
        "sequence 03: 5 scans, fewer than one window of 10; no window evaluated",
        "sequence 03: GT and estimate positions span fewer than two directions; no Umeyama alignment "
        "(its rotation is not unique)",
        "sequence 03: GT path of 4.0 m is shorter than the shortest KITTI segment (100 m); no t_rel / r_rel",
    ]
    report = EvaluationReport("gt", "est", "all", 10, 100, sequences=[res])
    lines = render_table(report).splitlines()
    assert lines[3].split() == ["03", "5", "0", "-", "-"]
    assert lines[8].split() == ["03", "4.0", "0.0000", "0.00000", "-", "-", "0.0000", "0.00000", "-", "-"]
    d = json.loads(report_json(report))
    assert d["sequences"][0]["ape_aligned"] is None
    assert d["summary"]["t_rel_percent"] is None


def test_bad_protocol_options():
    gt = chain(20)
    with pytest.raises(ConfigError, match="protocol 'window' is unknown; use one of windows, sequence, all"):
        evaluate_sequence("00", gt, gt, protocol="window")
    with pytest.raises(ConfigError, match="at least 2 scans"):
        evaluate_sequence("00", gt, gt, window=1)
    with pytest.raises(ValueError, match="must both be"):
        evaluate_sequence("00", gt, gt[:-1])


def test_table_and_json_of_two_sequences():
    seqs = [
        evaluate_sequence(
            name, chain(1200, step_m=1.0, yaw_rad=0.002), chain(1200, step_m=1.01, yaw_rad=0.0021), protocol="all"
        )
        for name in ("00", "05")
    ]
    seqs[1].seconds_per_window = 0.0123
    report = EvaluationReport("gt", "est", "all", 10, 100, sequences=seqs)
    lines = render_table(report).splitlines()
    assert lines[1].split() == ["sequence", "scans", "windows", "APE", "t", "(m)", "APE", "r", "(rad)", "s/window"]
    assert lines[3].split()[:3] == ["00", "1200", "100"] and lines[3].split()[-1] == "-"
    assert lines[4].split()[-1] == "0.0123"
    assert lines[5].split()[:3] == ["all", "2400", "200"]
    d = json.loads(report_json(report))
    assert [s["name"] for s in d["sequences"]] == ["00", "05"]
    s0 = d["sequences"][0]
    assert s0["windows"]["count"] == 100 and len(s0["windows"]["per_window"]) == 100
    assert s0["ape_anchored"]["rotation_deg"]["rmse"] == pytest.approx(
        np.degrees(s0["ape_anchored"]["rotation_rad"]["rmse"])
    )
    assert set(s0["kitti"]["per_length"]) == {"100", "200", "300", "400", "500", "600", "700", "800"}
    # Pooled over both sequences' segments, which are identical here.
    assert d["summary"]["t_rel_percent"] == pytest.approx(s0["kitti"]["t_rel_percent"])


def test_plots_are_written(tmp_path):
    pytest.importorskip("matplotlib")
    from hapose.eval.plots import plot_sequence

    res = evaluate_sequence("07", chain(300, yaw_rad=0.01), chain(300, step_m=1.02, yaw_rad=0.011), protocol="all")
    paths = plot_sequence(res, tmp_path / "plots")
    assert [p.name for p in paths] == ["07_top.png", "07_errors.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_training_curve_png(tmp_path):
    import json

    from hapose.eval.plots import plot_training

    lines = [
        {"event": "train", "step": s, "loss": 1.0 / s, "loss_translation": 0.9 / s, "loss_rotation": 0.1 / s}
        for s in range(1, 50)
    ]
    lines += [
        {
            "event": "val",
            "step": s,
            "ape_t": 1.0 / s,
            "ape_r": 0.01 / s,
            "identity_ape_t": 2.0,
            "identity_ape_r": 0.02,
            "mean_motion_ape_t": 0.5,
            "mean_motion_ape_r": 0.01,
        }
        for s in (10, 20, 40)
    ]
    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text("\n".join(json.dumps(e) for e in lines) + "\n")
    png = plot_training(metrics, tmp_path / "curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_training_curve_adds_a_turning_windows_panel(tmp_path):
    import json
    import struct

    from hapose.eval.plots import plot_training

    split = {"windows": 3, "ape_t": 1.0, "ape_r": 0.05, "identity_ape_t": 2.0, "identity_ape_r": 0.15}
    base = {
        "event": "val",
        "ape_t": 1.0,
        "ape_r": 0.01,
        "identity_ape_t": 2.0,
        "identity_ape_r": 0.02,
        "mean_motion_ape_t": 0.5,
        "mean_motion_ape_r": 0.01,
    }
    lines = [
        {"event": "train", "step": s, "loss": 1.0 / s, "loss_translation": 0.9 / s, "loss_rotation": 0.1 / s}
        for s in range(1, 50)
    ]
    widths = []
    for name, extra in (
        ("plain", {}),
        ("turns", {"turning": split, "straight": {**split, "windows": 7, "ape_r": 0.004}}),
    ):
        metrics = tmp_path / f"{name}.jsonl"
        metrics.write_text(
            "\n".join(json.dumps(e) for e in lines + [{**base, "step": s, **extra} for s in (10, 20, 40)]) + "\n"
        )
        png = plot_training(metrics, tmp_path / f"{name}.png", dpi=100).read_bytes()
        widths.append(struct.unpack(">I", png[16:20])[0])  # IHDR width
    assert widths == [1500, 2000]  # three panels of 5 in, then a fourth for the turning windows
