"""``hapose report``: several ``hapose evaluate --json`` reports -> one comparison table
(markdown and PNG), the best value of each column marked (:mod:`hapose.eval.comparison`)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hapose.errors import DatasetNotFoundError, InvalidDatasetError
from hapose.eval.comparison import (
    Comparison,
    MethodEvaluation,
    build_comparison,
    comparison_markdown,
)

_RULE = "expected the JSON that `hapose evaluate --json` writes"


@dataclass
class ReportResult:
    """The comparison, its markdown, and the files written (``None`` without ``out_dir``)."""

    comparison: Comparison
    markdown: str
    markdown_path: Path | None = None
    png_path: Path | None = None


def read_evaluation(path: str | Path) -> MethodEvaluation:
    """One evaluation report, validated.

    Raises:
        DatasetNotFoundError: no such file.
        InvalidDatasetError: not JSON, or not an evaluation with the window protocol.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetNotFoundError(f"{path} does not exist; {_RULE}")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise InvalidDatasetError(f"{path} is not valid JSON ({exc}); {_RULE}") from None
    return MethodEvaluation.from_report(data, str(path))


def run_report(
    eval_jsons: Sequence[str | Path],
    names: list[str] | None = None,
    out_dir: str | Path | None = None,
) -> ReportResult:
    """Compare methods from their evaluation reports.

    Args:
        eval_jsons: one ``hapose evaluate --json`` file per method, in row order.
        names: row names (default: each run's method, see
            :func:`~hapose.eval.comparison.method_names`).
        out_dir: write ``report.md`` and ``report.png`` there.

    Raises:
        ConfigError: bad ``names``, reports of different window sizes.
        DatasetNotFoundError, InvalidDatasetError: a missing or unreadable report.
    """
    from hapose.trajectories import write_text_atomic

    evals = [read_evaluation(p) for p in eval_jsons]
    cmp = build_comparison(evals, names)
    md = comparison_markdown(cmp)
    result = ReportResult(comparison=cmp, markdown=md)
    if out_dir is not None:
        from hapose.eval.plots import plot_comparison, pyplot

        pyplot()  # a missing matplotlib fails before anything is written
        out = Path(out_dir)
        result.markdown_path = write_text_atomic(out / "report.md", md)
        result.png_path = plot_comparison(cmp, out / "report.png")
    return result
