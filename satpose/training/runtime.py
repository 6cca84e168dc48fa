"""Process-wide settings, made explicitly by whoever owns the process.

:func:`configure_process` is for programs (``satpose train``, a tuning trial, the
demo): it sets torch's CPU thread count and seeds Python's, NumPy's and torch's global
generators. Library calls never do that. A training run draws dropout and weight
initialisation from torch's global generator, so it runs inside :func:`seeded_rng`,
which seeds the global generators for the run and puts the caller's states back
afterwards.
"""

from __future__ import annotations

import random
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch

from satpose.config import TrainConfig
from satpose.errors import SatposeError
from satpose.training import checkpoint as ckpt


def seed_everything(seed: int) -> None:
    """Seed Python's, NumPy's (legacy global) and torch's (CPU and CUDA) generators."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def configure_process(cfg: TrainConfig) -> None:
    """The process-wide settings a run's config asks for: ``runtime.threads`` torch CPU
    threads (when set) and global seeds from ``cfg.seed``. Called by programs, once,
    before training; never by the library."""
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    seed_everything(cfg.seed)


@contextmanager
def seeded_rng(seed: int) -> Iterator[None]:
    """Run the body with the global generators seeded from ``seed``; on exit they
    hold the states they had on entry, so the caller's process is left as it was.

    The body may replace the states (a resumed run restores its checkpoint's)."""
    saved = ckpt.rng_state()
    seed_everything(seed)
    try:
        yield
    finally:
        ckpt.set_rng_state(saved)


def resolve_device(name: str) -> torch.device:
    """``runtime.device`` (``auto``, ``cpu`` or ``cuda``) as a torch device."""
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise SatposeError("device 'cuda' requested but CUDA is not available")
        return torch.device("cuda")
    return torch.device("cpu")
