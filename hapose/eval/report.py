"""Text table and JSON of an :class:`~hapose.eval.evaluation.EvaluationReport`."""

from __future__ import annotations

import json
import math
from typing import TypeVar

from hapose.eval.evaluation import EvaluationReport

T = TypeVar("T")


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _computed(value: T | None, sequence: str, what: str) -> T:
    """``value``, which the protocol that shows it always computes (:func:`~hapose.eval.evaluation.evaluate_sequence`).

    Raises:
        AttributeError: it is None, as reading its first figure would.
    """
    if value is None:
        raise AttributeError(f"sequence {sequence} has no {what}, which its protocol computes")
    return value


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)]
    line = lambda cells: "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    return [line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in rows]


def render_table(report: EvaluationReport) -> str:
    """The seed paper's table (per sequence: windows, translation and rotation APE), plus the
    whole-sequence metrics when the protocol asks for them; an ``all`` row pools every window /
    every KITTI segment when more than one sequence is shown."""
    out: list[str] = []
    many = len(report.sequences) > 1
    summary = report.summary()
    if report.protocol in ("windows", "all"):
        timed = any(s.seconds_per_window is not None for s in report.sequences)
        header = ["sequence", "scans", "windows", "APE t (m)", "APE r (rad)"] + (["s/window"] if timed else [])
        rows = []
        for s in report.sequences:
            w = _computed(s.windows, s.name, "windows")
            row = [
                s.name,
                str(s.num_scans),
                str(w.count),
                _f(w.mean_translation_m, ".4f"),
                _f(w.mean_rotation_rad, ".5f"),
            ]
            rows.append(row + ([_f(s.seconds_per_window, ".4f")] if timed else []))
        if many:
            rows.append(
                [
                    "all",
                    str(sum(s.num_scans for s in report.sequences)),
                    str(summary["windows"]),
                    _f(summary["mean_translation_m"], ".4f"),
                    _f(summary["mean_rotation_rad"], ".5f"),
                ]
                + (["-"] if timed else [])
            )
        out.append(
            f"window protocol: mean over windows of {report.window} scans "
            "(both re-anchored at each window's first scan), APE RMSE"
        )
        out += _table(header, rows)
    if report.protocol in ("sequence", "all"):
        if out:
            out.append("")
        header = [
            "sequence",
            "length (m)",
            "APE t (m)",
            "APE r (rad)",
            "aligned t (m)",
            "aligned r (rad)",
            "RPE t (m)",
            "RPE r (rad)",
            "t_rel (%)",
            "r_rel (deg/100m)",
        ]
        rows = []
        for s in report.sequences:
            a, u, r = _computed(s.ape_anchored, s.name, "ape_anchored"), s.ape_aligned, s.rpe
            k = _computed(s.kitti, s.name, "kitti")
            rows.append(
                [
                    s.name,
                    f"{s.length_m:.1f}",
                    _f(a.translation_m.rmse, ".4f"),
                    _f(a.rotation_rad.rmse, ".5f"),
                    _f(u.translation_m.rmse if u else None, ".4f"),
                    _f(u.rotation_rad.rmse if u else None, ".5f"),
                    _f(r.translation_m.rmse if r else None, ".4f"),
                    _f(r.rotation_rad.rmse if r else None, ".5f"),
                    _f(k.t_rel_percent, ".3f"),
                    _f(k.r_rel_deg_per_100m, ".4f"),
                ]
            )
        if many:
            rows.append(
                ["all", f"{sum(s.length_m for s in report.sequences):.1f}"]
                + ["-"] * 6
                + [_f(summary["t_rel_percent"], ".3f"), _f(summary["r_rel_deg_per_100m"], ".4f")]
            )
        out.append(
            "sequence protocol: APE RMSE anchored at the first scan and after SE(3) Umeyama alignment; "
            "RPE RMSE over consecutive scans; KITTI devkit drift over 100-800 m"
        )
        out += _table(header, rows)
    return "\n".join(out)


def report_json(report: EvaluationReport) -> str:
    """The report as indented JSON (``None`` for what was not measured)."""
    return json.dumps(report.to_dict(), indent=2, allow_nan=False) + "\n"
