"""The plain-zarr reading example of docs/store.md runs against a real store."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from hapose.preprocess import PreprocessConfig, ScanResult
from hapose.store import SequenceMeta, StoreWriter, write_shard
from hapose.store.schema import READ_SCHEMAS, SCHEMA_VERSION, scan_checksum, scan_digest, shard_bounds

DOC = Path(__file__).resolve().parents[2] / "docs" / "store.md"


def _example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1, "docs/store.md should hold exactly one python example"
    return blocks[0]


def _store(tmp_path: Path) -> Path:
    cfg = PreprocessConfig.model_validate(
        {"padding": {"max_points": 8}, "ground": {"keep_points": 4}, "store": {"scans_per_shard": 2}})
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 0, 3] = [0.0, 0.86, 1.72]
    meta = SequenceMeta(name="07", frame_ids=np.arange(3), timestamps=np.arange(3) * 0.1,
                        T_cam0_velo=np.eye(4), poses_velo=poses, source_fingerprint="sha256:x")
    w = StoreWriter(tmp_path / "store.zarr", cfg)
    rng = np.random.default_rng(0)
    for k in w.plan_sequence(meta):
        start, stop = shard_bounds(k, 3, 2)
        results = [
            ScanResult(points=np.pad(rng.normal(size=(5, 7)).astype(np.float32), ((0, 3), (0, 0))),
                       num_points=5, ground_plane=np.zeros(4),
                       ground_points=np.pad(rng.normal(size=(3, 7)).astype(np.float32), ((0, 1), (0, 0))),
                       ground_num_points=3)
            for _ in range(start, stop)
        ]
        write_shard(str(tmp_path / "store.zarr"), "07", k, 2, 3, results)
    w.finish_sequence("07")
    return tmp_path / "store.zarr"


def test_reading_example_runs(tmp_path, capsys):
    store = _store(tmp_path)
    code = _example().replace('STORE = "store.zarr"', f'STORE = "{store}"')
    exec(compile(code, str(DOC), "exec"), {})
    out = capsys.readouterr().out
    assert "07 (3, 8, 7) ['x', 'y', 'z', 'nx', 'ny', 'nz', 'reflectance'] first scan: (5, 3)" in out
    assert "GT travel over the first frame: 0.86 m" in out
    assert "  ground kept for ICP: (3, 7)" in out


def test_documented_checksum_recipe_matches(tmp_path):
    import hashlib

    pts = np.random.default_rng(1).normal(size=(8, 7)).astype(np.float32)
    doc = hashlib.sha256(pts.astype("<f4").tobytes() + np.int32(5).astype("<i4").tobytes()).digest()
    assert bytes(scan_checksum(pts, 5)) == doc


def test_documented_digest_recipe_matches():
    import xxhash

    pts = np.random.default_rng(2).normal(size=(8, 7)).astype(np.float32)
    data = pts.astype("<f4").tobytes() + np.int32(5).astype("<i4").tobytes()
    assert bytes(scan_digest(pts, 5)) == xxhash.xxh3_64(data).digest()


def _table(heading: str) -> list[list[str]]:
    """The rows (cells, first column unquoted) of the first table under a heading of docs/store.md."""
    lines = DOC.read_text().split(f"\n{heading}\n", 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    rows = lines[start + 2: end]  # past the header and its rule
    return [[c.strip().strip("`") for c in row.strip("|").split("|")] for row in rows]


def test_the_documented_schema_is_the_one_written(tmp_path):
    import zarr

    assert DOC.read_text().splitlines()[0] == f"# The hapose store (schema version {SCHEMA_VERSION})"
    assert [int(r[0]) for r in _table("### Schema versions")] == sorted(READ_SCHEMAS, reverse=True)
    documented = {r[0]: (r[1], r[2]) for r in _table("## One group per sequence (`\"00\"`, `\"07\"`, ...)")}
    root = zarr.open_group(str(_store(tmp_path)), mode="r")
    assert root.attrs["hapose"]["schema_version"] == SCHEMA_VERSION
    written = {name: arr for name, arr in root["07"].arrays()}
    assert set(documented) == set(written)
    for name, arr in written.items():
        assert documented[name][1] == str(arr.dtype), name
        assert len([d for d in documented[name][0].strip("()").split(",") if d.strip()]) == arr.ndim, name
