#!/usr/bin/env bash
# Train the candidate second bundled model on the store that experiments/2026-12-17-bundled-model/data.sh
# fills, then export its moving-average weights to WORK/hapose-cpu-v2.pt (it was measured and not
# shipped: see README.md). Re-running with --resume continues a stopped run:
#   WORK=/path bash experiments/2026-12-21-bundled-model-v2/train.sh [--resume]
set -euo pipefail
WORK=${WORK:?set WORK to the folder data.sh filled}
H=${HAPOSE:-hapose}
PY=${PYTHON:-python}
HERE=$(cd "$(dirname "$0")" && pwd)
$H train "$WORK/train.zarr" "$WORK/run" --preset cpu --config "$HERE/config.yaml" --val-sequences 90,91,92,93 \
  --quiet "$@"
$PY -c "import sys; from hapose.model.checkpoint import export_for_inference as e; e(sys.argv[1], sys.argv[2])" \
  "$WORK/run/checkpoints/last.pt" "$WORK/hapose-cpu-v2.pt"
