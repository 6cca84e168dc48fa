"""The ONNX Runtime backend of :mod:`satpose.inference.pipeline`, on a ``satpose
export`` folder: onnxruntime + numpy + OpenCV, never torch.

The export folder (``satpose export RUN --onnx OUT``) holds::

    OUT/detector.onnx         image (B, 1, h, w) in [0, 1] -> box (B, 4), normalised
                              (B, 5) with the confidence after it (edge_detector)
    OUT/pose.onnx             crop (B, 1, H, W) in [0, 1] -> t (B, 3), q (B, 4) and/or
                              heatmaps (B, K, h, w) (the network's heads)
    OUT/satpose_export.json   camera, input sizes, refinement passes, crop scale,
                              pose parameterisation, test-time augmentation and the
                              decoding's thresholds (pose.decoding; absent in older
                              exports: the defaults)
    OUT/train_histogram.json  the training images' histogram (for --hist-match), if any
    OUT/spacecraft.json       the object the model is for (absent in older exports: Tango)

Two networks rather than one graph: between them the pipeline resizes, cuts the
refinement windows and the crop and decodes, with the same numpy / OpenCV code as
the PyTorch backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import read_json
from satpose.geometry import Camera
from satpose.inference.pipeline import Backend, Pipeline, PipelineSettings
from satpose.spacecraft import read_spacecraft

EXPORT_FILE = "satpose_export.json"
EXPORT_FORMAT = "satpose-onnx"
EXPORT_VERSION = 1
#: The pose parameterisation the pose network regresses (see satpose.model.pose_param).
POSE_PARAM = "crop-relative (du, dv, log_s) translation, allocentric unit quaternion"
#: The pose network's possible named outputs, in the order of the ONNX graph's outputs
#: (``t`` and ``q`` from the transformer head, ``heatmaps`` from the keypoint head).
POSE_OUTPUTS = ("t", "q", "heatmaps")


def is_export(path: str | Path) -> bool:
    """Whether ``path`` is a ``satpose export`` folder (rather than a run folder)."""
    return (Path(path) / EXPORT_FILE).is_file()


@dataclass(frozen=True)
class ExportInfo:
    """The contents of ``satpose_export.json``."""

    folder: Path
    detector_file: Path
    pose_file: Path
    settings: PipelineSettings
    camera: Camera
    histogram_file: Path | None

    @classmethod
    def read(cls, folder: str | Path) -> ExportInfo:
        folder = Path(folder)
        path = folder / EXPORT_FILE
        d = read_json(path)
        if d.get("format") != EXPORT_FORMAT:
            raise SatposeError(f"{path}: not a satpose ONNX export (format {d.get('format')!r})")
        if int(d.get("version", 0)) > EXPORT_VERSION:
            raise SatposeError(
                f"{path}: export version {d['version']} is newer than this satpose reads "
                f"({EXPORT_VERSION}); upgrade satpose"
            )
        try:
            hist = d.get("train_histogram")
            info = cls(
                folder,
                folder / d["detector"]["file"],
                folder / d["pose"]["file"],
                PipelineSettings.from_export(d, read_spacecraft(folder)),
                Camera.from_dict(d["camera"]),
                folder / hist if hist else None,
            )
        except (KeyError, TypeError, ValueError) as e:
            raise SatposeError(f"{path}: missing or bad field ({e!r})") from None
        for f in (info.detector_file, info.pose_file):
            if not f.is_file():
                raise SatposeError(f"{f}: missing (named in {path.name})")
        return info


def session(path: Path, threads: int | None = None, providers: Sequence[str] | None = None):
    """An ONNX Runtime session on ``path`` (all graph optimisations; ``threads``
    intra-op threads when given)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads is not None:
        so.intra_op_num_threads = int(threads)
        so.inter_op_num_threads = 1
    try:
        return ort.InferenceSession(
            str(path), so, providers=list(providers or ["CPUExecutionProvider"])
        )
    except Exception as e:  # noqa: BLE001 - onnxruntime raises its own exception types
        raise SatposeError(f"{path}: ONNX Runtime cannot load it ({e})") from None


def onnx_backend(detector_session, pose_session) -> Backend:
    """Two ONNX Runtime sessions (input ``image``) as a pipeline backend."""

    def detect(x: np.ndarray) -> np.ndarray:
        return detector_session.run(None, {"image": x.astype(np.float32)})[0]

    names = [o.name for o in pose_session.get_outputs()]

    def pose(x: np.ndarray) -> dict[str, np.ndarray]:
        out = pose_session.run(names, {"image": x.astype(np.float32)})
        return dict(zip(names, out, strict=True))

    return Backend(detect, pose, name="onnxruntime")


def load_export(
    folder: str | Path, *, threads: int | None = None, providers: Sequence[str] | None = None
) -> tuple[Pipeline, ExportInfo]:
    """The pipeline of an export folder on ONNX Runtime, and the folder's metadata."""
    info = ExportInfo.read(folder)
    backend = onnx_backend(
        session(info.detector_file, threads, providers), session(info.pose_file, threads, providers)
    )
    return Pipeline(backend, info.settings), info
