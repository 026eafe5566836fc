#!/usr/bin/env bash
# Training step rates of commit aa1fc9e and of this checkout, alternated in one run on one store:
#   bash bench_ab.sh OLD_CHECKOUT STORE
set -euo pipefail
old=$(cd "$1" && pwd); store=$2
new=$(cd "$(dirname "$0")/../.." && pwd)
py=${PYTHON:-$new/.venv/bin/python}
for r in 1 2 3; do
  echo "== round $r old"
  (cd "$old" && PYTHONPATH=$old $py benchmarks/train.py --presets cpu --steps 20 --store "$store")
  echo "== round $r new"
  (cd "$new" && PYTHONPATH=$new $py benchmarks/train.py --presets cpu --steps 20 --store "$store")
done
