"""The wheel: built from a copy of the sources without network, it holds the license, the type
marker, the presets and the bundled model, and installed into a fresh venv its ``hapose``
command runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import hapose

REPO = Path(__file__).resolve().parents[1]


def run(*args, cwd: Path, env: dict | None = None) -> str:
    done = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"{args}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
def test_the_wheel_holds_the_package_data_and_its_command_runs_in_a_fresh_venv(tmp_path):
    pytest.importorskip("build")
    # A copy of what the wheel is built from, so the build's build/ and egg-info stay out of the tree.
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, src / name)
    shutil.copytree(REPO / "hapose", src / "hapose", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    run(sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", tmp_path / "dist", cwd=src)
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    assert wheel.name == f"hapose-{hapose.__version__}-py3-none-any.whl"

    names = set(zipfile.ZipFile(wheel).namelist())
    info = f"hapose-{hapose.__version__}.dist-info"
    presets = sorted(p.name for p in (REPO / "hapose" / "configs").glob("*.yaml"))
    models = sorted(p.name for p in (REPO / "hapose" / "model" / "pretrained").glob("*.pt"))
    assert presets == ["cpu-paper.yaml", "cpu.yaml", "fast.yaml", "paper.yaml", "sim.yaml"]
    assert models == ["hapose-cpu-v1.pt"]
    expected = {f"{info}/licenses/LICENSE", "hapose/py.typed", "hapose/cli/app.py", "hapose/config.py",
                *(f"hapose/configs/{n}" for n in presets), *(f"hapose/model/pretrained/{n}" for n in models)}
    assert expected <= names, sorted(expected - names)
    assert not [n for n in names if n.startswith(("tests/", "benchmarks/", "experiments/")) or "__pycache__" in n]
    metadata = zipfile.ZipFile(wheel).read(f"{info}/METADATA").decode()
    for line in ("License-Expression: MIT", "Project-URL: Issues, https://github.com/hapose/hapose/issues",
                 "Provides-Extra: tensorboard", "Requires-Dist: rosbags>=0.9; extra == \"ros\"",
                 "Requires-Dist: kiss-icp>=1.0", "Classifier: Typing :: Typed"):
        assert line in metadata.splitlines(), line

    # A fresh venv with the wheel alone (pip run under its python, no index); the dependencies come
    # from this venv's site-packages through a .pth added after the install, so pip sees no hapose.
    venv = tmp_path / "venv"
    run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "--quiet",
        "--disable-pip-version-check", wheel, cwd=tmp_path)
    site = Path(run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path).strip())
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "hapose_test_deps.pth").write_text("".join(f"{p}\n" for p in sorted(ours)))

    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    where = run(python, "-c", "import hapose, hapose.config as c; print(hapose.__file__); print(c.PRESET_DIR)",
                cwd=tmp_path, env=env).splitlines()
    assert Path(where[0]) == site / "hapose" / "__init__.py"  # the wheel's files, not the source tree
    assert sorted(p.name for p in Path(where[1]).glob("*.yaml")) == presets
    hapose_cmd = venv / "bin" / "hapose"
    assert run(hapose_cmd, "--version", cwd=tmp_path, env=env) == f"hapose {hapose.__version__}\n"
    help_text = run(hapose_cmd, "--help", cwd=tmp_path, env=env)
    for command in ("preprocess", "train", "predict", "evaluate", "config"):
        assert f" {command} " in help_text, command
    shown = run(hapose_cmd, "config", "show", "fast", cwd=tmp_path, env=env)
    assert shown.startswith("# fast, every key resolved; read by 'hapose preprocess --config fast'\n")
