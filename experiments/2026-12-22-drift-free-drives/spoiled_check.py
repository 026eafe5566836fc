import sys, json, numpy as np
sys.path.insert(0, "benchmarks")
import refine as B
from hapose.model import load_checkpoint
from hapose.pipelines.predict import InferenceEngine
from hapose.store import PoseStore
from hapose.registration.refine import RefineConfig
eng = InferenceEngine(load_checkpoint(None))
ps = PoseStore("/work/bench-refine/sim.zarr")
out = {}
for stride in (1, 2, 3, 4):
    acc = {"robust": [], "spoiled": []}
    for name in ("00", "01", "02", "03"):
        seq = ps.sequence(name); idx = np.arange(0, seq.num_scans, stride)
        inp = eng.read(seq, idx, registration_channels=ps.channels, num_workers=0)
        net = eng.network_trajectory(inp.samples)
        gt = seq.poses_velo[idx]; gt = np.linalg.solve(gt[0], gt)
        for m, start in (("robust", net), ("spoiled", B.spoiled(net, eng.window, stride))):
            res = eng.refine(inp.registration_rows, start, config=RefineConfig())
            acc[m] += [w[0] for w in B._window_errors(res.poses_velo, gt, seq.T_cam0_velo, eng.window)]
    out[stride] = {m: (float(np.mean(v)), float(np.max(v)), len(v)) for m, v in acc.items()}
    print(stride, out[stride], flush=True)
json.dump(out, open(sys.argv[1], "w"), indent=2)
