"""Pure, vectorised pose geometry: cameras, quaternions, projection, crop windows."""

from satpose.geometry.camera import Camera
from satpose.geometry.crop import (
    CropBox,
    CropTransform,
    apply_crop,
    crop_box,
    crop_window,
    detector_input,
)
from satpose.geometry.projection import (
    backproject,
    bbox_of_points,
    pose_box,
    project_camera_points,
    project_points,
    transform_points,
)
from satpose.geometry.quaternion import (
    angle_between,
    canonical,
    conjugate,
    from_scipy,
    matrix_from_quat,
    multiply,
    normalize,
    quat_from_axis_angle,
    quat_from_matrix,
    random_quaternions,
    to_scipy,
)

__all__ = [
    "Camera",
    "CropBox",
    "CropTransform",
    "apply_crop",
    "crop_box",
    "crop_window",
    "detector_input",
    "angle_between",
    "backproject",
    "bbox_of_points",
    "canonical",
    "conjugate",
    "from_scipy",
    "matrix_from_quat",
    "multiply",
    "normalize",
    "pose_box",
    "project_camera_points",
    "project_points",
    "quat_from_axis_angle",
    "quat_from_matrix",
    "random_quaternions",
    "to_scipy",
    "transform_points",
]
