"""hapose: learned LiDAR ego-pose estimation over bundles of scans.

The package is layered; data flows one way:
datasets -> preprocess -> store -> (train | predict) -> trajectories -> eval.

The Python API::

    from hapose import PoseEstimator

    est = PoseEstimator.from_pretrained()   # the bundled model, or a checkpoint path
    poses = est.estimate(scans)             # (K, 4, 4) poses in the first scan's frame

``PoseEstimator`` is imported on first use, so ``import hapose`` (and ``hapose --help``) stays quick.
"""

__version__ = "0.1.0"

from hapose.errors import HaposeError  # noqa: E402

__all__ = ["HaposeError", "PoseEstimator", "__version__"]


def __getattr__(name: str):
    if name == "PoseEstimator":
        from hapose.api import PoseEstimator

        return PoseEstimator
    raise AttributeError(f"module 'hapose' has no attribute {name!r}")
