"""Evaluation metrics: joint errors (MPJPE, PA-MPJPE, N-MPJPE) and segmentation scores."""

from kornia_tpose.metrics.mpjpe import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    JointError,
    center_on_root,
    mpjpe,
    n_mpjpe,
    pa_mpjpe,
    root_indices,
)
from kornia_tpose.metrics.procrustes import (
    ProcrustesResult,
    procrustes_align,
    procrustes_align_naive,
    scale_align,
)
from kornia_tpose.metrics.segmentation import (
    SegmentationAccuracy,
    SegmentationCounts,
    SegmentationF1,
    SegmentationMetric,
    SegmentationScores,
    foreground_scores,
    segmentation_counts,
    segmentation_scores,
    segmentation_scores_from_counts,
)

__all__ = [
    "JointError",
    "MPJPE",
    "NMPJPE",
    "PAMPJPE",
    "ProcrustesResult",
    "SegmentationAccuracy",
    "SegmentationCounts",
    "SegmentationF1",
    "SegmentationMetric",
    "SegmentationScores",
    "center_on_root",
    "foreground_scores",
    "mpjpe",
    "n_mpjpe",
    "pa_mpjpe",
    "procrustes_align",
    "procrustes_align_naive",
    "root_indices",
    "scale_align",
    "segmentation_counts",
    "segmentation_scores",
    "segmentation_scores_from_counts",
]
