"""Reading docs/ pages in tests: a page's section and the lines of its bash block, so that a
test can compare a page's commands with the ones it runs."""

from __future__ import annotations

import re
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def section(page: str, title: str) -> str:
    """The text of ``## title`` in ``docs/page``, up to the next ``## `` heading."""
    text = (DOCS / page).read_text()
    start = text.index(f"\n## {title}\n")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def bash_lines(text: str) -> list[str]:
    """The lines of the one bash block in ``text``, each without its ``  #`` comment."""
    (block,) = re.findall(r"```bash\n(.*?)```", text, flags=re.S)
    return [line.split("  #")[0].rstrip() for line in block.splitlines()]
