"""Official pose metrics: attitude / position errors, SPEED and SPEED+ scores, box IoU,
per-image tables and the paper's Table II summary."""

from satpose.metrics.pose_error import (
    SPEEDPLUS_ROT_THRESHOLD_DEG,
    SPEEDPLUS_T_REL_THRESHOLD,
    bbox_iou,
    relative_translation_error,
    rotation_error_deg,
    rotation_error_rad,
    speed_score,
    speed_scores_per_image,
    translation_error_m,
)
from satpose.metrics.summary import (
    PAPER_TABLE2,
    PER_IMAGE_COLUMNS,
    format_table2,
    per_image_table,
    read_per_image_csv,
    summarize,
    write_per_image_csv,
)

__all__ = [
    "PAPER_TABLE2",
    "PER_IMAGE_COLUMNS",
    "SPEEDPLUS_ROT_THRESHOLD_DEG",
    "SPEEDPLUS_T_REL_THRESHOLD",
    "bbox_iou",
    "format_table2",
    "per_image_table",
    "read_per_image_csv",
    "relative_translation_error",
    "rotation_error_deg",
    "rotation_error_rad",
    "speed_score",
    "speed_scores_per_image",
    "summarize",
    "translation_error_m",
    "write_per_image_csv",
]
