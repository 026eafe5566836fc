"""Train the cpu preset for N steps on a store with whichever hapose is importable (set
PYTHONPATH to a checkout of another commit to run that one): ``python train_steps.py STORE RUN N``.

Validation on sequence 07 (1 window) at the last step; no DataLoader workers, so both commits
read the same windows in the same process.
"""

import shutil
import sys
from pathlib import Path

import hapose
from hapose.pipelines.train import load_run_config, run_train

store, run, steps = sys.argv[1], Path(sys.argv[2]), int(sys.argv[3])
over = {"steps": steps, "num_workers": 0, "val_sequences": ["07"], "val_windows": 1, "val_every": steps,
        "checkpoint_every": steps, "log_every": 1}
if run.exists():
    shutil.rmtree(run)
run_train(store, run, load_run_config("cpu", overrides={"train": over}), progress=False)
print(f"{hapose.__file__}: {steps} steps -> {run}")
