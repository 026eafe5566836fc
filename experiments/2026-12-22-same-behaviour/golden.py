"""Record what hapose computes on a fixed set of cases, so two commits can be compared.

    PYTHONPATH=TREE python golden.py OUT_DIR      # run every case with the hapose of TREE
    python golden.py --compare OLD_DIR NEW_DIR    # what differs between two records

Every case runs the CLI (``python -m hapose``) or the Python API in OUT_DIR with relative
paths, so paths printed in messages are the same for both commits. The record
(``OUT_DIR/manifest.json``) holds, for each case, the exit code and the last stderr line, and
for each file written, its sha256 (JSON files: their content without wall-clock figures).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

SHARED = Path(os.environ.get("HAPOSE_SHARED", Path(__file__).resolve().parents[3] / "shared"))
KITTI = SHARED / "kitti"
BAD = SHARED / "kitti_bad"
# wall-clock figures and versions, which differ from run to run
VOLATILE = re.compile(r"seconds|per_second|per_window|_at$|^created|hapose_version|^python|^torch|^host")
ANSI = re.compile(r"\x1b\[[0-9;]*m")
# a progress bar's line (its rate and time differ from run to run)
PROGRESS = re.compile(r"\d+%\|")

CASES: list[tuple[str, list[str]]] = [
    ("simulate", ["simulate", "sim", "--sequences", "00,01", "--frames", "36", "--seed", "5"]),
    ("preprocess", ["preprocess", "sim", "sim.zarr", "--workers", "2"]),
    ("preprocess-kitti", ["preprocess", str(KITTI), "kitti.zarr", "--sequences", "03,07", "--workers", "2"]),
    ("inspect", ["inspect", "sim.zarr", "--verify", "--json"]),
    ("predict", ["predict", "sim.zarr", "p_chain", "-q"]),
    ("predict-graph", ["predict", "sim.zarr", "p_graph", "--window", "6", "--stride", "2", "--stitch", "graph", "-q"]),
    ("predict-passes", ["predict", "sim.zarr", "p_passes", "--passes", "3", "-q", "--sequences", "00"]),
    ("predict-refine", ["predict", "sim.zarr", "p_icp", "--refine", "icp", "-q"]),
    ("predict-refine-stride", ["predict", "sim.zarr", "p_icp_s3", "--refine", "icp", "--window", "4", "--stride", "3",
                               "-q", "--sequences", "01"]),
    ("predict-kitti", ["predict", "kitti.zarr", "p_kitti", "--refine", "icp", "-q"]),
    ("baseline", ["baseline", "kiss-icp", "sim", "b_kiss", "--no-kitti-correction", "--sequences", "00", "-q"]),
    ("evaluate", ["evaluate", "sim", "p_icp", "--protocol", "all", "--json", "e_icp.json"]),
    ("map", ["map", "sim", "p_icp", "-s", "00", "-o", "map.ply"]),
    # bad input: one line, exit 2
    ("err-corrupt-scan", ["preprocess", str(BAD / "corrupt_scan"), "bad1.zarr"]),
    ("err-calib", ["preprocess", str(BAD / "calib_without_tr"), "bad2.zarr"]),
    ("err-window", ["predict", "sim.zarr", "bad3", "--window", "99"]),
    ("err-stride", ["predict", "sim.zarr", "bad4", "--stride", "0"]),
    ("err-passes", ["predict", "sim.zarr", "bad5", "--passes", "0"]),
    ("err-no-store", ["predict", "nothing.zarr", "bad6"]),
    ("err-not-checkpoint", ["predict", "sim.zarr", "bad7", "--checkpoint", "sim/sequences/00/calib.txt"]),
    ("err-no-checkpoint", ["predict", "sim.zarr", "bad8", "--checkpoint", "missing.pt"]),
    ("err-sequence", ["predict", "sim.zarr", "bad9", "--sequences", "05"]),
    ("err-refine", ["predict", "sim.zarr", "bad10", "--refine", "gicp"]),
    ("err-stitch", ["predict", "sim.zarr", "bad11", "--stitch", "mean"]),
    ("err-inspect", ["inspect", "sim"]),
    ("err-kitti-sequence", ["preprocess", str(KITTI), "bad12.zarr", "--sequences", "04"]),
    ("err-not-a-drive", ["preprocess", "e_icp.json", "bad13.zarr"]),
    ("err-damaged", ["predict", "damaged.zarr", "bad14", "-q"]),
    ("skip-damaged", ["predict", "damaged.zarr", "p_skip", "-q", "--skip-bad-scans", "--refine", "icp"]),
    ("folder", ["preprocess", "folder", "folder.zarr", "--workers", "2"]),
    ("predict-folder", ["predict", "folder.zarr", "p_folder", "-q", "--refine", "icp"]),
    ("err-folder-gap", ["preprocess", "folder_gap", "bad15.zarr"]),
]

API = """
import numpy as np, json, sys
from hapose import PoseEstimator
from hapose.datasets import open_sequence
seq = open_sequence("sim", "00")
scans = [seq.load_scan(i) for i in range(len(seq))]
out = {}
out["alone"] = PoseEstimator.from_pretrained().estimate(scans).round(9).tolist()
out["refined"] = PoseEstimator.from_pretrained(refine=True, passes=2).estimate(scans[:20]).round(9).tolist()
try:
    PoseEstimator.from_pretrained().estimate(scans[:1])
except Exception as exc:
    out["error"] = f"{type(exc).__name__}: {exc}"
json.dump(out, open("api.json", "w"))
"""


def _prepare(case: str, cwd: Path) -> None:
    """Inputs some cases need, made from earlier cases' outputs."""
    if case == "err-damaged":
        shutil.copytree(cwd / "sim.zarr", cwd / "damaged.zarr")
        chunk = sorted((cwd / "damaged.zarr" / "00" / "points" / "c").rglob("*"))
        victim = [c for c in chunk if c.is_file()][1]
        victim.write_bytes(victim.read_bytes()[:-7] + b"garbage")
    if case == "folder":
        (cwd / "folder").mkdir()
        for i, f in enumerate(sorted((cwd / "sim" / "sequences" / "01" / "velodyne").glob("*.bin"))):
            shutil.copy(f, cwd / "folder" / f"scan_{i}.bin")
        (cwd / "folder_gap").mkdir()
        for i in (0, 1, 2, 4, 5):
            shutil.copy(cwd / "folder" / f"scan_{i}.bin", cwd / "folder_gap" / f"scan_{i}.bin")


def _digest(path: Path) -> str:
    if path.suffix == ".json":
        try:
            return json.dumps(_strip(json.loads(path.read_text())), sort_keys=True)
        except ValueError:
            pass
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if not VOLATILE.search(k)}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _files(cwd: Path) -> dict[str, str]:
    return {str(p.relative_to(cwd)): p for p in sorted(cwd.rglob("*")) if p.is_file()}


def record(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=False)
    manifest: dict[str, dict] = {}
    env = {**os.environ, "NO_COLOR": "1", "COLUMNS": "200"}
    for case, args in CASES:
        _prepare(case, out)
        before = set(_files(out))
        proc = subprocess.run([sys.executable, "-m", "hapose", *args], cwd=out, env=env, capture_output=True,
                              text=True, stdin=subprocess.DEVNULL)
        lines = [ANSI.sub("", x).rstrip() for x in proc.stderr.replace("\r", "\n").splitlines()
                 if x.strip() and not PROGRESS.search(x)]
        written = {k: _digest(p) for k, p in _files(out).items() if k not in before}
        manifest[case] = {"exit": proc.returncode, "last_line": lines[-1] if lines else "",
                          "stdout": proc.stdout if case in ("inspect",) else "", "files": written}
        print(f"{case}: exit {proc.returncode}; {lines[-1] if lines else ''}"[:200], flush=True)
    proc = subprocess.run([sys.executable, "-c", API], cwd=out, env=env, capture_output=True, text=True)
    manifest["api"] = {"exit": proc.returncode, "last_line": "", "files": {"api.json": _digest(out / "api.json")}
                       if proc.returncode == 0 else {}, "stderr": proc.stderr[-2000:] if proc.returncode else ""}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True))


def _line(text):
    """A recorded line, with a progress bar's taken as no line (records made before PROGRESS)."""
    return "" if isinstance(text, str) and PROGRESS.search(text) else text


def compare(old: Path, new: Path) -> int:
    a = json.loads((old / "manifest.json").read_text())
    b = json.loads((new / "manifest.json").read_text())
    differ = 0
    for case in a:
        x, y = a[case], b.get(case)
        if y is None:
            print(f"{case}: missing in {new}")
            differ += 1
            continue
        for key in ("exit", "last_line", "stdout"):
            if _line(x.get(key)) != _line(y.get(key)):
                print(f"{case}: {key} differs:\n  old: {x.get(key)!r}\n  new: {y.get(key)!r}"[:2000])
                differ += 1
        for f in sorted(set(x["files"]) | set(y["files"])):
            if x["files"].get(f) != y["files"].get(f):
                print(f"{case}: {f} differs" + ("" if f in x["files"] and f in y["files"] else " (only in one)"))
                differ += 1
    n_files = sum(len(c["files"]) for c in a.values())
    print(f"{len(a)} cases, {n_files} files: {differ} differences")
    return 1 if differ else 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dirs", nargs="+", type=Path)
    p.add_argument("--compare", action="store_true")
    a = p.parse_args()
    if a.compare:
        sys.exit(compare(*a.dirs))
    record(a.dirs[0].resolve())


if __name__ == "__main__":
    main()
