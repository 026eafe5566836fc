#!/usr/bin/env bash
# Train the bundled model on data.sh's store, then export its moving-average weights into the
# package (hapose/model/pretrained/hapose-cpu-v1.pt). Re-running with --resume continues a run
# that was stopped:  WORK=/path bash experiments/2026-12-17-bundled-model/train.sh [--resume]
set -euo pipefail
WORK=${WORK:?set WORK to the folder data.sh filled}
H=${HAPOSE:-hapose}
PY=${PYTHON:-python}
HERE=$(cd "$(dirname "$0")" && pwd)
$H train "$WORK/train.zarr" "$WORK/run" --preset cpu --config "$HERE/config.yaml" --val-sequences 90,91,92,93 \
  --quiet "$@"
$PY -c "import sys; from hapose.model.checkpoint import export_for_inference as e; e(sys.argv[1], sys.argv[2])" \
  "$WORK/run/checkpoints/last.pt" "$HERE/../../hapose/model/pretrained/hapose-cpu-v1.pt"
