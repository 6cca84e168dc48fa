"""The study folder: removed again when the study fails before its first trial, and
holding the study's effective tune config (``tune_config.yaml``) to rerun it from."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from satpose.fileio import atomic_write_text
from satpose.tune.config import TrainObjective, TuneConfig

if TYPE_CHECKING:
    import optuna

CONFIG_NAME = "tune_config.yaml"


def first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` (itself included) that does not exist yet:
    what creating ``path`` would create. None when ``path`` exists."""
    path = Path(path).absolute()
    if path.exists():
        return None
    missing = path
    while not missing.parent.exists():
        missing = missing.parent
    return missing


def remove_if_unused(created: Path | None, study: optuna.Study | None) -> None:
    """After an error: remove the folder this run created (``created``, from
    :func:`first_missing`) unless the study has trials (another worker's, say)."""
    if created is None or not created.is_dir():
        return
    if study is not None:
        try:
            if study.get_trials(deepcopy=False):
                return
        except Exception:  # noqa: BLE001 - a storage that failed: its folder goes too
            pass
    shutil.rmtree(created, ignore_errors=True)


def save_config(
    cfg: TuneConfig, out: Path, *, trials: int, data: Path | None, seed: int | None
) -> Path:
    """``out/tune_config.yaml``: the config as this worker runs it (the command line's
    ``--data``, ``--seed``, ``--trials``, ``--sampler`` and ``--trial-minutes`` folded
    in), so that ``satpose tune out/tune_config.yaml --study NEW`` reruns the study."""
    d = cfg.model_dump(mode="json")
    d["space"] = {k: v.model_dump(mode="json", exclude_none=True) for k, v in cfg.space.items()}
    if data is not None and isinstance(cfg.objective, TrainObjective):
        d["objective"]["data"] = str(data)
    if seed is not None:
        d["sampler"]["seed"] = seed
    d["study"]["trials"] = trials
    head = "# The tune config of this study, as run (satpose tune writes it at the start).\n"
    path = Path(out) / CONFIG_NAME
    atomic_write_text(path, head + yaml.safe_dump(d, sort_keys=False))
    return path
