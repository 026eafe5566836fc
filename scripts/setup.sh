#!/usr/bin/env bash
# Create or reuse .venv and install everything hapose needs; safe to run again.
# Used by `make demo` and `make test`.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${VENV:-.venv}
PYTHON=${PYTHON:-python3}
TORCH_VERSION=${TORCH_VERSION:-2.13.0}

# open3d's wheel links libusb-1.0 from the system.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
    if [ "$(id -u)" = "0" ]; then
        echo "setup: installing Debian's libusb-1.0-0 (needed by open3d)"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "setup: open3d needs libusb-1.0; run: sudo apt-get install -y libusb-1.0-0" >&2
        exit 1
    fi
fi

if [ ! -x "$VENV/bin/python" ]; then
    echo "setup: creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PIP="$VENV/bin/python -m pip"

# torch first and pinned: a bare 'torch' requirement would pull a multi-GB CUDA build.
if ! "$VENV/bin/python" -c "import torch, sys; sys.exit(torch.__version__.split('+')[0] != '$TORCH_VERSION')" 2>/dev/null; then
    echo "setup: installing torch==$TORCH_VERSION"
    $PIP install -q --disable-pip-version-check "torch==$TORCH_VERSION"
fi

echo "setup: installing hapose and its dependencies into $VENV"
# the tests of --tensorboard and of ROS-bag drives need those extras too; the test extra brings the
# S3 server (moto) and the S3/HTTP clients that the tests of URL stores use
$PIP install -q --disable-pip-version-check -e ".[test,tensorboard,ros]"
"$VENV/bin/python" -c "import open3d, pykitti, zarr, dask, distributed, roma, torch, typer, kiss_icp; import hapose" \
    || { echo "setup: the environment in $VENV cannot import hapose's dependencies" >&2; exit 1; }
