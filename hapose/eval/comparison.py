"""Several methods' evaluations side by side: the seed paper's comparison table.

Input: the JSON reports of ``hapose evaluate --json`` (window protocol), one per method. Output:
one table, a row per method, for each sequence its mean window APE translation (m), rotation
(rad) and time per window (s, from the estimates' ``run.json``), then the same pooled over the
sequences every method has; the best (lowest) value of each column is marked.

Pure: dicts in, a :class:`Comparison` and markdown text out. Reading the files is
:mod:`hapose.pipelines.report`'s job, drawing the PNG :func:`hapose.eval.plots.plot_comparison`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hapose.config import flatten
from hapose.errors import ConfigError, InvalidDatasetError

METRICS: tuple[tuple[str, str], ...] = (("t", "t (m)"), ("r", "r (rad)"), ("s", "s/window"))


@dataclass(frozen=True)
class MethodEvaluation:
    """One method's window-protocol figures, read from one evaluation report.

    Attributes:
        source: where the report came from (a path, for messages).
        method: the method recorded in the estimates' ``run.json``, ``None`` if unknown.
        parameters: that run's parameters.
        est_dir: the folder of estimates evaluated.
        window: W of the window protocol.
        sequences: per sequence ``{"windows": K, "t": m, "r": rad, "s": s per window or None}``.
    """

    source: str
    method: str | None
    parameters: dict
    est_dir: str
    window: int
    sequences: dict[str, dict]

    @classmethod
    def from_report(cls, report: dict, source: str) -> MethodEvaluation:
        """Read a ``hapose evaluate --json`` report.

        Raises:
            InvalidDatasetError: not such a report, or one without the window protocol.
        """
        rule = "expected the JSON that `hapose evaluate --json` writes"
        if not isinstance(report, dict) or not isinstance(report.get("sequences"), list):
            raise InvalidDatasetError(f"{source} has no 'sequences' list; {rule}")
        if report.get("protocol") not in ("windows", "all"):
            raise InvalidDatasetError(
                f"{source} was evaluated with --protocol {report.get('protocol')}; the comparison needs the "
                "window protocol (evaluate with --protocol windows or all)"
            )
        seqs: dict[str, dict] = {}
        for s in report["sequences"]:
            try:
                w = s["windows"]
                seqs[str(s["name"])] = {
                    "windows": int(w["count"]),
                    "t": _num(w["mean_translation_m"]),
                    "r": _num(w["mean_rotation_rad"]),
                    "s": _num(s.get("seconds_per_window")),
                }
            except (KeyError, TypeError, ValueError):
                raise InvalidDatasetError(f"{source}: a sequence entry lacks its window figures; {rule}") from None
        if not seqs:
            raise InvalidDatasetError(f"{source} holds no evaluated sequence; {rule}")
        params = report.get("method_parameters")
        return cls(
            source=source,
            method=report.get("method"),
            parameters=params if isinstance(params, dict) else {},
            est_dir=str(report.get("est_dir", "")),
            window=int(report.get("window", 0)),
            sequences=seqs,
        )


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Column:
    """One column: ``sequence`` (a name or ``"all"``), ``metric`` (``t``, ``r`` or ``s``), one
    value per method (``None``: not measured) and the indices of the best methods."""

    sequence: str
    metric: str
    values: tuple[float | None, ...]
    best: frozenset[int]

    @property
    def label(self) -> str:
        return f"{self.sequence} {dict(METRICS)[self.metric]}"


@dataclass
class Comparison:
    """The comparison table: ``names[i]`` is row i; ``columns`` in display order."""

    names: list[str]
    window: int
    sequences: list[str]
    common: list[str]
    columns: list[Column] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)

    def cell(self, column: Column, row: int) -> str:
        return format_value(column.metric, column.values[row])


def format_value(metric: str, x: float | None) -> str:
    """How a value is shown: t with 4 decimals, r with 5; seconds with 2 decimals from 1 s,
    3 below, 3 significant digits under 10 ms (a network's window), none from 100 s."""
    if x is None:
        return "-"
    if metric == "t":
        return f"{x:.4f}"
    if metric == "r":
        return f"{x:.5f}"
    if x >= 100:
        return f"{x:.0f}"
    if x >= 1:
        return f"{x:.2f}"
    return f"{x:.3f}" if x >= 0.01 else f"{x:.3g}"


def method_names(evals: list[MethodEvaluation], names: list[str] | None = None) -> list[str]:
    """Row names: ``names`` when given, else each run's method, told apart by the parameters
    that differ between runs of one method (``open3d-multiway (voxel_size=0.5)``); a report
    without a method is named after its estimates' folder.

    Raises:
        ConfigError: ``names`` of the wrong length, or two rows that would share a name.
    """
    if names is not None:
        if len(names) != len(evals):
            raise ConfigError(
                f"--names gives {len(names)} names for {len(evals)} evaluations; give one name per EVAL_JSON, in order"
            )
        out = list(names)
    else:
        out = [e.method or (e.est_dir.rstrip("/").rsplit("/", 1)[-1] if e.est_dir else e.source) for e in evals]
        for base in set(out):
            group = [i for i, n in enumerate(out) if n == base]
            if len(group) < 2:
                continue
            params = {i: flatten(evals[i].parameters) for i in group}
            keys = sorted({k for i in group for k in params[i]})
            differ = [k for k in keys if len({repr(params[i].get(k)) for i in group}) > 1]
            for i in group:
                if differ:
                    out[i] = f"{base} ({', '.join(f'{k}={params[i].get(k)}' for k in differ)})"
    seen: dict[str, int] = {}
    for i, n in enumerate(out):
        if n in seen:
            raise ConfigError(
                f"{evals[seen[n]].source} and {evals[i].source} are both named {n!r}; name the rows with --names"
            )
        seen[n] = i
    return out


def _best(metric: str, values: list[float | None]) -> frozenset[int]:
    """The rows whose shown value is the lowest (ties share the mark)."""
    shown = [None if v is None else float(format_value(metric, v)) for v in values]
    finite = [v for v in shown if v is not None]
    if not finite:
        return frozenset()
    low = min(finite)
    return frozenset(i for i, v in enumerate(shown) if v is not None and v == low)


def build_comparison(evals: list[MethodEvaluation], names: list[str] | None = None) -> Comparison:
    """Lay several methods' evaluations out side by side.

    Sequences appear in the order first seen; a method without a sequence shows ``-`` there.
    The ``all`` columns pool the windows of the sequences every method has (window-weighted
    means, as ``hapose evaluate``'s ``all`` row) and average their time per window. Time columns
    appear only when some method has a timing.

    Raises:
        ConfigError: no evaluation, evaluations of different window sizes, bad ``names``.
    """
    if not evals:
        raise ConfigError("give at least one EVAL_JSON (the JSON of `hapose evaluate --json`)")
    windows = {e.window for e in evals}
    if len(windows) > 1:
        a = next(e for e in evals if e.window == evals[0].window)
        b = next(e for e in evals if e.window != evals[0].window)
        raise ConfigError(
            f"{a.source} evaluated windows of {a.window} scans but {b.source} of {b.window}; "
            "compare evaluations made with one --window"
        )
    row_names = method_names(evals, names)
    sequences: list[str] = []
    for e in evals:
        sequences += [s for s in e.sequences if s not in sequences]
    common = [s for s in sequences if all(s in e.sequences for e in evals)]
    timed = any(v["s"] is not None for e in evals for v in e.sequences.values())
    metrics = [m for m, _ in METRICS if m != "s" or timed]
    cmp = Comparison(names=row_names, window=evals[0].window, sequences=sequences, common=common,
                     sources=[e.source for e in evals])
    for seq in sequences:
        for m in metrics:
            vals = [e.sequences[seq][m] if seq in e.sequences else None for e in evals]
            cmp.columns.append(Column(seq, m, tuple(vals), _best(m, vals)))
    if len(sequences) > 1 and common:
        for m in metrics:
            vals = [_pooled(e, common, m) for e in evals]
            cmp.columns.append(Column("all", m, tuple(vals), _best(m, vals)))
    return cmp


def _pooled(e: MethodEvaluation, sequences: list[str], metric: str) -> float | None:
    rows = [e.sequences[s] for s in sequences]
    if metric == "s":
        vals = [r["s"] for r in rows]
        return sum(vals) / len(vals) if all(v is not None for v in vals) else None
    pairs = [(r[metric], r["windows"]) for r in rows if r[metric] is not None and r["windows"]]
    total = sum(k for _, k in pairs)
    return sum(v * k for v, k in pairs) / total if total else None


def comparison_markdown(cmp: Comparison) -> str:
    """The table as GitHub markdown, the best value of each column in bold, with its caption."""
    header = ["method"] + [c.label for c in cmp.columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] + ["---:"] * len(cmp.columns)) + "|"]
    for i, name in enumerate(cmp.names):
        cells = [name]
        for c in cmp.columns:
            text = cmp.cell(c, i)
            cells.append(f"**{text}**" if i in c.best else text)
        lines.append("| " + " | ".join(cells) + " |")
    timed = any(c.metric == "s" for c in cmp.columns)
    caption = (
        f"Mean window APE over windows of {cmp.window} scans (translation m, rotation rad; both trajectories "
        f"re-anchored at each window's first scan){' and time per window (s)' if timed else ''}; "
        "best per column in bold."
    )
    if any(c.sequence == "all" for c in cmp.columns):
        pooled = ", ".join(cmp.common)
        caption += f" 'all' pools the windows of sequences {pooled}" + (
            "; its s/window is their mean." if timed else "."
        )
    return caption + "\n\n" + "\n".join(lines) + "\n"
