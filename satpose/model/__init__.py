"""Pose network, detector, and the pose parameterisation they regress.

Importing this package is light; torch and timm load with the model modules, which
the registry imports on its first look-up (:func:`_register_builtin`).
"""

from satpose.model import registry
from satpose.model.config import DetectorConfig, PoseNetConfig
from satpose.model.registry import create_detector, create_pose_net, list_models, register_model


def _register_builtin() -> None:
    # importing the modules runs their @register_model decorators
    import satpose.model.detector  # noqa: F401
    import satpose.model.dual_transformer  # noqa: F401
    import satpose.model.edge_detector  # noqa: F401


registry.on_first_lookup(_register_builtin)

__all__ = [
    "DetectorConfig",
    "PoseNetConfig",
    "create_detector",
    "create_pose_net",
    "list_models",
    "register_model",
]
