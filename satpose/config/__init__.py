"""Run configuration: the validated :class:`TrainConfig` schema, presets and overrides.

Its own package (not inside ``training``) because every stage that reads a run folder,
inference and evaluation included, needs the schema without importing the trainer.
"""

from satpose.config.schema import (
    PRESETS,
    AugmentConfig,
    DataConfig,
    LossConfig,
    ModelConfig,
    OptimConfig,
    RuntimeConfig,
    TrainConfig,
    apply_overrides,
    load_config,
    load_preset,
    parse_set,
    resolve_config,
    validate_config,
)

__all__ = [
    "PRESETS",
    "AugmentConfig",
    "DataConfig",
    "LossConfig",
    "ModelConfig",
    "OptimConfig",
    "RuntimeConfig",
    "TrainConfig",
    "apply_overrides",
    "load_config",
    "load_preset",
    "parse_set",
    "resolve_config",
    "validate_config",
]
