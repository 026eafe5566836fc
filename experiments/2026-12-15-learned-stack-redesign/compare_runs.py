"""Two run folders of train_steps.py, weight for weight: ``python compare_runs.py RUN_A RUN_B``."""

import json
import sys
from pathlib import Path

import torch


def load(run: Path):
    ckpt = torch.load(run / "checkpoints" / "last.pt", weights_only=False)
    events = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return ckpt, [e for e in events if e["event"] == "train"], [e for e in events if e["event"] == "val"]


(a, ta, va), (b, tb, vb) = load(Path(sys.argv[1])), load(Path(sys.argv[2]))
assert a["step"] == b["step"] and set(a["model"]) == set(b["model"])
diff = max((a["model"][k] - b["model"][k]).abs().max().item() for k in a["model"])
same = all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
print(f"step {a['step']}: weights bitwise equal: {same}; max |difference| {diff:.3g}")
for x, y in zip(ta, tb):
    print(f"  step {x['step']:>3}: loss {x['loss']:.6f} / {y['loss']:.6f}, "
          f"grad norm {x['grad_norm']:.4f} / {y['grad_norm']:.4f}")
for x, y in zip(va, vb):
    print(f"  validation window APE: {x['ape_t']:.4f} / {y['ape_t']:.4f} m, {x['ape_r']:.5f} / {y['ape_r']:.5f} rad")
