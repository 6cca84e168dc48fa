"""Official pose metrics: attitude / position errors, SPEED and SPEED+ scores, box IoU,
the per-image table and its summary, and the paper's Table II."""

from satpose.metrics.per_image import (
    BLOCKS,
    PER_IMAGE_COLUMNS,
    TEXT_COLUMNS,
    PerImage,
    per_image_table,
    read_per_image_csv,
    write_per_image_csv,
)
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
from satpose.metrics.summary import summarize, summarize_by
from satpose.metrics.table2 import (
    PAPER_TABLE2,
    TABLE2_COLUMNS,
    TABLE2_HEADER,
    format_number,
    format_table2,
    table2_rows,
    table2_text,
)

__all__ = [
    "BLOCKS",
    "PAPER_TABLE2",
    "PER_IMAGE_COLUMNS",
    "SPEEDPLUS_ROT_THRESHOLD_DEG",
    "SPEEDPLUS_T_REL_THRESHOLD",
    "TABLE2_COLUMNS",
    "TABLE2_HEADER",
    "TEXT_COLUMNS",
    "PerImage",
    "bbox_iou",
    "format_number",
    "format_table2",
    "per_image_table",
    "read_per_image_csv",
    "relative_translation_error",
    "rotation_error_deg",
    "rotation_error_rad",
    "speed_score",
    "speed_scores_per_image",
    "summarize",
    "summarize_by",
    "table2_rows",
    "table2_text",
    "translation_error_m",
    "write_per_image_csv",
]
