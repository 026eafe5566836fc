"""The drive's pose graph: hapose's sparse Gauss-Newton against GTSAM's Levenberg-Marquardt (issue 26).

Synthetic graphs shaped like the refinement's (:mod:`hapose.registration.refine`), over drives
of F scans along a closed route of 1,262 m driven lap after lap (F = 2,000: 1.6 laps;
10,000: 7.9), about 1 m a scan, the lane offset and the speed changing from lap to lap:

* odometry edges ``(i, i + 1)``;
* edges ``(j - d, j)`` for d in 2, 4, 10, 20, 40 at every ``max(1, d // 4)``-th scan j, marked
  robust, as the refinement's longer pairs are;
* loop edges: every 10th scan on a lap after the first to the nearest scan of the lap before;
  not robust (``--robust-loops``: robust too);
* wrong loops (1 % of the loops, at least 5): scans more than 50 m apart measured as if they
  were a few metres apart (a perceptual alias), with a loop's information, marked robust.

Graph variants (``--variants``): ``clean`` (no wrong loop), ``wrong``, ``wrong+robust-loops``
(the true loops robust too, as a loop detector that cannot tell them apart would mark them) and
``wrong-not-robust`` (no kernel on any loop: what the kernel buys). All four share every edge
but the wrong loops, every measurement and the start.

Each edge has an anisotropic information matrix over (rotation, translation) in node i's frame,
hapose's convention, with cross terms (ICP-like: forward translation weakest, 2 % of the
odometry edges nearly degenerate along the road); its measurement is the true relative pose
perturbed by a draw from that covariance. The start is the chain of the odometry measurements.

Solvers:

* ``hapose``: :func:`hapose.registration.pose_graph.optimize_pose_graph` (20 steps at most,
  the refinement's ``graph_iterations``; Cauchy on robust edges at chi-square scale 10);
* ``gtsam-lm``: GTSAM 4.3's ``LevenbergMarquardtOptimizer`` (its default parameters), a
  ``BetweenFactorPose3`` per edge with the same information moved into GTSAM's error
  coordinates (translation in the measured pose's frame), ``Robust(Cauchy(k = sqrt(10)))`` on
  robust edges (the same weight ``1 / (1 + chi2 / 10)``), node 0 held by a tight prior.

Reported per solver and graph: edges, median seconds of ``--repeats`` solves, iterations, ATE
(RMSE of position and rotation against the truth, node 0 anchored, no alignment), and the
largest final Cauchy weight of a wrong loop (how far the kernel let it in).

Usage (hapose's venv; gtsam where importable, e.g. ``PYTHONPATH=DIR`` with ``pip install
--target DIR gtsam==4.3.0``, which leaves the venv as it is)::

    python benchmarks/pose_graph.py [--sizes 2000,10000] [--repeats 3] [--json out.json]
        # F >= 10,000: one solve each (--repeats-large), hapose on the ``wrong`` graph only
    python benchmarks/pose_graph.py --save-graphs DIR         # also write each graph as DIR/F-variant.npz
    OTHER_VENV/bin/python benchmarks/pose_graph.py --gtsam-only DIR/2000-wrong.npz [...]

``--gtsam-only`` reads saved graphs and runs the GTSAM half only, importing nothing of hapose.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

LAP_A, LAP_B = 250.0, 120.0  # the route's half-axes (m), with a wiggle: 1,262 m a lap
OFFSETS = (2, 4, 10, 20, 40)
LOOP_EVERY = 10
ROBUST_SCALE = 10.0


# ------------------------------------------------------------------------------------ the route


def _lap_curve(n: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Dense points of one lap (closed) and their arc length."""
    u = np.linspace(0.0, 2 * np.pi, n + 1)
    xy = np.stack([LAP_A * np.cos(u), LAP_B * np.sin(u) + 25.0 * np.sin(3 * u)], axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    return xy, s


def true_poses(F: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``(F, 4, 4)`` ``T_world_k`` of a drive round and round the route, the arc length of each
    scan (m, from the start) and the lap length."""
    xy, s_lap = _lap_curve()
    L = float(s_lap[-1])
    k = np.arange(F)
    speed = 1.0 + 0.3 * np.sin(2 * np.pi * k / 700.0)  # m per scan, not periodic in the lap
    s = np.concatenate([[0.0], np.cumsum(speed[:-1])])
    sl = s % L
    x, y = np.interp(sl, s_lap, xy[:, 0]), np.interp(sl, s_lap, xy[:, 1])
    ds = 0.5
    x2, y2 = np.interp((sl + ds) % L, s_lap, xy[:, 0]), np.interp((sl + ds) % L, s_lap, xy[:, 1])
    yaw = np.arctan2(y2 - y, x2 - x)
    lateral = 1.5 * np.sin(2 * np.pi * s / (1.37 * L))  # the lane changes from lap to lap
    x, y = x - lateral * np.sin(yaw), y + lateral * np.cos(yaw)

    def height(q):
        return 4.0 * np.sin(2 * np.pi * 2 * q / L) + 1.5 * np.sin(2 * np.pi * 5 * q / L)

    z = height(sl)
    pitch = -np.arctan((height(sl + ds) - z) / ds)
    roll = 0.01 * np.sin(2 * np.pi * 7 * sl / L)
    T = np.tile(np.eye(4), (F, 1, 1))
    T[:, :3, :3] = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_matrix()
    T[:, :3, 3] = np.stack([x, y, z], axis=1)
    T0_inv = np.linalg.inv(T[0])
    return np.einsum("ab,kbc->kac", T0_inv, T), s, L


# ------------------------------------------------------------------------------------ the graph


def _covariance(rng, sigma_rot: np.ndarray, sigma_t: np.ndarray) -> np.ndarray:
    """A 6 x 6 covariance over (rotation, translation) with these standard deviations and random
    correlations between them (ICP's information is not diagonal)."""
    A = np.diag(np.concatenate([sigma_rot, sigma_t]))
    M = np.eye(6) + rng.normal(0.0, 0.3, (6, 6))
    S = M @ M.T
    corr = S / np.sqrt(np.outer(np.diag(S), np.diag(S)))
    # half of it the identity: correlations up to about 0.5, eigenvalues >= 0.5, so no edge is near
    # singular (a raw random correlation can be: condition 1e13, which GTSAM's Cholesky refuses)
    corr = 0.5 * np.eye(6) + 0.5 * corr
    return A @ corr @ A


def _measure(rng, T_true: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``T_true`` perturbed so that hapose's error at the truth, ``(Log(R_m^T R), t - t_m)``, is a
    draw from ``N(0, C)``."""
    phi_tau = rng.multivariate_normal(np.zeros(6), C)
    Zm = np.eye(4)
    Zm[:3, :3] = T_true[:3, :3] @ Rotation.from_rotvec(-phi_tau[:3]).as_matrix()
    Zm[:3, 3] = T_true[:3, 3] - phi_tau[3:]
    return Zm


def build_graph(F: int, seed: int = 0, wrong: bool = True, robust_loops: bool = False,
                robust_wrong: bool = True) -> dict:
    """A synthetic drive's graph (see the module docstring) as arrays.

    The wrong loops come from a generator of their own and go last, so that the graphs with and
    without them share every other edge, measurement and the start.

    Returns:
        ``truth`` and ``init`` ``(F, 4, 4)``; per edge ``ii``, ``jj``, ``Z`` ``(E, 4, 4)``
        ``T_i_j`` measured, ``Omega`` ``(E, 6, 6)`` over (rotation, translation) in frame i,
        ``robust``, ``kind`` (0 odometry, 1 longer pair, 2 loop, 3 wrong loop).
    """
    rng = np.random.default_rng(seed)
    truth, s, L = true_poses(F)
    pairs: list[tuple[int, int, int]] = [(i, i + 1, 0) for i in range(F - 1)]
    for j in range(F):
        for d in OFFSETS:
            if j - d >= 0 and j % max(1, d // 4) == 0:
                pairs.append((j - d, j, 1))
    pos = truth[:, :3, 3]
    loops = []
    for j in range(0, F, LOOP_EVERY):
        if s[j] < L:
            continue
        i = int(np.clip(np.searchsorted(s, s[j] - L), 1, F - 1))
        i = min((i - 1, i), key=lambda c: abs(s[c] - (s[j] - L)))
        if np.linalg.norm(pos[i] - pos[j]) < 5.0:
            loops.append((i, j, 2))
    pairs += loops
    Z, Omega = [], []
    for i, j, k in pairs:
        if k in (0, 1):
            grow = 1.0 + (j - i) / 10.0
            s_rot = np.array([0.2e-3, 0.2e-3, 0.3e-3]) * grow
            s_t = np.array([0.02, 0.01, 0.01]) * grow
            if k == 0 and rng.random() < 0.02:  # a featureless stretch: forward nearly unconstrained
                s_t = s_t * np.array([15.0, 1.0, 1.0])
        else:
            s_rot = np.array([1e-3, 1e-3, 2e-3])
            s_t = np.array([0.05, 0.05, 0.05])
        C = _covariance(rng, s_rot, s_t)
        Omega.append(np.linalg.inv(C))
        Z.append(_measure(rng, np.linalg.inv(truth[i]) @ truth[j], C))
    if wrong:
        rng_w = np.random.default_rng([seed, 1])
        n_wrong = max(5, len(loops) // 100)
        while n_wrong:
            i, j = sorted(int(x) for x in rng_w.choice(F, 2, replace=False))
            if j - i <= 200 or np.linalg.norm(pos[i] - pos[j]) <= 50.0:
                continue
            # the alias: "the same place" give or take a few metres and a small turn, a loop's weight
            T_claim = np.eye(4)
            T_claim[:3, :3] = Rotation.from_rotvec([0, 0, rng_w.uniform(-0.2, 0.2)]).as_matrix()
            T_claim[:3, 3] = rng_w.uniform(-3, 3, 3) * [1, 1, 0.1]
            C = _covariance(rng_w, np.array([1e-3, 1e-3, 2e-3]), np.array([0.05, 0.05, 0.05]))
            pairs.append((i, j, 3))
            Omega.append(np.linalg.inv(C))
            Z.append(_measure(rng_w, T_claim, C))
            n_wrong -= 1
    ii = np.array([p[0] for p in pairs])
    jj = np.array([p[1] for p in pairs])
    kind = np.array([p[2] for p in pairs])
    Z, Omega = np.stack(Z), np.stack(Omega)
    robust = (kind == 1) | ((kind == 2) & robust_loops) | ((kind == 3) & robust_wrong)
    init = np.empty_like(truth)
    init[0] = truth[0]
    for e in np.flatnonzero(kind == 0):  # the edges are (i, i + 1) in order
        init[ii[e] + 1] = init[ii[e]] @ Z[e]
    return {"truth": truth, "init": init, "ii": ii, "jj": jj, "Z": Z, "Omega": Omega, "robust": robust, "kind": kind}


def edge_chi2(poses: np.ndarray, g: dict) -> np.ndarray:
    """Per edge the chi-square of hapose's error ``(Log(R_ij^T R_i^T R_j), R_i^T (t_j - t_i) - t_ij)``."""
    Ri, Rj = poses[g["ii"], :3, :3], poses[g["jj"], :3, :3]
    ti, tj = poses[g["ii"], :3, 3], poses[g["jj"], :3, 3]
    Z = g["Z"]
    E_rot = np.einsum("eba,ecb,ecd->ead", Z[:, :3, :3], Ri, Rj)
    v = np.einsum("eba,eb->ea", Ri, tj - ti) - Z[:, :3, 3]
    e = np.concatenate([Rotation.from_matrix(E_rot).as_rotvec(), v], axis=1)
    return np.einsum("ea,eab,eb->e", e, g["Omega"], e)


def ate(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """RMSE of position (m) and of rotation angle (rad), node 0 anchored, no alignment."""
    dt = np.linalg.norm(poses[:, :3, 3] - truth[:, :3, 3], axis=1)
    dR = np.einsum("kba,kbc->kac", poses[:, :3, :3], truth[:, :3, :3])
    ang = np.linalg.norm(Rotation.from_matrix(dR).as_rotvec(), axis=1)
    return float(np.sqrt(np.mean(dt**2))), float(np.sqrt(np.mean(ang**2)))


# ------------------------------------------------------------------------------------ solvers


def solve_hapose(g: dict) -> tuple[np.ndarray, int, dict]:
    from hapose.registration.pose_graph import PoseEdge, optimize_pose_graph

    edges = [PoseEdge(int(i), int(j), Z, info, bool(r)) for i, j, Z, info, r in
             zip(g["ii"], g["jj"], g["Z"], g["Omega"], g["robust"])]
    res = optimize_pose_graph(g["init"], edges, iterations=20, robust_scale=ROBUST_SCALE)
    return res.poses, res.iterations, {"chi2_initial": res.chi2_initial, "chi2_final": res.chi2_final}


def solve_gtsam(g: dict) -> tuple[np.ndarray, int, dict]:
    import gtsam

    t0 = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    cauchy = gtsam.noiseModel.mEstimator.Cauchy.Create(np.sqrt(ROBUST_SCALE))
    graph.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(g["init"][0]), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    for i, j, Z, info, r in zip(g["ii"], g["jj"], g["Z"], g["Omega"], g["robust"]):
        # GTSAM's error is Logmap(Z^-1 X_i^-1 X_j): the same rotation part, the translation part
        # R_Z^T times hapose's (to first order), so its information is D^T Omega D, D = diag(I, R_Z)
        D = np.eye(6)
        D[3:, 3:] = Z[:3, :3]
        noise = gtsam.noiseModel.Gaussian.Information(D.T @ info @ D)
        if r:
            noise = gtsam.noiseModel.Robust.Create(cauchy, noise)
        graph.add(gtsam.BetweenFactorPose3(int(i), int(j), gtsam.Pose3(Z), noise))
    values = gtsam.Values()
    for k, T in enumerate(g["init"]):
        values.insert(k, gtsam.Pose3(T))
    build = time.perf_counter() - t0
    params = gtsam.LevenbergMarquardtParams()
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    e0 = graph.error(values)
    result = opt.optimize()
    poses = np.stack([result.atPose3(k).matrix() for k in range(len(g["init"]))])
    figures = {"build_seconds": build, "error_initial": e0, "error_final": graph.error(result)}
    return poses, int(opt.iterations()), figures


def run_solver(name: str, g: dict, repeats: int) -> dict:
    solve = solve_hapose if name == "hapose" else solve_gtsam
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = solve(g)
        times.append(time.perf_counter() - t0)
    poses, iters, extra = out
    t, r = ate(poses, g["truth"])
    chi2 = edge_chi2(poses, g)
    wrong = g["kind"] == 3
    weights = np.where(g["robust"], 1.0 / (1.0 + chi2 / ROBUST_SCALE), 1.0)
    row = {"solver": name, "F": int(len(poses)), "edges": int(len(chi2)), "loops": int(np.sum(g["kind"] == 2)),
           "wrong_loops": int(wrong.sum()), "seconds_median": float(np.median(times)),
           "seconds": [float(x) for x in times], "iterations": iters, "ate_m": t, "ate_rad": r,
           "max_wrong_weight": float(weights[wrong].max()) if wrong.any() else None, **extra}
    if "build_seconds" in extra:
        row["solve_seconds_median"] = float(np.median(times)) - extra["build_seconds"]
    return row


HEADER = (f"{'solver':9} {'graph':18} {'F':>6} {'edges':>6} {'loops':>5} {'wrong':>5} {'s (median)':>10} "
          f"{'iters':>5} {'ATE m':>8} {'ATE rad':>8} {'w_wrong':>8}")


def _print(row: dict) -> None:
    w = "-" if row["max_wrong_weight"] is None else f"{row['max_wrong_weight']:.1e}"
    print(f"{row['solver']:9} {row['graph']:18} {row['F']:6d} {row['edges']:6d} {row['loops']:5d} "
          f"{row['wrong_loops']:5d} {row['seconds_median']:10.2f} {row['iterations']:5d} {row['ate_m']:8.3f} "
          f"{row['ate_rad']:8.5f} {w:>8}", flush=True)


VARIANTS = {
    "clean": dict(wrong=False),
    "wrong": dict(wrong=True),
    "wrong+robust-loops": dict(wrong=True, robust_loops=True),
    "wrong-not-robust": dict(wrong=True, robust_wrong=False),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="2000,10000", help="drive lengths F, comma-separated")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=", ".join(VARIANTS))
    ap.add_argument("--repeats", type=int, default=3, help="solves per graph and solver (the median is reported)")
    ap.add_argument("--repeats-large", type=int, default=1, help="the same for F >= 10,000")
    ap.add_argument("--large-hapose-variants", default="wrong",
                    help="the variants hapose solves at F >= 10,000 (one solve takes minutes there)")
    ap.add_argument("--solvers", default="hapose,gtsam-lm")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-graphs", type=Path, help="write each graph as DIR/F-variant.npz")
    ap.add_argument("--gtsam-only", type=Path, nargs="+", help="saved graphs (.npz): run the GTSAM half only")
    ap.add_argument("--json", type=Path, help="write the rows as JSON")
    args = ap.parse_args(argv)

    rows = []
    print(HEADER)
    print("-" * len(HEADER), flush=True)
    if args.gtsam_only:
        for path in args.gtsam_only:
            with np.load(path) as z:
                g = {k: z[k] for k in z.files}
            row = run_solver("gtsam-lm", g, args.repeats)
            row["graph"] = path.stem.split("-", 1)[1]
            rows.append(row)
            _print(row)
    else:
        solvers = args.solvers.split(",")
        if "gtsam-lm" in solvers:
            try:
                import gtsam  # noqa: F401
            except ImportError:
                print("gtsam is not importable here: its half is left out (see --gtsam-only)", file=sys.stderr)
                solvers.remove("gtsam-lm")
        t_all = time.perf_counter()
        for F in (int(x) for x in args.sizes.split(",")):
            large = F >= 10000
            reps = args.repeats_large if large else args.repeats
            for variant in args.variants.split(","):
                t0 = time.perf_counter()
                g = build_graph(F, args.seed, **VARIANTS[variant])
                start = ate(g["init"], g["truth"])
                print(f"# F={F} {variant}: graph built in {time.perf_counter() - t0:.1f} s; start ATE {start[0]:.2f} m "
                      f"{start[1]:.4f} rad", file=sys.stderr, flush=True)
                if args.save_graphs:
                    args.save_graphs.mkdir(parents=True, exist_ok=True)
                    np.savez(args.save_graphs / f"{F}-{variant}.npz", **g)
                for name in solvers:
                    if name == "hapose" and large and variant not in args.large_hapose_variants.split(","):
                        continue
                    row = run_solver(name, g, reps)
                    row["graph"] = variant
                    row["start_ate_m"], row["start_ate_rad"] = start
                    rows.append(row)
                    _print(row)
        print(f"# total {time.perf_counter() - t_all:.0f} s", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
