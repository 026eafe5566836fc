"""Preprocessing throughput on the real KITTI sample (41 scans of ../shared/kitti).

Measures, side by side in one run, repeated (medians over the repeats, pairs interleaved):

* ``baseline``: what a user would otherwise write: a serial loop over pykitti scans calling the
  same Open3D steps and ``np.save`` per scan (Open3D free to use every core, as by default);
* ``compute``: the same steps on one thread with no IO at all: the per-scan compute cost a dask
  worker pays, the yardstick for overhead;
* ``hapose-1`` / ``hapose-2``: ``run_preprocess`` with 1 and 2 dask workers (cluster already up;
  its start-up time is reported on its own), writing a fresh zarr store each time;
* normals methods, when the config's ``normals.method`` is not today's ``open3d``: every scan
  preprocessed with both (``preprocess_scan``, one thread, scans already in memory, which goes
  first alternating), whole-scan and normals times, and the angles between the two's normals.

Usage: ``python benchmarks/preprocess.py [--kitti ../shared/kitti] [--config paper] [--repeats 3]
[--methods-only] [--method open3d-zorder]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

KITTI_00_10_SCANS = 23_201  # sequences 00-10 of KITTI odometry


def baseline_loop(root: Path, names: list[str], cfg, out_dir: Path) -> int:
    import pykitti

    from hapose.preprocess import preprocess_scan

    n = 0
    for name in names:
        drive = pykitti.odometry(str(root), name)
        for i, scan in enumerate(drive.velo):
            r = preprocess_scan(scan, i, cfg)
            np.save(out_dir / f"{name}_{i:06d}.npy", r.points[: r.num_points])
            n += 1
    return n


def compute_only(seqs, cfg) -> tuple[int, dict[str, float]]:
    import open3d as o3d

    from hapose.preprocess import STEPS, preprocess_scan

    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    steps = dict.fromkeys(STEPS, 0.0)
    n = 0
    try:
        for seq in seqs:
            for i in range(len(seq)):
                r = preprocess_scan(seq.load_scan(i), int(seq.frame_ids[i]), cfg)
                for k, v in r.seconds.items():
                    steps[k] += v
                n += 1
    finally:
        o3d.utility.set_max_threads(threads)
    return n, steps


def angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N,)`` degrees between rows of two ``(N, 3)`` normals, a flip counting 180; atan2 rather
    than arccos, which reads 0.02 deg between two equal float32 unit vectors."""
    a, b = a.astype(np.float64), b.astype(np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.sum(a * b, axis=1)))


def compare_methods(seqs, cfg, repeats: int) -> dict | None:
    """Today's normals method (``open3d``) against ``cfg``'s, side by side on one thread.

    Returns:
        ms per scan (per-scan means, median over the repeats) of each, the speed-ups, the angles
        between their normals (first repeat, every valid point) and the KITTI 00-10 extrapolation;
        ``None`` when ``cfg`` uses ``open3d`` itself.
    """
    import open3d as o3d

    from hapose.preprocess import preprocess_scan

    method = cfg.normals.method
    if method == "open3d":
        return None
    configs = {"open3d": cfg.model_copy(update={"normals": cfg.normals.model_copy(update={"method": "open3d"})}),
               method: cfg}
    names = list(configs)
    scans = [(seq.load_scan(i), int(seq.frame_ids[i])) for seq in seqs for i in range(len(seq))]
    per_scan: dict[str, dict[str, list[float]]] = {m: {"whole": [], "whole_cpu": [], "normals": []} for m in names}
    angles, identical = [], []
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        for m in names:  # warm-up
            preprocess_scan(*scans[0], configs[m])
        for rep in range(repeats):
            sums = {m: dict.fromkeys(per_scan[m], 0.0) for m in names}
            for j, (raw, frame) in enumerate(scans):
                results = {}
                for m in names if (j + rep) % 2 == 0 else names[::-1]:
                    wall, cpu = time.perf_counter(), time.thread_time()
                    r = preprocess_scan(raw, frame, configs[m])
                    sums[m]["whole_cpu"] += time.thread_time() - cpu
                    sums[m]["whole"] += time.perf_counter() - wall
                    sums[m]["normals"] += r.seconds["normals"]
                    results[m] = r
                if rep == 0:
                    a, b = results["open3d"], results[method]
                    assert a.num_points == b.num_points and np.array_equal(a.points[:, :3], b.points[:, :3])
                    na, nb = a.points[: a.num_points, 3:6], b.points[: b.num_points, 3:6]
                    angles.append(angles_deg(na, nb))
                    identical.append((na == nb).all(axis=1))
            for m in names:
                for k, v in sums[m].items():
                    per_scan[m][k].append(v / len(scans))
    finally:
        o3d.utility.set_max_threads(threads)
    ang, same = np.concatenate(angles), np.concatenate(identical)
    ms = {m: {k: statistics.median(v) * 1000 for k, v in per_scan[m].items()} for m in names}
    return {
        "reference": "open3d",
        "method": method,
        "scans": len(scans),
        "repeats": repeats,
        "ms_per_scan": ms,
        "speedup": {k: ms["open3d"][k] / ms[method][k] for k in ms[method]},
        "angle_deg": {
            "points": int(len(ang)),
            "median": float(np.median(ang)),
            "p99": float(np.percentile(ang, 99)),
            "max": float(ang.max()),
            "within_2_deg": float(np.mean(ang <= 2.0)),
            "bit_identical": float(np.mean(same)),
        },
        # 16 one-thread workers on 16 cores scaling linearly, compute only (no reading, writing or
        # dask overhead: the hapose-1 vs compute figure measures that)
        "kitti_00_10_16_cores_minutes": {m: KITTI_00_10_SCANS * ms[m]["whole"] / 1000 / 16 / 60 for m in names},
    }


def print_methods(f: dict) -> None:
    print(f"  normals methods, {f['scans']} scans on one thread, median of {f['repeats']} runs (ms/scan):")
    for m, v in f["ms_per_scan"].items():
        print(f"    {m:<14} whole {v['whole']:6.1f} (cpu {v['whole_cpu']:6.1f})   normals {v['normals']:6.1f}")
    s = f["speedup"]
    print(
        f"    {f['method']} vs open3d: whole {s['whole']:.2f}x (cpu {s['whole_cpu']:.2f}x), "
        f"normals {s['normals']:.2f}x   (target: whole >= 2x)"
    )
    a = f["angle_deg"]
    print(
        f"    angle to open3d's normals ({a['points']} points): median {a['median']:.3g} deg, "
        f"p99 {a['p99']:.3g}, max {a['max']:.3g}; within 2 deg {a['within_2_deg'] * 100:.2f} % "
        f"(target >= 99 %), bit-identical {a['bit_identical'] * 100:.2f} %"
    )
    minutes = ", ".join(f"{m} {v:.1f} min" for m, v in f["kitti_00_10_16_cores_minutes"].items())
    print(f"    KITTI 00-10 ({KITTI_00_10_SCANS} scans) on 16 cores, compute only, linear scaling: {minutes}")


def dir_size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--kitti",
        type=Path,
        default=Path(os.environ.get("HAPOSE_KITTI_SAMPLE", Path(__file__).resolve().parents[1] / "../shared/kitti")),
    )
    ap.add_argument("--config", default="paper")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--methods-only", action="store_true", help="only the normals methods side by side")
    ap.add_argument("--method", help="normals.method instead of the config's (e.g. open3d-zorder with --config fast)")
    args = ap.parse_args()

    from hapose.datasets import open_kitti
    from hapose.pipelines.cluster import dask_client
    from hapose.pipelines.preprocess import run_preprocess
    from hapose.preprocess import load_preprocess_config

    cfg = load_preprocess_config(args.config)
    if args.method:
        normals = type(cfg.normals).model_validate({**cfg.normals.model_dump(), "method": args.method})
        cfg = cfg.model_copy(update={"normals": normals})
    seqs = open_kitti(args.kitti)
    if args.methods_only:
        methods = compare_methods(seqs, cfg, args.repeats)
        if methods is None:
            raise SystemExit(f"config '{args.config}' uses normals.method open3d: nothing to compare")
        print(f"preprocess benchmark, config '{args.config}'")
        print_methods(methods)
        if args.json:
            args.json.write_text(json.dumps({"config": args.config, "normals_methods": methods}, indent=2))
        return
    names = [s.name for s in seqs]
    scans = sum(len(s) for s in seqs)
    raw_bytes = sum(p.stat().st_size for s in seqs for p in s.scan_paths)
    work = Path(tempfile.mkdtemp(prefix="hapose-bench-"))
    times: dict[str, list[float]] = {k: [] for k in ("baseline", "compute", "hapose-1", "hapose-2")}
    startup: dict[int, float] = {}
    step_totals: list[dict[str, float]] = []
    store_bytes = 0
    try:
        clients = {}
        stack = []
        for w in (1, 2):
            t = time.perf_counter()
            cm = dask_client(workers=w)
            clients[w] = cm.__enter__()
            stack.append(cm)
            startup[w] = time.perf_counter() - t
        # Warm-up: the first Open3D calls in a process pay one-off initialisation.
        compute_only([seqs[0]], cfg)
        for w, client in clients.items():
            run_preprocess(
                args.kitti, work / f"warm{w}", config=cfg, sequences=names[:1], client=client, progress=False
            )
        for rep in range(args.repeats):
            out = work / f"npy{rep}"
            out.mkdir()
            t = time.perf_counter()
            n = baseline_loop(args.kitti, names, cfg, out)
            times["baseline"].append(time.perf_counter() - t)
            assert n == scans
            t = time.perf_counter()
            n, steps = compute_only(seqs, cfg)
            times["compute"].append(time.perf_counter() - t)
            step_totals.append(steps)
            for w, client in clients.items():
                loc = work / f"store{w}-{rep}"
                t = time.perf_counter()
                report = run_preprocess(args.kitti, loc, config=cfg, client=client, progress=False)
                times[f"hapose-{w}"].append(time.perf_counter() - t)
                assert report.scans_written == scans and report.workers == w
                if w == 2:
                    store_bytes = dir_size(loc)
                shutil.rmtree(loc)
            shutil.rmtree(out)
        for cm in reversed(stack):
            cm.__exit__(None, None, None)
    finally:
        shutil.rmtree(work, ignore_errors=True)

    med = {k: statistics.median(v) for k, v in times.items()}
    rate = {k: scans / v for k, v in med.items()}
    per_step = {k: statistics.median(s[k] for s in step_totals) / scans * 1000 for k in step_totals[0]}
    compute_per_scan = med["compute"] / scans
    overhead = med["hapose-1"] / med["compute"] - 1.0
    speedup = med["hapose-1"] / med["hapose-2"]
    efficiency = speedup / 2
    extrapolated = KITTI_00_10_SCANS * compute_per_scan * (1 + overhead) / (16 * efficiency)
    figures = {
        "config": args.config,
        "scans": scans,
        "repeats": args.repeats,
        "seconds_median": med,
        "scans_per_second": rate,
        "step_ms_per_scan": per_step,
        "compute_ms_per_scan": compute_per_scan * 1000,
        "cluster_startup_seconds": startup,
        "speedup_2_vs_1_workers": speedup,
        "overhead_vs_compute": overhead,
        "speedup_2_workers_vs_baseline": med["baseline"] / med["hapose-2"],
        "raw_bin_bytes": raw_bytes,
        "store_bytes": store_bytes,
        "store_vs_raw": store_bytes / raw_bytes,
        "extrapolated_kitti_00_10_16_cores_minutes": extrapolated / 60,
    }
    print(f"preprocess benchmark: {scans} real KITTI scans, config '{args.config}', median of {args.repeats} runs")
    for k in times:
        spread = f"{min(times[k]):.2f}-{max(times[k]):.2f}"
        print(f"  {k:<10} {med[k]:7.2f} s  ({spread})  {rate[k]:6.2f} scans/s")
    print("  per step (ms/scan, one thread): " + ", ".join(f"{k} {v:.1f}" for k, v in per_step.items()))
    print(f"  cluster start-up: 1 worker {startup[1]:.2f} s, 2 workers {startup[2]:.2f} s (not in the figures above)")
    print(f"  2 workers vs 1: {speedup:.2f}x   (target >= 1.8x)")
    print(f"  dask + zarr overhead, 1 worker vs compute alone: {overhead * 100:+.1f} %   (target <= 15 %)")
    print(f"  2 workers vs the serial pykitti + np.save loop: {figures['speedup_2_workers_vs_baseline']:.2f}x")
    print(
        f"  store {store_bytes / 2**20:.1f} MiB vs raw .bin "
        f"{raw_bytes / 2**20:.1f} MiB ({figures['store_vs_raw']:.2f}x)"
    )
    print(
        f"  extrapolated KITTI 00-10 ({KITTI_00_10_SCANS} scans) on 16 cores: "
        f"{figures['extrapolated_kitti_00_10_16_cores_minutes']:.1f} min "
        f"(compute {compute_per_scan * 1000:.0f} ms/scan, +{overhead * 100:.0f} % overhead, "
        f"{efficiency * 100:.0f} % parallel efficiency)"
    )
    figures["normals_methods"] = methods = compare_methods(seqs, cfg, args.repeats)
    if methods is not None:
        print_methods(methods)
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
