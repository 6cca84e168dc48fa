"""A timm-style model registry: ``@register_model`` and ``create_*`` by config name.

Like timm's, this module imports no model: the model modules import it to register
their builders, and :mod:`satpose.model` hands it, with :func:`on_first_lookup`,
the step that imports the built-in ones (so torch and timm load only when a model
is built or listed).
"""

from __future__ import annotations

from collections.abc import Callable

from satpose.model.config import DetectorConfig, PoseNetConfig

_POSE: dict[str, Callable] = {}
_DETECTOR: dict[str, Callable] = {}
_PENDING: list[Callable[[], None]] = []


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


def on_first_lookup(load: Callable[[], None]) -> None:
    """Run ``load`` (a step that registers models, e.g. by importing their modules)
    before the next look-up; a step that fails is tried again at the one after."""
    _PENDING.append(load)


def _tables() -> tuple[dict[str, Callable], dict[str, Callable]]:
    while _PENDING:
        _PENDING[0]()
        _PENDING.pop(0)
    return _POSE, _DETECTOR


def list_models(kind: str | None = None) -> list[str]:
    """Registered model names (``kind`` ``"pose"``, ``"detector"`` or both)."""
    pose, detector = _tables()
    names = []
    if kind in (None, "pose"):
        names += sorted(pose)
    if kind in (None, "detector"):
        names += sorted(detector)
    return names


def _create(table: dict[str, Callable], cfg, what: str):
    if cfg.name not in table:
        raise ValueError(f"unknown {what} {cfg.name!r}; known: {sorted(table)}")
    return table[cfg.name](cfg)


def create_pose_net(cfg: PoseNetConfig | dict | None = None):
    """Build the pose network named by ``cfg.name`` (randomly initialised)."""
    return _create(_tables()[0], PoseNetConfig.model_validate(cfg or {}), "pose model")


def create_detector(cfg: DetectorConfig | dict | None = None):
    """Build the detector named by ``cfg.name`` (randomly initialised)."""
    return _create(_tables()[1], DetectorConfig.model_validate(cfg or {}), "detector")
