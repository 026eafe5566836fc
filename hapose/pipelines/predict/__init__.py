"""``hapose predict``: whole-drive batch prediction from a store and a checkpoint.

Windows of W scans slide over each sequence with stride S and run through the network in batches;
their outputs (poses of the window's scans in its first scan's frame) are stitched into one
trajectory per sequence:

* ``chain`` (default): every window is anchored at its first scan, whose pose an earlier window
  gave; with S = W - 1 consecutive windows share exactly that scan.
* ``graph``: all windows' estimates of all scan pairs become edges of one pose graph
  (Open3D ``global_optimization``), so overlapping windows (S < W - 1) are fused rather than
  overwritten.

With a :class:`~hapose.registration.refine.RefineConfig` (``--refine icp``) the stitched
trajectory then seeds ICP between nearby stored scans and one pose graph over the sequence.
Scans missing from the store (skipped as broken) are left out of the windows and their poses
interpolated between their neighbours in time. Trajectories go to ``OUT_DIR/XX.txt`` in KITTI
format (``OUT_DIR/XX.tum`` in TUM format) with ``OUT_DIR/run.json``
(:class:`hapose.trajectories.TrajectoryRun`).

The modules, in the order a run goes through them:

* :mod:`.config`: :class:`PredictConfig` and where it comes from (YAML, options, ``--set``);
* :mod:`.inputs`: one sequence's scans read once: point samples, registration rows;
* :mod:`.windows`: the network over the windows, with test-time passes;
* :mod:`.sequence`: :class:`InferenceEngine`, one sequence's trajectory (what the API, the
  benchmarks and the experiments call);
* :mod:`.run`: :func:`run_predict`, the command's run over a store.

Imports only :mod:`hapose.model`, :mod:`hapose.store`, :mod:`hapose.registration` and
:mod:`hapose.trajectories` of hapose's stages (and :mod:`hapose.preprocess.config`, to compare
the store's preprocessing with the checkpoint's training store's).
"""

from hapose.pipelines.predict.config import STITCHES, PredictConfig, Stitch, predict_config, samples_for
from hapose.pipelines.predict.inputs import SequenceInput, read_sequence, sample_rows
from hapose.pipelines.predict.run import PredictReport, check_preprocess_config, run_predict
from hapose.pipelines.predict.sequence import InferenceEngine
from hapose.pipelines.predict.windows import predict_windows

__all__ = [
    "STITCHES",
    "InferenceEngine",
    "PredictConfig",
    "PredictReport",
    "SequenceInput",
    "Stitch",
    "check_preprocess_config",
    "predict_config",
    "predict_windows",
    "read_sequence",
    "run_predict",
    "sample_rows",
    "samples_for",
]
