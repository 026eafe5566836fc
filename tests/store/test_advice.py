"""What the store's errors tell the user to run (:mod:`hapose.store.advice`): the rebuild of a
damaged sequence names its preset, and no other module of the store names a ``hapose`` command."""

from __future__ import annotations

import re
from pathlib import Path

from hapose.store import PoseStore, StoreWriter

STORE = Path(__file__).resolve().parents[2] / "hapose" / "store"

#: What only advice.py may say: a hapose command in quotes, or an option of one.
CLI_TEXT = re.compile(r"'hapose [a-z]|--(overwrite|verify|refine|storage-option|sequences|config)\b")


def test_a_preset_store_names_its_preset(tmp_path):
    from hapose.preprocess import load_preprocess_config
    from hapose.store.advice import rebuild_advice

    cfg = load_preprocess_config("fast")
    StoreWriter(tmp_path / "s.zarr", cfg).close()
    attrs = PoseStore(tmp_path / "s.zarr").attrs
    assert rebuild_advice(str(tmp_path / "s.zarr"), "07", attrs) == (
        f"rebuild it with 'hapose preprocess KITTI_ROOT {tmp_path / 's.zarr'} --sequences 07 --overwrite --config fast'"
    )


def _strings(path: Path) -> list[tuple[int, str]]:
    """The string literals of a module outside its docstrings (which may name commands)."""
    import ast

    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [(n.lineno, n.value) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs]


def test_only_advice_names_the_commands_to_run():
    # location.py parses --storage-option itself: its lines about that option name the option given
    own_option = {"location.py": "--storage-option"}
    found = []
    for path in sorted(STORE.glob("*.py")):
        if path.name == "advice.py":
            continue
        for line, text in _strings(path):
            hit = CLI_TEXT.search(text)
            if hit and hit.group(0) != own_option.get(path.name):
                found.append(f"{path.name}:{line}: {text!r}")
    assert found == []


def test_older_schema_warning_names_what_the_store_lacks():
    from hapose.store.advice import older_schema_warning

    assert older_schema_warning("s.zarr", 2, 3) == (
        "s.zarr has store schema 2 (an older hapose's, without the ground points that --refine icp registers): "
        "it is written on in schema 2; preprocess into a new store for schema 3"
    )
