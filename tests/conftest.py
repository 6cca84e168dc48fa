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


# -- Tiny training configs (a few seconds per run on one CPU thread) ---------------------
#: Overrides that make the quick preset tiny enough for tests (training, tuning, export).
TINY_TRAIN = {
    "model.pose.backbone": "tinynet_e",
    "model.pose.input_size": [48, 48],
    "model.pose.d_model": 16,
    "model.pose.nhead": 2,
    "model.pose.num_encoder_layers": 1,
    "model.pose.num_decoder_layers": 1,
    "model.pose.dim_feedforward": 32,
    "model.pose.head_hidden": 32,
    "model.pose.num_queries": 2,
    "model.detector.backbone": "tinynet_e",
    "model.detector.input_size": [48, 80],
    "model.detector.channels": 16,
    "data.batch_size": 2,
    "data.workers": 0,
    "data.augment.photometric_p": 0.0,
    "optim.epochs": 2,
    "runtime.device": "cpu",
    "runtime.minutes": None,
}


@pytest.fixture(scope="session")
def tiny_overrides() -> dict:
    """A copy of :data:`TINY_TRAIN`, the overrides that make the quick preset tiny."""
    return dict(TINY_TRAIN)


@pytest.fixture(scope="session")
def tiny_config():
    """``make(**extra) -> TrainConfig``: the quick preset with :data:`TINY_TRAIN` and ``extra``."""
    from satpose.config import apply_overrides, load_preset

    def make(**extra):
        return apply_overrides(load_preset("quick"), {**TINY_TRAIN, **extra})

    return make


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, tiny_config):
    """``(dataset, run folder)``: a one-epoch tiny run on a SPEED+-layout example set at
    128x80 (synthetic/train 4, synthetic/validation 3, lightbox/test 3)."""
    pytest.importorskip("torch")
    pytest.importorskip("timm")
    from satpose.data.example import write_example_dataset
    from satpose.training.api import train

    base = tmp_path_factory.mktemp("tiny_run")
    data = write_example_dataset(
        base / "ds", layout="speedplus", n_train=4, n_test=3, size=(128, 80)
    )
    run = base / "run"
    train(data, run, tiny_config(**{"optim.epochs": 1}), progress=False)
    return data, run
