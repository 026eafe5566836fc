"""Training throughput and peak memory of the ``cpu`` and ``paper`` presets.

Each preset runs in its own process (so peak memory is its own) for a few steps on a store of the
real KITTI sample (preprocessed with the ``fast`` preset unless ``--store`` is given). Windows/s is
the median over the steps after two warm-up steps (M: points a scan encodes; R: the points of its
denser cross-scan reference, 0 for none); peak memory is the process's maximum RSS on CPU and
``torch.cuda.max_memory_allocated`` on CUDA.

Usage: ``python benchmarks/train.py [--presets cpu cpu-paper paper] [--steps 8] [--device cpu|cuda] [--store S]
[--nproc 1 2] [--repeats 3]``

``--presets cpu cpu-paper`` gives the cost of the ``cpu`` preset's extensions (cross-scan edges,
mean pooling, incremental decoder) side by side. A preset may also be given as ``PRESET:FILE.yaml``,
the preset with that file's ``model`` and ``train`` options over it.

``--nproc 1 2`` trains each preset in 1 and in 2 processes (torchrun on this machine, DDP, the
preset's batch split between them, each process given its share of the cores as ``hapose train
--nproc`` gives it) and prints the speed-up of each against 1 process. ``--repeats R`` runs every
case R times, interleaved (so that the machine's load falls on all of them alike), and reports the
median over the repeats; peak memory is then rank 0's.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def worker(store: str, preset: str, steps: int, device: str, out: str) -> None:
    import torch
    import yaml

    from hapose.pipelines.train import load_run_config, run_train

    name, _, variant = preset.partition(":")
    extra = yaml.safe_load(Path(variant).read_text()) if variant else {}
    bench = {"steps": steps, "log_every": 1, "val_every": 10**9, "checkpoint_every": 10**9, "num_workers": 1,
             "device": device}
    cfg = load_run_config(
        name, overrides={"model": extra.get("model", {}), "train": {**extra.get("train", {}), **bench}}
    )
    run = Path(tempfile.mkdtemp(prefix=f"hapose-train-{name}-"))
    if device == "cuda":
        torch.cuda.reset_peak_memory_stats()
    if run_train(store, run, cfg, progress=False).rank:
        return  # under torchrun: rank 0 logs the rate of all processes
    rates = [json.loads(line)["windows_per_s"] for line in (run / "metrics.jsonl").read_text().splitlines()]
    peak = (
        torch.cuda.max_memory_allocated()
        if device == "cuda"
        else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    )
    Path(out).write_text(
        json.dumps(
            {
                "preset": preset,
                "device": device,
                "batch_size": cfg.train.batch_size,
                "window": cfg.model.window,
                "num_points": cfg.model.sampling.num_points,
                "reference_points": cfg.model.reference_points,
                "steps": steps,
                "windows_per_s": statistics.median(rates[2:] or rates),
                "seconds_per_step": cfg.train.batch_size / statistics.median(rates[2:] or rates),
                "peak_bytes": peak,
                "parameters": sum(
                    p.numel()
                    for p in __import__("hapose.model", fromlist=["HAPoseNet"]).HAPoseNet(cfg.model).parameters()
                ),
            }
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["cpu", "cpu-paper", "paper"])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--store")
    ap.add_argument(
        "--kitti",
        default=os.environ.get("HAPOSE_KITTI_SAMPLE", str(Path(__file__).resolve().parents[1] / "../shared/kitti")),
    )
    ap.add_argument("--nproc", type=int, nargs="+", default=[1], help="processes per run, e.g. 1 2")
    ap.add_argument("--repeats", type=int, default=1, help="runs of every case; the median is reported")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--_worker", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._worker:
        worker(args.store, args._worker[0], args.steps, args.device, args._worker[1])
        return
    store = args.store
    if store is None:
        # In a process of its own: preprocessing in this one left it busy enough to halve the
        # training rate measured afterwards (5.5 against 11.0 windows/s on the same data).
        store = str(Path(tempfile.mkdtemp(prefix="hapose-bench-store-")) / "store.zarr")
        subprocess.run(
            [
                sys.executable,
                "-m",
                "hapose.cli.app",
                "preprocess",
                args.kitti,
                store,
                "--config",
                "fast",
                "--workers",
                "2",
                "--quiet",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    from hapose.pipelines.train.distributed import threads_per_process

    runs: dict[tuple[str, int], list[dict]] = {}
    for _ in range(args.repeats):
        for preset in args.presets:
            for nproc in args.nproc:
                out = tempfile.mktemp(suffix=".json")
                env = dict(os.environ)
                launch = [sys.executable]
                if nproc > 1:
                    launch += ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc)]
                    env.setdefault("OMP_NUM_THREADS", str(threads_per_process(nproc)))
                worker_args = ["--store", store, "--steps", str(args.steps), "--device", args.device]
                subprocess.run([*launch, __file__, *worker_args, "--_worker", preset, out], check=True, env=env)
                runs.setdefault((preset, nproc), []).append({**json.loads(Path(out).read_text()), "nproc": nproc})
    results = []
    for repeats in runs.values():
        rate = statistics.median(r["windows_per_s"] for r in repeats)
        results.append({**repeats[0], "windows_per_s": rate, "seconds_per_step": repeats[0]["batch_size"] / rate,
                        "peak_bytes": max(r["peak_bytes"] for r in repeats),
                        "repeats": [r["windows_per_s"] for r in repeats]})
    single = {r["preset"]: r["windows_per_s"] for r in results if r["nproc"] == 1}
    print(
        f"training benchmark on {args.device}, {args.steps} steps per run (median after 2 warm-up steps), "
        f"median of {args.repeats} run(s) per case"
    )
    width = max(7, *(len(r["preset"]) + 1 for r in results))
    print(
        f"  {'preset':<{width}}{'procs':>6}{'batch':>6}{'W':>4}{'M':>6}{'R':>6}{'params':>10}"
        f"{'windows/s':>11}{'s/step':>8}{'vs 1':>7}{'peak mem':>11}"
    )
    for r in results:
        ratio = f"{r['windows_per_s'] / single[r['preset']]:.2f}x" if r["preset"] in single else "-"
        print(
            f"  {r['preset']:<{width}}{r['nproc']:>6}{r['batch_size']:>6}{r['window']:>4}{r['num_points']:>6}"
            f"{r['reference_points']:>6}{r['parameters']:>10,}"
            f"{r['windows_per_s']:>11.2f}{r['seconds_per_step']:>8.2f}{ratio:>7}{r['peak_bytes'] / 2**30:>9.2f} GiB"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
