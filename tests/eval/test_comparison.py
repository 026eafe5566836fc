"""The comparison table of ``hapose report``: numbers, the best value per column, names."""

from __future__ import annotations

import pytest

from hapose.errors import ConfigError, InvalidDatasetError
from hapose.eval.comparison import (
    MethodEvaluation,
    build_comparison,
    comparison_markdown,
    method_names,
)


def report(method, seqs, *, window=10, params=None, est_dir="/runs/x", protocol="windows"):
    """An ``hapose evaluate --json`` report with only what the comparison reads."""
    return {
        "est_dir": est_dir,
        "method": method,
        "method_parameters": params or {},
        "protocol": protocol,
        "window": window,
        "sequences": [
            {
                "name": n,
                "seconds_per_window": s,
                "windows": {"count": k, "mean_translation_m": t, "mean_rotation_rad": r},
            }
            for n, (k, t, r, s) in seqs.items()
        ],
    }


def ev(source, *args, **kw):
    return MethodEvaluation.from_report(report(*args, **kw), source)


@pytest.fixture
def three():
    return [
        ev("a.json", "kiss-icp", {"00": (10, 0.1234, 0.00100, 0.5), "07": (5, 0.2, 0.003, None)}),
        ev("b.json", "open3d-multiway", {"00": (10, 0.1000, 0.00200, 2.0), "07": (5, 0.3, 0.001, 1.0)}),
        ev("c.json", None, {"00": (10, 0.15, 0.00100, 0.001)}, est_dir="/runs/hapose-cpu/"),
    ]


def test_markdown_table(three):
    md = comparison_markdown(build_comparison(three))
    caption, table = md.split("\n\n")
    assert caption.startswith("Mean window APE over windows of 10 scans (translation m, rotation rad;")
    assert caption.endswith(
        "best per column in bold. 'all' pools the windows of sequences 00; its s/window is their mean."
    )
    assert table.splitlines() == [
        (
            "| method | 00 t (m) | 00 r (rad) | 00 s/window | 07 t (m) | 07 r (rad) | 07 s/window "
            "| all t (m) | all r (rad) | all s/window |"
        ),
        "|:---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        "| kiss-icp | 0.1234 | **0.00100** | 0.500 | **0.2000** | 0.00300 | - | 0.1234 | **0.00100** | 0.500 |",
        (
            "| open3d-multiway | **0.1000** | 0.00200 | 2.00 | 0.3000 | **0.00100** | **1.00** "
            "| **0.1000** | 0.00200 | 2.00 |"
        ),
        "| hapose-cpu | 0.1500 | **0.00100** | **0.001** | - | - | - | 0.1500 | **0.00100** | **0.001** |",
    ]


def test_all_pools_windows_of_common_sequences():
    a = ev("a.json", "a", {"00": (30, 0.1, 0.01, 1.0), "03": (10, 0.5, 0.05, 3.0)})
    b = ev("b.json", "b", {"00": (30, 0.2, 0.02, 1.0), "03": (10, 0.1, 0.01, 1.0)})
    cmp = build_comparison([a, b])
    pooled = {c.metric: c for c in cmp.columns if c.sequence == "all"}
    assert pooled["t"].values == pytest.approx((0.2, 0.175))  # (30 * 0.1 + 10 * 0.5) / 40
    assert pooled["r"].values == pytest.approx((0.02, 0.0175))
    assert pooled["s"].values == pytest.approx((2.0, 1.0))
    assert pooled["t"].best == {1} and pooled["s"].best == {1}


def test_time_formats():
    from hapose.eval.comparison import format_value

    assert [format_value("s", x) for x in (0.000412, 0.0123, 0.5, 1.98, 75.3, 180.4)] == [
        "0.000412",
        "0.012",
        "0.500",
        "1.98",
        "75.30",
        "180",
    ]
    assert (format_value("t", 0.04461), format_value("r", 0.002468), format_value("t", None)) == (
        "0.0446",
        "0.00247",
        "-",
    )


def test_no_timing_no_time_columns():
    a = ev("a.json", "a", {"00": (3, 0.1, 0.01, None)})
    b = ev("b.json", "b", {"00": (3, 0.2, 0.02, None)})
    assert [c.label for c in build_comparison([a, b]).columns] == ["00 t (m)", "00 r (rad)"]


def test_names_and_their_rules(three):
    assert method_names(three, ["A", "B", "C"]) == ["A", "B", "C"]
    with pytest.raises(ConfigError) as e:
        method_names(three, ["A", "B"])
    assert str(e.value) == "--names gives 2 names for 3 evaluations; give one name per EVAL_JSON, in order"
    # Two runs of one method are told apart by the parameters that differ.
    a = ev("a.json", "open3d-multiway", {"00": (1, 0.1, 0.01, 1.0)}, params={"voxel_size": 0.05, "window": 10})
    b = ev("b.json", "open3d-multiway", {"00": (1, 0.1, 0.01, 1.0)}, params={"voxel_size": 0.5, "window": 10})
    assert method_names([a, b]) == ["open3d-multiway (voxel_size=0.05)", "open3d-multiway (voxel_size=0.5)"]
    # hapose's run.json nests the model's sampling: the differing key is named in full
    h = {"window": 10, "sampling": {"num_points": 256, "method": "random"}}
    c = ev("c.json", "hapose", {"00": (1, 0.1, 0.01, 1.0)}, params=h)
    h512 = {**h, "sampling": {**h["sampling"], "num_points": 512}}
    d = ev("d.json", "hapose", {"00": (1, 0.1, 0.01, 1.0)}, params=h512)
    assert method_names([c, d]) == ["hapose (sampling.num_points=256)", "hapose (sampling.num_points=512)"]
    with pytest.raises(ConfigError) as e:
        method_names([a, a])
    assert str(e.value) == "a.json and a.json are both named 'open3d-multiway'; name the rows with --names"


def test_bad_reports():
    a = ev("a.json", "a", {"00": (3, 0.1, 0.01, None)})
    b = ev("b.json", "b", {"00": (3, 0.1, 0.01, None)}, window=5)
    with pytest.raises(ConfigError) as e:
        build_comparison([a, b])
    assert (
        str(e.value)
        == "a.json evaluated windows of 10 scans but b.json of 5; compare evaluations made with one --window"
    )
    with pytest.raises(InvalidDatasetError) as e:
        ev("s.json", "a", {"00": (3, 0.1, 0.01, None)}, protocol="sequence")
    assert str(e.value) == (
        "s.json was evaluated with --protocol sequence; the comparison needs the window protocol "
        "(evaluate with --protocol windows or all)"
    )
    with pytest.raises(InvalidDatasetError) as e:
        MethodEvaluation.from_report({"gt_dir": "x"}, "x.json")
    assert str(e.value) == "x.json has no 'sequences' list; expected the JSON that `hapose evaluate --json` writes"
