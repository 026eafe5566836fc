"""Trajectory evaluation: window APE (the seed paper's protocol), whole-sequence APE / RPE, the
KITTI devkit's t_rel / r_rel, loops from GT poses, reports and plots. Pure numpy (and scipy's k-d tree);
no torch, no pipelines."""

from hapose.eval.align import align_origin, align_umeyama, umeyama_alignment
from hapose.eval.evaluation import (
    PROTOCOLS,
    EvaluationReport,
    KittiRelativeErrors,
    PoseErrorStats,
    SequenceEvaluation,
    WindowEvaluation,
    check_protocol,
    evaluate_sequence,
    evaluate_windows,
)
from hapose.eval.loops import LoopScores, gt_loops, loop_precision_recall, loop_segments
from hapose.eval.metrics import (
    KITTI_SEGMENT_LENGTHS,
    ErrorStats,
    SegmentErrors,
    ape_errors,
    kitti_segment_errors,
    rotation_angle,
    rpe_errors,
    trajectory_distances,
    window_ape,
)
from hapose.eval.protocol import evenly_spaced_windows

__all__ = [
    "KITTI_SEGMENT_LENGTHS",
    "PROTOCOLS",
    "ErrorStats",
    "EvaluationReport",
    "KittiRelativeErrors",
    "LoopScores",
    "PoseErrorStats",
    "SegmentErrors",
    "SequenceEvaluation",
    "WindowEvaluation",
    "align_origin",
    "align_umeyama",
    "ape_errors",
    "check_protocol",
    "evaluate_sequence",
    "evaluate_windows",
    "evenly_spaced_windows",
    "gt_loops",
    "kitti_segment_errors",
    "loop_precision_recall",
    "loop_segments",
    "rotation_angle",
    "rpe_errors",
    "trajectory_distances",
    "umeyama_alignment",
    "window_ape",
]
