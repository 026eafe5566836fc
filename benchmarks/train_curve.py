"""Plot a run's learning curve: ``python benchmarks/train_curve.py RUN_DIR [OUT.png]``.

Prints the validation window APE of the model and of the input-blind guesses at every check, and
the rotation over the turning and the straight windows where the run recorded them.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hapose.eval.plots import plot_training

run = Path(sys.argv[1])
out = Path(sys.argv[2]) if len(sys.argv) > 2 else run / "curve.png"
plot_training(run / "metrics.jsonl", out)
events = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
val = [e for e in events if e["event"] == "val"]
train = [e for e in events if e["event"] == "train"]
print(f"{run}: {train[-1]['step']} steps, {train[-1]['elapsed_s'] / 60:.1f} min; curve -> {out}")
for e in val:
    print(
        f"  step {e['step']:>6}: model {e['ape_t']:.3f} m / {e['ape_r']:.4f} rad | "
        f"identity {e['identity_ape_t']:.3f} m / "
        f"{e['identity_ape_r']:.4f} rad | mean motion {e['mean_motion_ape_t']:.3f} m / {e['mean_motion_ape_r']:.4f} rad"
        + (
            f" | {e['turning']['windows']} turning windows: {e['turning']['ape_r']:.4f} rad (identity "
            f"{e['turning']['identity_ape_r']:.4f}), straight {e['straight']['ape_r']:.4f} rad"
            if (e.get("turning") or {}).get("windows")
            else ""
        )
    )
