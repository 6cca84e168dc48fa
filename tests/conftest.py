"""Shared test settings: one torch thread (two threads slow down badly when another
process holds a core) and a headless matplotlib."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_configure(config) -> None:  # noqa: ARG001
    try:
        import torch
    except ImportError:
        return
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    # Load triton (through torch._dynamo, which torchvision and timm import) before
    # any test creates an OpenGL context: importing it after Mesa's llvmpipe is
    # loaded in the same process crashes with a segmentation fault.
    import torch._dynamo  # noqa: F401


# -- Synthetic datasets (satpose render), built once per test session ----------------------
@pytest.fixture(scope="session")
def speed_dataset(tmp_path_factory):
    """A SPEED-layout synthetic set: 24 train + 8 test images at 320x200, seed 0."""
    from satpose.render import render_dataset

    root = tmp_path_factory.mktemp("speed_synthetic")
    return render_dataset(
        root, n_train=24, n_test=8, layout="speed", size=(320, 200), seed=0, progress=False
    )


@pytest.fixture(scope="session")
def speedplus_dataset(tmp_path_factory):
    """A SPEED+-layout synthetic set at 320x200, seed 0: synthetic/train (12),
    synthetic/validation (4) and lightbox/test (6, the shifted domain)."""
    from satpose.render import render_dataset

    root = tmp_path_factory.mktemp("speedplus_synthetic")
    return render_dataset(
        root,
        n_train=12,
        n_val=4,
        n_test=6,
        layout="speedplus",
        size=(320, 200),
        seed=0,
        progress=False,
    )
