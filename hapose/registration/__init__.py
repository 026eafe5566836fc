"""Geometric registration of stored scans: point-to-plane ICP of scan pairs from an initial
guess (:mod:`.icp`), a sparse pose graph over a whole drive (:mod:`.pose_graph`), and the
refinement that joins them (:mod:`.refine`).

Imports :mod:`hapose.geometry` and :mod:`hapose.config` only; Open3D is imported where it is used.
"""
