"""A timm-style model registry: ``@register_model`` and ``create_*`` by config name."""

from __future__ import annotations

from collections.abc import Callable

from satpose.model.config import DetectorConfig, PoseNetConfig

_POSE: dict[str, Callable] = {}
_DETECTOR: dict[str, Callable] = {}


def register_model(kind: str = "pose") -> Callable[[Callable], Callable]:
    """Decorator that registers a builder ``fn(cfg) -> nn.Module`` under its name.

    ``kind`` is ``"pose"`` or ``"detector"``.
    """
    if kind not in ("pose", "detector"):
        raise ValueError(f"unknown model kind {kind!r}")
    table = _POSE if kind == "pose" else _DETECTOR

    def deco(fn: Callable) -> Callable:
        name = fn.__name__
        if name in table:
            raise ValueError(f"model {name!r} registered twice")
        table[name] = fn
        return fn

    return deco


def _ensure_builtin() -> None:
    # importing the modules runs their @register_model decorators
    import satpose.model.detector  # noqa: F401
    import satpose.model.dual_transformer  # noqa: F401


def list_models(kind: str | None = None) -> list[str]:
    """Registered model names (``kind`` ``"pose"``, ``"detector"`` or both)."""
    _ensure_builtin()
    names = []
    if kind in (None, "pose"):
        names += sorted(_POSE)
    if kind in (None, "detector"):
        names += sorted(_DETECTOR)
    return names


def create_pose_net(cfg: PoseNetConfig | dict | None = None):
    """Build the pose network named by ``cfg.name`` (randomly initialised)."""
    _ensure_builtin()
    cfg = PoseNetConfig.model_validate(cfg or {})
    if cfg.name not in _POSE:
        raise ValueError(f"unknown pose model {cfg.name!r}; known: {sorted(_POSE)}")
    return _POSE[cfg.name](cfg)


def create_detector(cfg: DetectorConfig | dict | None = None):
    """Build the detector named by ``cfg.name`` (randomly initialised)."""
    _ensure_builtin()
    cfg = DetectorConfig.model_validate(cfg or {})
    if cfg.name not in _DETECTOR:
        raise ValueError(f"unknown detector {cfg.name!r}; known: {sorted(_DETECTOR)}")
    return _DETECTOR[cfg.name](cfg)
