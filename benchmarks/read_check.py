"""What checking every scan against its stored checksum on read costs, side by side with reading
unchecked.

Stores of the real KITTI sample are built (one per ``--configs`` preset, in a subprocess), and two
of a simulated drive of ``--sim-frames`` scans (the sample's sequences of 10 scans are too short to
time prediction per window: starting its DataLoader workers dominates), unless ``--store`` names
them. Then, each figure a median over ``--repeats`` runs that alternate checked
and unchecked (``StoredSequence.scan(check=False)``):

1. reading + sampling every scan of a store (the ``--model`` preset's sampler), per scan, from a
   freshly opened store each run (so each sequence's one-time content-fingerprint check counts,
   which weighs on the sample's 10-scan sequences); and the check alone: comparing a row already
   read with its checksum, per scan, and the content-fingerprint check, per sequence;
2. training (``--model`` preset, ``--steps`` steps, 1 DataLoader worker, no validation): seconds
   per window, the median of the logged rates after 2 warm-up steps; the check's share: W x the
   check alone per scan / unchecked seconds per window, as each window reads W scans;
3. ``run_predict`` of every sequence (a 1-step checkpoint of the ``--model`` preset: prediction
   costs the same whatever the weights): (read + inference) seconds per window; the check's
   share: scans x the check alone per scan / windows / unchecked seconds per window.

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


class unchecked:
    """Within the block, ``StoredSequence.scan`` skips the checksum (DataLoader workers fork
    from this process and inherit it)."""

    def __enter__(self):
        from hapose.store.reader import StoredSequence

        self.original = StoredSequence.scan
        StoredSequence.scan = lambda seq, index, *, check=True: self.original(seq, index, check=False)

    def __exit__(self, *exc):
        from hapose.store.reader import StoredSequence

        StoredSequence.scan = self.original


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


def check_costs(store: str, repeats: int) -> tuple[float, float]:
    """The check alone: seconds per scan of comparing a row read with its checksum (steady state),
    and seconds per sequence of the one-time content-fingerprint check (per process that opens it)."""
    from hapose.store import PoseStore

    per_scan, per_seq = [], []
    for _ in range(repeats):
        ps = PoseStore(store)
        total = n = 0.0
        for name in ps.complete_sequences:
            seq = ps.sequence(name)
            _ = seq._counts
            t = time.perf_counter()
            _ = seq._content
            per_seq.append(time.perf_counter() - t)
            rows = [seq.read_row(i) for i in range(seq.num_scans)]
            t = time.perf_counter()
            for i, row in enumerate(rows):
                seq.check_scan(i, row)
            total += time.perf_counter() - t
            n += len(rows)
        per_scan.append(total / n)
    return statistics.median(per_scan), statistics.median(per_seq)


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

    report = run_predict(store, checkpoint, out, config=PredictConfig(device="cpu"), progress=False)
    windows = sum(s["windows"] for s in report.sequences.values())
    return sum(s["read_seconds"] + s["inference_seconds"] for s in report.sequences.values()) / windows


def side_by_side(measure, repeats: int) -> tuple[float, float]:
    """Medians of ``measure()`` checked and unchecked, alternating which goes first."""
    checked, plain = [], []
    for r in range(repeats):
        for mode in ((True, False) if r % 2 == 0 else (False, True)):
            if mode:
                checked.append(measure())
            else:
                with unchecked():
                    plain.append(measure())
    return statistics.median(checked), statistics.median(plain)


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
    for k, store in enumerate(stores):
        ps = PoseStore(store)
        P = ps.config.padding.max_points
        n = read_all(store, sampler)[1]  # warms the page cache
        checked, plain = side_by_side(lambda s=store: read_all(s, sampler)[0], args.repeats)
        per_scan_c, per_scan_u = checked / n, plain / n
        check_scan, check_seq = check_costs(store, args.repeats)
        t_c, t_u = side_by_side(lambda s=store: train_seconds_per_window(s, args.model, args.steps),
                                max(3, args.repeats // 2))
        outs = (work / f"pred-{k}-{j}" for j in range(10**6))
        p_c, p_u = side_by_side(
            lambda s=store, outs=outs: predict_seconds_per_window(s, checkpoint, next(outs)),
            max(3, args.repeats // 2))
        run_json = json.loads((work / f"pred-{k}-0" / "run.json").read_text())
        windows = sum(s["windows"] for s in run_json["sequences"].values())
        results.append({
            "store": store, "max_points": P, "scans": n, "model": args.model, "window": W,
            "read_ms_per_scan": {"checked": 1e3 * per_scan_c, "unchecked": 1e3 * per_scan_u},
            "check_ms_per_scan": 1e3 * check_scan, "fingerprint_ms_per_sequence": 1e3 * check_seq,
            "train_s_per_window": {"checked": t_c, "unchecked": t_u},
            "train_check_share": W * check_scan / t_u,
            "predict_s_per_window": {"checked": p_c, "unchecked": p_u},
            "predict_windows": windows,
            "predict_check_share": n * check_scan / windows / p_u,
        })

    print(f"checksum on read, medians of {args.repeats} runs (train and predict: {max(3, args.repeats // 2)}), "
          f"model preset {args.model} (W = {W})")
    print(f"  {'store':<11}{'P_max':>6} {'read+sample ms/scan':>24} {'check alone':>19} {'train s/window':>24} "
          f"{'predict s/window':>26}")
    print(f"  {'':<11}{'':>6} {'checked':>9}{'plain':>8}{'+%':>7} {'ms/scan':>9}{'ms/seq':>9}  "
          f"{'checked':>8}{'plain':>8}{'share':>8}  {'checked':>8}{'plain':>8}{'share':>8}")
    for r in results:
        rd, tr, pr = r["read_ms_per_scan"], r["train_s_per_window"], r["predict_s_per_window"]
        print(f"  {Path(r['store']).stem:<11}{r['max_points']:>6} {rd['checked']:>9.2f}{rd['unchecked']:>8.2f}"
              f"{100 * (rd['checked'] / rd['unchecked'] - 1):>6.1f}% {r['check_ms_per_scan']:>9.3f}"
              f"{r['fingerprint_ms_per_sequence']:>9.2f}  {tr['checked']:>8.3f}{tr['unchecked']:>8.3f}"
              f"{100 * r['train_check_share']:>7.2f}%  {pr['checked']:>8.4f}{pr['unchecked']:>8.4f}"
              f"{100 * r['predict_check_share']:>7.2f}%")
    print("  check alone: a row read compared with its checksum; ms/seq: the content-fingerprint check, once per")
    print("  sequence and process. share: the check alone over the unchecked time per window (train: W scans a")
    print("  window; predict: each scan once)")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
