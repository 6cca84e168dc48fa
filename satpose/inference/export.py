"""``satpose export RUN --onnx OUT``: the run's detector and pose network as two ONNX
files plus the metadata that :mod:`satpose.inference.onnx_backend` needs to run them
without torch (see that module for the folder layout).

Exporter: torch's ``torch.export``-based ONNX exporter (``dynamo=True``, the default
since PyTorch 2.9), with a dynamic batch axis and the weights inside each file. The
TorchScript exporter (``exporter="torchscript"``) is kept as a fallback: it exports
this model too, several times faster (5 s against 48 s for the tests' tiny
networks), but PyTorch has deprecated it.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import atomic_path, atomic_write_text
from satpose.inference.onnx_backend import (
    EXPORT_FILE,
    EXPORT_FORMAT,
    EXPORT_VERSION,
    POSE_OUTPUTS,
    POSE_PARAM,
)
from satpose.inference.pipeline import PipelineSettings

Exporter = Literal["dynamo", "torchscript"]


@dataclass(frozen=True)
class ExportResult:
    files: list[Path]
    max_abs_diff: float | None  # ONNX Runtime vs PyTorch on random inputs (network outputs)
    exporter: str


def _export_one(module, example, path: Path, outputs: list[str], opset: int, exporter: str):
    """Export ``module`` to ``path`` atomically (temp file in the same folder, then
    os.replace); input ``image``, the batch axis dynamic."""
    import torch

    kwargs: dict = {"input_names": ["image"], "output_names": outputs, "opset_version": opset}
    if exporter == "dynamo":
        batch = torch.export.Dim("batch", min=1, max=4096)
        kwargs |= {
            "dynamo": True,
            "external_data": False,
            "dynamic_shapes": ({0: batch},),
            "verbose": False,
        }
    else:
        axes = {"image": {0: "batch"}, **{o: {0: "batch"} for o in outputs}}
        kwargs |= {"dynamo": False, "dynamic_axes": axes}
    # The TorchScript tracer records what runs: without autograd, PyTorch's transformer
    # layers take a fused fast path that has no ONNX form, so it traces with autograd on.
    grad = torch.enable_grad() if exporter == "torchscript" else torch.no_grad()
    with (
        grad,
        atomic_path(path) as tmp,
        warnings.catch_warnings(),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (example,), str(tmp), **kwargs)


#: What each named output of the pose network holds (satpose_export.json).
OUTPUT_DOCS = {
    "t": "(B, 3) du, dv, log_s",
    "q": "(B, 4) allocentric, scalar first",
    "heatmaps": "(B, K, h, w) keypoint logits (K: spacecraft.json's keypoints), "
    "stride = crop width / w",
}


def _pose_outputs(pose_net, input_size) -> tuple:
    """The pose network with a tuple output instead of a dict (ONNX outputs), and the
    names of its outputs (those of :data:`POSE_OUTPUTS` it has, in that order)."""
    import torch

    with torch.no_grad():
        have = pose_net(torch.zeros(1, 1, *input_size))
    names = [k for k in POSE_OUTPUTS if k in have]

    class PoseOutputs(torch.nn.Module):
        def __init__(self, net) -> None:
            super().__init__()
            self.net = net

        def forward(self, x):
            out = self.net(x)
            return tuple(out[k] for k in names)

    return PoseOutputs(pose_net).eval(), names


def _has_confidence(det, input_size) -> bool:
    """Whether the detector's output carries a confidence column (``(B, 5)``)."""
    import torch

    with torch.no_grad():
        return det(torch.zeros(1, 1, *input_size)).shape[-1] == 5


def _max_diff(det, pose, names, info, n: int = 2, seed: int = 0) -> float:
    """Largest |ONNX Runtime - PyTorch| over both networks' outputs on random inputs."""
    import torch

    from satpose.inference.onnx_backend import session

    s = info.settings
    g = torch.Generator().manual_seed(seed)
    xd = torch.rand(n, 1, *s.detector_input, generator=g)
    xp = torch.rand(n, 1, *s.pose_input, generator=g)
    with torch.no_grad():
        ref = [det(xd).numpy(), *(v.numpy() for v in pose(xp))]
    got = session(info.detector_file, 1).run(None, {"image": xd.numpy()})
    got += session(info.pose_file, 1).run(list(names), {"image": xp.numpy()})
    return float(max(np.abs(a - b).max() for a, b in zip(got, ref, strict=True)))


def _spacecraft_entry(spacecraft) -> dict:
    """``satpose_export.json``'s ``spacecraft``: its file, name, keypoint count, identity."""
    from satpose.spacecraft import SPACECRAFT_FILE

    return {
        "file": SPACECRAFT_FILE,
        "name": spacecraft.name,
        "keypoints": spacecraft.n_keypoints,
        "identity": spacecraft.identity,
    }


def export_run(
    run: str | Path,
    out: str | Path,
    *,
    opset: int = 18,
    exporter: Exporter = "dynamo",
    check: bool = True,
) -> ExportResult:
    """Export ``run``'s best detector and pose network to ``out`` (created) with the
    metadata and the training histogram; ``check`` compares ONNX Runtime with PyTorch."""
    import torch

    from satpose.config import load_config
    from satpose.inference.onnx_backend import ExportInfo
    from satpose.inference.torch_backend import load_networks, run_camera, run_spacecraft
    from satpose.spacecraft import write_spacecraft
    from satpose.zoo import resolve_run

    run, out = resolve_run(run), Path(out)
    if not run.is_dir():
        raise SatposeError(f"{run}: run folder not found")
    if exporter not in ("dynamo", "torchscript"):
        raise SatposeError(f"{exporter!r}: unknown exporter (dynamo or torchscript)")
    cfg = load_config(run / "config.yaml")
    camera = run_camera(run)
    spacecraft = run_spacecraft(run, cfg)
    det, pose = load_networks(run, cfg, "cpu")
    settings = PipelineSettings.from_config(cfg, spacecraft)
    det_size, pose_size = settings.detector_input, settings.pose_input
    pose_t, names = _pose_outputs(pose, pose_size)
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "detector.onnx", out / "pose.onnx"]
    _export_one(det, torch.rand(2, 1, *det_size), files[0], ["box"], opset, exporter)
    _export_one(pose_t, torch.rand(2, 1, *pose_size), files[1], names, opset, exporter)
    for extra in (run / "train_histogram.json", run / "calibration.json"):
        if extra.is_file():  # copied whole, then renamed
            shutil.copyfile(extra, out / f".{extra.name}.tmp")
            os.replace(out / f".{extra.name}.tmp", out / extra.name)
            files.append(out / extra.name)
    files.append(write_spacecraft(out, spacecraft))  # Tango's too: no guess left to readers
    hist = run / "train_histogram.json"
    meta = {
        "format": EXPORT_FORMAT,
        "version": EXPORT_VERSION,
        "run": run.resolve().name,
        "exporter": exporter,
        "opset": opset,
        "torch": torch.__version__,
        "detector": {
            "file": files[0].name,
            "input": "image (B, 1, h, w) float32 in [0, 1]: the whole image, area-resized, "
            "then (refinement passes) the window about the previous box",
            "input_size": list(det_size),
            "output": "box (B, 4): x_min, y_min, x_max, y_max normalised, x_n = (u + 0.5) / W"
            + (", then the confidence in [0, 1] (B, 5)" if _has_confidence(det, det_size) else ""),
            "refine_passes": settings.refine_passes,
            "refine_scale": settings.refine_scale,
            "min_confidence": settings.min_confidence,
            "tta_flips": settings.detector_flips,
        },
        "pose": {
            "file": files[1].name,
            "input": "image (B, 1, H, W) float32 in [0, 1]: the crop about the detected box",
            "input_size": list(pose_size),
            "outputs": {k: OUTPUT_DOCS[k] for k in names},
            "tta_turns": settings.pose_turns,
            "retry_crop_scales": list(settings.retry_crop_scales),
            "retry_coarse_scales": list(settings.retry_coarse_scales),
            "recrop": settings.recrop,
            "decoding": settings.keypoints.to_dict(),
        },
        "crop_scale": settings.crop_scale,
        "pose_param": POSE_PARAM,
        "camera": camera.to_dict(),
        "train_histogram": hist.name if hist.is_file() else None,
        "spacecraft": _spacecraft_entry(spacecraft),
    }
    atomic_write_text(out / EXPORT_FILE, json.dumps(meta, indent=2) + "\n")
    files.append(out / EXPORT_FILE)
    diff = _max_diff(det, pose_t, names, ExportInfo.read(out)) if check else None
    return ExportResult(files, diff, exporter)
