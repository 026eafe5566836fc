"""How much of a scan-to-scan translation nearest-neighbour residuals carry, by reference density.

``python benchmarks/cross_reference.py STORE [SEQS] [--queries 256] [--pairs 30]``

For random consecutive scan pairs (k - 1, k) of each sequence (default 08, 28) it takes
``--queries`` random points of scan k, their nearest points in R random points of scan k - 1
(R = 256, 1,024, 4,096 and all of them), and solves one linearised point-to-plane step for the
translation alone, ``t = (sum n n^T)^-1 sum n (n . (q - p))`` over the pairs closer than 2 m along
the normal. It prints the median error of that ``t`` against the GT step and the median GT step
(the error of answering zero): what the ``cpu`` preset's cross-scan edges (``extensions.cross_scan.reference_points``)
can read from the previous scan, before any learning.
"""

from __future__ import annotations

import argparse

import numpy as np


def step_error(query: np.ndarray, reference: np.ndarray, t_true: np.ndarray) -> float:
    """Error (m) of one point-to-plane translation step of ``query`` (in its own frame) onto
    ``reference`` (in the frame where ``query``'s sensor sits at ``t_true``)."""
    from scipy.spatial import cKDTree

    _, j = cKDTree(reference[:, :3]).query(query[:, :3])
    n = reference[j, 3:6]
    r = ((reference[j, :3] - query[:, :3]) * n).sum(axis=1)
    ok = np.abs(r) < 2.0
    A = n[ok].T @ n[ok] + 1e-3 * np.eye(3)
    return float(np.linalg.norm(np.linalg.solve(A, n[ok].T @ r[ok]) - t_true))


def main() -> None:
    from hapose.geometry import consecutive_relative
    from hapose.store import PoseStore

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store")
    ap.add_argument("sequences", nargs="?", default="08,28")
    ap.add_argument("--queries", type=int, default=256)
    ap.add_argument("--pairs", type=int, default=30)
    args = ap.parse_args()
    store = PoseStore(args.store)
    print(
        f"one point-to-plane translation step, {args.queries} points of scan k against R of scan k - 1 "
        f"(median over {args.pairs} pairs)"
    )
    for name in args.sequences.split(","):
        seq = store.sequence(name)
        t_steps = consecutive_relative(seq.poses_velo)[:, :3, 3]  # entry i - 1: scan i in scan i - 1's frame
        rng = np.random.default_rng(0)
        pairs = rng.integers(1, len(t_steps) + 1, args.pairs)
        scans = {int(i): seq.scan(int(i))[:, :6] for i in np.r_[pairs, pairs - 1]}
        steps = np.linalg.norm(t_steps[pairs - 1], axis=1)
        row = []
        for R in (256, 1024, 4096, 0):
            errs = []
            for i in pairs:
                a, b = scans[int(i)], scans[int(i) - 1]
                q = a[rng.choice(len(a), min(args.queries, len(a)), replace=False)]
                ref = b if R == 0 or R >= len(b) else b[rng.choice(len(b), R, replace=False)]
                errs.append(step_error(q, ref, t_steps[i - 1]))
            row.append(f"R={R or 'all'} {np.median(errs):.3f} m")
        print(f"  {name}: true step {np.median(steps):.3f} m | " + ", ".join(row))


if __name__ == "__main__":
    main()
