"""SPEED / SPEED+ datasets: labels, layouts, Kelvins submissions, validation.

Light imports only (numpy, the standard library; OpenCV is imported inside the
functions that decode images).
"""

from satpose.data.labels import (
    Q_KEY,
    R_KEY,
    Label,
    Layout,
    label_from_dict,
    label_to_dict,
    read_labels,
    write_labels,
)
from satpose.data.layout import (
    Dataset,
    Split,
    SplitPaths,
    detect_layout,
    split_paths,
    write_camera,
    write_split,
)
from satpose.data.submission import SubmissionRow, read_submission, write_submission
from satpose.data.validate import Problem, Report, validate_dataset

__all__ = [
    "Problem",
    "Report",
    "SubmissionRow",
    "read_submission",
    "validate_dataset",
    "write_submission",
    "Q_KEY",
    "R_KEY",
    "Dataset",
    "Label",
    "Layout",
    "Split",
    "SplitPaths",
    "detect_layout",
    "label_from_dict",
    "label_to_dict",
    "read_labels",
    "split_paths",
    "write_camera",
    "write_labels",
    "write_split",
]
