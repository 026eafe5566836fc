"""The classical baselines on the real KITTI sample: window APE and time per window, the seed
paper's comparison table and its alignment figure.

On the sequences of ``--kitti`` (default ../shared/kitti: 00, 03, 05, 07), each run through
``hapose baseline``'s pipeline and scored by ``hapose evaluate``'s (window protocol, W = 10):

1. ``kiss-icp`` with its defaults (hapose's KITTI vertical-angle fix, no deskewing);
2. ``open3d-multiway`` at the seed paper's voxel (``--voxel``, default 0.05 m: 75-180 s per
   window on one core; ``--workers`` processes share the pairs);
3. ``open3d-multiway`` over ``--tuned-voxels``; the best by pooled window translation APE
   (the paper's voxel included) is the tuned figure (tuned on the very sequences it is scored
   on: an optimistic figure).

Then ``hapose report`` over kiss-icp, the paper's and the tuned multiway (plus any
``--include`` evaluation, e.g. of ``hapose predict``) and ``hapose render`` of seq 07 frames 0-9.
Everything lands in ``--work`` (default: a temporary folder): ``report/report.{md,png}``,
``render_07_0-9.png``, the trajectories, run.json and evaluation JSON of every run.

Usage: ``python benchmarks/baselines.py [--sequences 00,03,05,07] [--voxel 0.05]
[--tuned-voxels 0.1 0.2 0.3 0.5 1.0] [--workers N] [--work DIR] [--json FILE]``.
Smoke: ``--sequences 07 --voxel 1.0 --tuned-voxels 1.0 0.7 --workers 1``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_one(method: str, root: Path, out: Path, args, **options) -> dict:
    """One baseline run and its evaluation: per sequence t (m), r (rad), s/window (wall and one core)."""
    from hapose.pipelines.baselines import run_baseline
    from hapose.pipelines.evaluate import run_evaluate

    t0 = time.perf_counter()
    report = run_baseline(method, root, out, sequences=args.sequences, window=args.window,
                          workers=args.workers, progress=not args.quiet, **options)
    wall = time.perf_counter() - t0
    eval_json = out.parent / f"{out.name}.eval.json"
    ev = run_evaluate(root, out, sequences=args.sequences, window=args.window, json_path=eval_json)
    per_seq = {}
    for s in ev.sequences:
        info = report.sequences[s.name]
        per_seq[s.name] = {
            "t_m": s.windows.mean_translation_m, "r_rad": s.windows.mean_rotation_rad,
            "windows_evaluated": s.windows.count, "seconds_per_window": info["seconds_per_window"],
            "worker_seconds_per_window": info["worker_seconds_per_window"],
        }
    summary = ev.summary()
    return {"method": method, "options": options, "workers": report.workers, "wall_seconds": wall,
            "sequences": per_seq, "t_m": summary["mean_translation_m"], "r_rad": summary["mean_rotation_rad"],
            "eval_json": str(eval_json), "est_dir": str(out)}


def show(label: str, fig: dict) -> None:
    print(f"  {label}  (workers {fig['workers']}, {fig['wall_seconds']:.1f} s in all)")
    for name, s in fig["sequences"].items():
        print(f"    {name}: t {s['t_m']:.4f} m  r {s['r_rad']:.5f} rad  {s['seconds_per_window']:.2f} s/window "
              f"({s['worker_seconds_per_window']:.2f} s on one core)")
    print(f"    all: t {fig['t_m']:.4f} m  r {fig['r_rad']:.5f} rad")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kitti", type=Path, default=REPO.parent / "shared" / "kitti")
    ap.add_argument("--sequences", default=None, help="default: every sequence of --kitti")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--voxel", type=float, default=0.05, help="the seed paper's open3d-multiway voxel (m)")
    ap.add_argument("--tuned-voxels", type=float, nargs="*", default=[0.1, 0.2, 0.3, 0.5, 1.0])
    ap.add_argument("--workers", type=int, default=None, help="open3d-multiway processes (default all cores)")
    ap.add_argument(
        "--include", type=Path, nargs="*", default=[], help="more `hapose evaluate --json` files for the table"
    )
    ap.add_argument("--work", type=Path, help="keep every output here")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args()

    from hapose.pipelines.render import run_render
    from hapose.pipelines.report import run_report

    work = args.work or Path(tempfile.mkdtemp(prefix="hapose-bench-baselines-"))
    work.mkdir(parents=True, exist_ok=True)
    figures: dict = {"kitti": str(args.kitti), "window": args.window}

    kiss = run_one("kiss-icp", args.kitti, work / "kiss-icp", args)
    paper = run_one("open3d-multiway", args.kitti, work / f"multiway-{args.voxel:g}", args, voxel_size=args.voxel)
    sweep = {}
    for v in args.tuned_voxels:
        sweep[v] = (
            paper
            if v == args.voxel
            else run_one("open3d-multiway", args.kitti, work / f"multiway-{v:g}", args, voxel_size=v)
        )
    candidates = {args.voxel: paper, **sweep}
    tuned_voxel = min(candidates, key=lambda v: (candidates[v]["t_m"], candidates[v]["r_rad"]))
    tuned = candidates[tuned_voxel]
    figures.update(
        kiss_icp=kiss,
        open3d_multiway_paper=paper,
        tuned_voxel=tuned_voxel,
        open3d_multiway_sweep={f"{v:g}": f for v, f in sweep.items()},
    )

    rows = [(kiss, "kiss-icp"), (paper, f"open3d-multiway (voxel {args.voxel:g} m, paper)")]
    if tuned is not paper:
        rows.append((tuned, f"open3d-multiway (voxel {tuned_voxel:g} m, tuned)"))
    names = [n for _, n in rows] + [p.stem for p in args.include]
    rep = run_report([f["eval_json"] for f, _ in rows] + list(args.include), names, work / "report")
    figures["report"] = str(rep.markdown_path)

    if "07" in kiss["sequences"]:
        png = work / "render_07_0-9.png"
        r = run_render(args.kitti, "07", 0, png, window=args.window, poses=[f"{n}={f['est_dir']}" for f, n in rows])
        figures["render"] = str(png)
        figures["render_window_ape"] = {k: list(v) for k, v in r.window_ape.items()}

    print(f"baselines benchmark: {args.kitti}, window protocol W={args.window}; outputs in {work}")
    show("kiss-icp", kiss)
    show(f"open3d-multiway, voxel {args.voxel:g} m (the seed paper's)", paper)
    for v, f in sweep.items():
        if f is not paper:
            show(f"open3d-multiway, voxel {v:g} m" + (" (tuned: best t)" if v == tuned_voxel else ""), f)
    print()
    print(rep.markdown)
    print(f"table: {rep.markdown_path}, {rep.png_path}")
    if "render" in figures:
        print(f"figure: {figures['render']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
