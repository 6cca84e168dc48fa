"""Pose network, detector, and the pose parameterisation they regress.

Importing this package is light; torch and timm load with the model modules.
"""

from satpose.model.config import DetectorConfig, PoseNetConfig
from satpose.model.registry import create_detector, create_pose_net, list_models, register_model

__all__ = [
    "DetectorConfig",
    "PoseNetConfig",
    "create_detector",
    "create_pose_net",
    "list_models",
    "register_model",
]
