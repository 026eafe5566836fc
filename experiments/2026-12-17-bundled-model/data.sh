#!/usr/bin/env bash
# The bundled model's data: 60 simulated training drives (seed 0), 4 held-out drives of another
# seed (seed 1, other towns), and the real KITTI sample's 00, 03, 05 (07 is held out), all in one
# store preprocessed with the default preset (fast).
#   WORK=/path/to/workdir KITTI=../shared/kitti bash experiments/2026-12-17-bundled-model/data.sh
set -euo pipefail
WORK=${WORK:?set WORK to a scratch folder}
KITTI=${KITTI:-../shared/kitti}
H=${HAPOSE:-hapose}
mkdir -p "$WORK"
# two simulations at once: one per core
$H simulate "$WORK/sim0" --sequences 10-39 --frames 150 --seed 0 -q > "$WORK/sim0a.log" &
$H simulate "$WORK/sim0" --sequences 40-69 --frames 150 --seed 0 -q > "$WORK/sim0b.log" &
wait
$H simulate "$WORK/sim1" --sequences 90-93 --frames 200 --seed 1 -q > "$WORK/sim1.log"
$H preprocess "$WORK/sim0" "$WORK/train.zarr" --config fast -q
$H preprocess "$WORK/sim1" "$WORK/train.zarr" --config fast -q
$H preprocess "$KITTI" "$WORK/train.zarr" --sequences 00,03,05 --config fast -q
# the held-out real sequence, in a store of its own
$H preprocess "$KITTI" "$WORK/kitti07.zarr" --sequences 07 --config fast -q
$H inspect "$WORK/train.zarr" --verify
