"""The PyTorch backend of :mod:`satpose.inference.pipeline`: a run's two networks as
numpy callables, and the pipeline of a run folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import read_json
from satpose.geometry import Camera
from satpose.inference.pipeline import Backend, Pipeline, PipelineSettings


def torch_backend(detector, pose_net, device="cpu", *, amp: bool = False) -> Backend:
    """``detector`` and ``pose_net`` (torch modules, used as they are: call ``eval()``
    first) on ``device``; ``amp`` autocasts on CUDA only."""
    import torch

    dev = torch.device(device)
    use_amp = bool(amp) and dev.type == "cuda"

    def detect(x: np.ndarray) -> np.ndarray:
        with torch.no_grad(), torch.autocast(dev.type, enabled=use_amp):
            return detector(torch.from_numpy(x).to(dev)).float().cpu().numpy()

    def pose(x: np.ndarray) -> dict[str, np.ndarray]:
        with torch.no_grad(), torch.autocast(dev.type, enabled=use_amp):
            out = pose_net(torch.from_numpy(x).to(dev))
        return {k: v.float().cpu().numpy() for k, v in out.items()}

    return Backend(detect, pose, name="torch")


def torch_pipeline(
    detector, pose_net, cfg, device="cpu", *, amp: bool = False, spacecraft=None
) -> Pipeline:
    """The pipeline of two torch networks with the settings of config ``cfg``, for
    ``spacecraft`` (default Tango)."""
    return Pipeline(
        torch_backend(detector, pose_net, device, amp=amp),
        PipelineSettings.from_config(cfg, spacecraft),
    )


def run_spacecraft(folder: Path, cfg):
    """The spacecraft of a run (or shipped model) folder (Tango without a
    ``spacecraft.json``); a one-line SatposeError when its keypoint count is not the
    pose network's."""
    from satpose.spacecraft import SPACECRAFT_FILE, read_spacecraft

    sc = read_spacecraft(folder)
    k = cfg.model.pose.keypoints.n_keypoints
    if "keypoints" in cfg.model.pose.heads and sc.n_keypoints != k:
        raise SatposeError(
            f"{Path(folder) / SPACECRAFT_FILE}: {sc.n_keypoints} keypoints, but the run's "
            f"pose network has {k} keypoint heatmaps"
        )
    return sc


def run_camera(run: Path) -> Camera:
    """The camera recorded in ``RUN/dataset.json`` at training time."""
    path = Path(run) / "dataset.json"
    d = read_json(path)
    try:
        return Camera.from_dict(d["camera"])
    except (ValueError, KeyError, TypeError) as e:
        raise SatposeError(f"{path}: not a satpose dataset record ({e!r})") from None


def load_networks(run: Path, cfg, device, *, channels_last: bool | None = None):
    """The best detector and pose network of a run, in eval mode on ``device``, in the
    memory order of ``channels_last`` (default: the config's ``runtime.channels_last``)."""
    from satpose.model.backbone import memory_format
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import load_state_dict_checked, load_weights

    run = Path(run)
    fmt = memory_format(cfg.runtime.channels_last if channels_last is None else channels_last)
    nets = []
    for kind, make, mcfg in (
        ("detector", create_detector, cfg.model.detector),
        ("pose", create_pose_net, cfg.model.pose),
    ):
        path = run / f"{kind}.safetensors"
        state, _ = load_weights(path, kind=kind)
        net = make(mcfg)
        load_state_dict_checked(net, state, path)
        nets.append(net.to(device, memory_format=fmt).eval())
    return nets[0], nets[1]


def run_pipeline(folder: Path, device: str = "cpu"):
    """``(pipeline, config, camera)`` of a run folder's best networks, the folder taken
    as it is (:func:`satpose.inference.load.load_pipeline` resolves names first)."""
    from satpose.config import load_config

    folder = Path(folder)
    cfg = load_config(folder / "config.yaml")
    spacecraft = run_spacecraft(folder, cfg)
    det, pose = load_networks(folder, cfg, device)
    pipe = torch_pipeline(det, pose, cfg, device, spacecraft=spacecraft)
    return pipe, cfg, run_camera(folder)


def load_run(run: str | Path, device: str = "cpu"):
    """``(pipeline, config, camera)`` of a run folder's best networks (or of the shipped
    model of that name, :mod:`satpose.zoo`); an export folder is a SatposeError (it
    loads with :func:`satpose.inference.load.load_pipeline`)."""
    from satpose.inference.load import resolve_model

    source = resolve_model(run)
    if source.kind == "export":
        raise SatposeError(
            f"{source.folder}: an ONNX export folder, not a run folder "
            "(load it with satpose.inference.load.load_pipeline)"
        )
    return run_pipeline(source.folder, device)
