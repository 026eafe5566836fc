"""docs/architecture.md, the newcomer's map, is true to the code: every file it names exists where
it says, and every ``path.py: name`` it points at defines that name."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = (ROOT / "docs" / "architecture.md").read_text()
PACKAGE = ROOT / "hapose"


def _table(heading: str) -> list[list[str]]:
    section = DOC.split(heading, 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and not line.startswith("| ---")]
    return [[cell.strip() for cell in row.strip("|").split("|")] for row in rows[1:]]


def _files(cell: str) -> list[str]:
    return [name for name in re.findall(r"`([\w/.]+)`", cell) if name.endswith(".py") or name.endswith("/")]


def test_the_stages_table_names_files_that_exist_in_their_package():
    rows = _table("## The stages, where each lives")
    assert len(rows) >= 10
    for stage, package, first in rows:
        (where,) = re.findall(r"`([\w/.]+)`", package)
        assert (ROOT / where).exists(), (stage, where)
        for name in _files(first):
            base = ROOT / where if (ROOT / where).is_dir() else ROOT
            assert (base / name).exists(), (stage, where, name)


def test_the_prediction_modules_are_the_packages():
    rows = _table("## Prediction, step by step")
    named = {re.findall(r"`([\w/.]+)`", module)[0] for module, _ in rows}
    on_disk = {p.name for p in (PACKAGE / "pipelines" / "predict").glob("*.py") if p.name != "__init__.py"}
    assert named == on_disk


def test_every_pointer_to_a_definition_holds():
    pointers = re.findall(r"`([\w/]+\.py): (\w+)`", DOC)
    assert len(pointers) >= 3
    for path, name in pointers:
        source = (PACKAGE / path).read_text()
        assert re.search(rf"^(def|class) {name}\b|^{name} = ", source, flags=re.M), (path, name)


def test_every_path_it_names_exists():
    prose = "\n".join(line for line in DOC.splitlines() if not line.startswith("| "))  # tables: above
    for path in set(re.findall(r"`((?:hapose/|tests/)?[a-z_]+/[\w/]+\.py)", prose)):
        if "NAME" in path or "X/" in path:
            continue  # placeholders: cli/NAME_cmd.py, hapose/X/y.py
        assert (ROOT / path).exists() or (PACKAGE / path).exists(), path
