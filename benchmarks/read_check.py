"""What checking every scan on read costs: the sha256 checksum and the xxh3_64 digest (store
schema 2) side by side, and reading unchecked.

Stores of the real KITTI sample are built (one per ``--configs`` preset, in a subprocess), and two
of a simulated drive of ``--sim-frames`` scans (the sample's sequences of 10 scans are too short to
time prediction per window: starting its DataLoader workers dominates), unless ``--store`` names
them. They are schema-2 stores, holding both: the same store is read checking its digests (what
``StoredSequence.scan`` does), checking its sha256 checksums instead (what it does in a schema-1
store), and unchecked (``scan(check=False)``). Each figure is a median over ``--repeats`` runs
that take the three in turn, each run starting with another:

1. reading + sampling every scan of a store (the ``--model`` preset's sampler), per scan, from a
   freshly opened store each run (so each sequence's one-time content-fingerprint check counts,
   which weighs on the sample's 10-scan sequences); and each check alone: comparing a row already
   read with its checksum or its digest, per scan, and the content-fingerprint check, per sequence;
2. training (``--model`` preset, ``--steps`` steps, 1 DataLoader worker, no validation): seconds
   per window, the median of the logged rates after 2 warm-up steps; a check's share: W x the
   check alone per scan / unchecked seconds per window, as each window reads W scans;
3. ``run_predict`` of every sequence (a 1-step checkpoint of the ``--model`` preset: prediction
   costs the same whatever the weights): (read + inference) seconds per window; a check's share:
   scans x the check alone per scan / windows / unchecked seconds per window.

The load average (the machine may be shared) is recorded before and after each store.

Usage: ``python benchmarks/read_check.py [--configs fast paper] [--model cpu] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def simulated_stores(work: Path, frames: int, seed: int) -> list[str]:
    """A simulated drive (seq 20) preprocessed with the ``sim`` preset and with the same preset
    padded to the ``paper`` preset's P_max of 80,000 rows (its scans hold fewer points: the rows
    to check are the paper preset's, the rows to decode mostly zeros, so the check weighs most)."""
    import yaml

    from hapose.config import PRESET_DIR

    kitti = work / "sim"
    if not (kitti / "sequences" / "20").is_dir():
        subprocess.run([sys.executable, "-m", "hapose.cli.app", "simulate", str(kitti), "--sequences", "20",
                        "--frames", str(frames), "--seed", str(seed), "--quiet"], check=True, stdout=subprocess.DEVNULL)
    padded = yaml.safe_load((PRESET_DIR / "sim.yaml").read_text())
    padded["preprocess"]["padding"]["max_points"] = 80_000
    (work / "sim-p80000.yaml").write_text(yaml.safe_dump(padded))
    return [build_store(str(kitti), "sim", "20", work),
            build_store(str(kitti), str(work / "sim-p80000.yaml"), "20", work, name="sim-p80000")]


def build_store(kitti: str, config: str, sequences: str, work: Path, name: str | None = None) -> str:
    store = work / f"{name or config}.zarr"
    if not (store / "zarr.json").is_file():
        # In a process of its own, so this one is not left busy (see benchmarks/train.py).
        subprocess.run([sys.executable, "-m", "hapose.cli.app", "preprocess", kitti, str(store), "--config", config,
                        "--sequences", sequences, "--workers", "2", "--quiet"], check=True, stdout=subprocess.DEVNULL)
    return str(store)


#: How a run reads the scans: checking the digest (schema 2's read), the sha256 checksum (schema
#: 1's read), or nothing.
MODES = ("digest", "sha256", "plain")


class reading:
    """Within the block, ``StoredSequence.scan`` checks as ``mode`` says (DataLoader workers fork
    from this process and inherit it)."""

    def __init__(self, mode: str):
        self.mode = mode

    def __enter__(self):
        from hapose.store import StoredSequence

        self.scan, self.checks = StoredSequence.scan, StoredSequence.read_checks
        if self.mode == "plain":
            StoredSequence.scan = lambda seq, index, *, check=True, scan=self.scan: scan(seq, index, check=False)
        elif self.mode == "sha256":
            StoredSequence.read_checks = property(lambda seq: ("checksums",))

    def __exit__(self, *exc):
        from hapose.store import StoredSequence

        StoredSequence.scan, StoredSequence.read_checks = self.scan, self.checks


def read_all(store: str, sampler) -> tuple[float, int]:
    """Seconds to read and sample every scan of every complete sequence, and the scans read."""
    import numpy as np

    from hapose.store import PoseStore

    t = time.perf_counter()
    ps = PoseStore(store)
    n = 0
    for name in ps.complete_sequences:
        seq = ps.sequence(name)
        for i in np.flatnonzero(seq.array("scan_ok")):
            sampler.sample_rows([seq.scan(int(i))], np.random.default_rng([0, int(i)]))
            n += 1
    return time.perf_counter() - t, n


def check_costs(store: str, repeats: int) -> tuple[dict[str, float], float]:
    """Each check alone: seconds per scan of comparing a row read with its sha256 checksum and
    with its digest (steady state, the two in turn), and seconds per sequence of the one-time
    content-fingerprint check (per process that opens it)."""
    from hapose.store import PoseStore

    per_scan: dict[str, list[float]] = {"sha256": [], "digest": []}
    per_seq = []
    arrays = {"sha256": ("checksums",), "digest": ("digests",)}
    for r in range(repeats):
        ps = PoseStore(store)
        total = dict.fromkeys(per_scan, 0.0)
        n = 0
        for name in ps.complete_sequences:
            seq = ps.sequence(name)
            _ = seq._counts
            t = time.perf_counter()
            _ = seq._content
            per_seq.append(time.perf_counter() - t)
            rows = [seq.read_row(i) for i in range(seq.num_scans)]
            for kind in (("sha256", "digest") if r % 2 == 0 else ("digest", "sha256")):
                t = time.perf_counter()
                for i, row in enumerate(rows):
                    seq.check_scan(i, row, checks=arrays[kind])
                total[kind] += time.perf_counter() - t
            n += len(rows)
        for kind in per_scan:
            per_scan[kind].append(total[kind] / n)
    return {k: statistics.median(v) for k, v in per_scan.items()}, statistics.median(per_seq)


def hash_rates(max_points: int, repeats: int = 50) -> dict[str, float]:
    """GB/s of sha256 and xxh3_64 over one padded row of ``max_points`` x 7 float32 (in cache)."""
    import hashlib

    import numpy as np
    import xxhash

    row = np.random.default_rng(0).normal(size=(max_points, 7)).astype("<f4")
    rates = {}
    for name, fn in (("sha256", hashlib.sha256), ("xxh3_64", xxhash.xxh3_64)):
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            fn(row).digest()
            times.append(time.perf_counter() - t)
        rates[name] = row.nbytes / statistics.median(times) / 1e9
    return rates


def train_seconds_per_window(store: str, model: str, steps: int) -> float:
    from hapose.pipelines.train import load_run_config, run_train

    cfg = load_run_config(model, overrides={"train": {
        "steps": steps, "log_every": 1, "val_every": 10**9, "checkpoint_every": 10**9, "num_workers": 1,
        "val_sequences": [], "device": "cpu"}})
    run = Path(tempfile.mkdtemp(prefix="hapose-bench-train-"))
    run_train(store, run, cfg, progress=False)
    rates = [json.loads(line)["windows_per_s"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    return 1.0 / statistics.median(rates[2:] or rates)


def predict_seconds_per_window(store: str, checkpoint: Path, out: Path) -> float:
    from hapose.pipelines.predict import PredictConfig, run_predict

    # the checkpoint is of the first store's preprocessing: what prediction costs does not depend on it
    report = run_predict(store, checkpoint, out, config=PredictConfig(device="cpu"), progress=False,
                         allow_config_mismatch=True)
    windows = sum(s["windows"] for s in report.sequences.values())
    return sum(s["read_seconds"] + s["inference_seconds"] for s in report.sequences.values()) / windows


def side_by_side(measure, repeats: int) -> dict[str, float]:
    """Medians of ``measure()`` in each of :data:`MODES`, taken in turn, each run starting with
    the next mode."""
    got: dict[str, list[float]] = {m: [] for m in MODES}
    for r in range(repeats):
        for mode in MODES[r % len(MODES):] + MODES[: r % len(MODES)]:
            with reading(mode):
                got[mode].append(measure())
    return {m: statistics.median(v) for m, v in got.items()}


def load_average() -> float:
    """The 1-minute load average (the machine is shared)."""
    return round(os.getloadavg()[0], 2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=["fast", "paper"], help="preprocessing presets of the stores")
    ap.add_argument("--store", nargs="+", help="existing stores instead of --configs")
    ap.add_argument("--sequences", default="00,03,05,07")
    ap.add_argument("--sim-frames", type=int, default=300, help="frames of the simulated drive (0: none)")
    ap.add_argument("--model", default="cpu", help="training preset whose sampler, network and window are used")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--work", type=Path, help="keep the stores and outputs here")
    ap.add_argument(
        "--kitti", default=os.environ.get("HAPOSE_KITTI_SAMPLE", str(ROOT.parent / "shared" / "kitti"))
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()

    from hapose.model import ScanSampler
    from hapose.pipelines.train import load_run_config, run_train
    from hapose.store import PoseStore

    work = args.work or Path(tempfile.mkdtemp(prefix="hapose-bench-read-check-"))
    work.mkdir(parents=True, exist_ok=True)
    stores = args.store or [build_store(args.kitti, c, args.sequences, work) for c in args.configs]
    if args.sim_frames and not args.store:
        stores += simulated_stores(work, args.sim_frames, seed=7)
    run_cfg = load_run_config(args.model)
    sampler = ScanSampler(run_cfg.model)
    W = run_cfg.model.window

    # A checkpoint of the model preset (1 step): what prediction costs does not depend on weights.
    ckpt_run = work / "ckpt-run"
    if not (ckpt_run / "checkpoints" / "last.pt").is_file():
        cfg = load_run_config(args.model, overrides={"train": {"steps": 1, "num_workers": 0, "val_sequences": [],
                                                               "device": "cpu"}})
        run_train(stores[0], ckpt_run, cfg, progress=False)
    checkpoint = ckpt_run / "checkpoints" / "last.pt"

    results = []
    runs = max(3, args.repeats // 2)
    for k, store in enumerate(stores):
        ps = PoseStore(store)
        if ps.schema_version < 2:
            raise SystemExit(f"{store} has store schema {ps.schema_version}: no digests to compare; build it anew")
        P = ps.config.padding.max_points
        load_before = load_average()
        n = read_all(store, sampler)[1]  # warms the page cache
        read = side_by_side(lambda s=store: read_all(s, sampler)[0], args.repeats)
        check_scan, check_seq = check_costs(store, args.repeats)
        train = side_by_side(lambda s=store: train_seconds_per_window(s, args.model, args.steps), runs)
        outs = (work / f"pred-{k}-{j}" for j in range(10**6))
        predict = side_by_side(lambda s=store, outs=outs: predict_seconds_per_window(s, checkpoint, next(outs)), runs)
        run_json = json.loads((work / f"pred-{k}-0" / "run.json").read_text())
        windows = sum(s["windows"] for s in run_json["sequences"].values())
        results.append({
            "store": store, "max_points": P, "scans": n, "model": args.model, "window": W,
            "read_ms_per_scan": {m: 1e3 * t / n for m, t in read.items()},
            "check_ms_per_scan": {m: 1e3 * t for m, t in check_scan.items()},
            "fingerprint_ms_per_sequence": 1e3 * check_seq,
            "hash_gb_per_s": hash_rates(P),
            "train_s_per_window": train,
            "train_check_share": {m: W * t / train["plain"] for m, t in check_scan.items()},
            "predict_s_per_window": predict,
            "predict_windows": windows,
            "predict_check_share": {m: n * t / windows / predict["plain"] for m, t in check_scan.items()},
            "load_average": {"before": load_before, "after": load_average()},
        })
        if args.json:  # after each store: a long run that stops keeps what it measured
            args.json.write_text(json.dumps(results, indent=2))

    print(f"check on read, sha256 against the xxh3_64 digest: medians of {args.repeats} runs (train and predict: "
          f"{runs}), model preset {args.model} (W = {W})")
    print(f"  {'store':<11}{'P_max':>6} {'read+sample ms/scan':>24} {'check alone ms/scan':>20} {'train s/window':>24} "
          f"{'train share':>14} {'predict s/window':>26} {'predict share':>14} {'load':>10}")
    print(f"  {'':<11}{'':>6} {'digest':>8}{'sha256':>8}{'plain':>8} {'digest':>9}{'sha256':>9}{'ms/seq':>8} "
          f"{'digest':>8}{'sha256':>8}{'plain':>8} {'digest':>7}{'sha256':>7} {'digest':>8}{'sha256':>8}{'plain':>8} "
          f"{'digest':>7}{'sha256':>7} {'':>10}")
    for r in results:
        rd, ck, tr, pr = r["read_ms_per_scan"], r["check_ms_per_scan"], r["train_s_per_window"], r[
            "predict_s_per_window"]
        ts, ps_ = r["train_check_share"], r["predict_check_share"]
        la = r["load_average"]
        print(f"  {Path(r['store']).stem:<11}{r['max_points']:>6} {rd['digest']:>8.2f}{rd['sha256']:>8.2f}"
              f"{rd['plain']:>8.2f} {ck['digest']:>9.3f}{ck['sha256']:>9.3f}{r['fingerprint_ms_per_sequence']:>8.1f} "
              f"{tr['digest']:>8.3f}{tr['sha256']:>8.3f}{tr['plain']:>8.3f} {100 * ts['digest']:>6.2f}%"
              f"{100 * ts['sha256']:>6.1f}% {pr['digest']:>8.4f}{pr['sha256']:>8.4f}{pr['plain']:>8.4f} "
              f"{100 * ps_['digest']:>6.2f}%{100 * ps_['sha256']:>6.1f}% {la['before']:>4.1f}-{la['after']:<4.1f}")
    print("  check alone: a row read compared with its digest or its checksum; ms/seq: the content-fingerprint check,")
    print("  once per sequence and process. share: the check alone over the unchecked time per window (train: W scans")
    print("  a window; predict: each scan once). load: the 1-minute load average before and after the store's runs")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
