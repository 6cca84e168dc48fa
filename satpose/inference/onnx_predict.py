"""Torch-free inference on a ``satpose export`` folder: ONNX Runtime + numpy + OpenCV.

The export folder (``satpose export RUN --onnx OUT``) holds::

    OUT/detector.onnx         image (B, 1, h, w) in [0, 1] -> box (B, 4), normalised
    OUT/pose.onnx             crop (B, 1, H, W) in [0, 1] -> t (B, 3), q (B, 4)
    OUT/satpose_export.json   camera, input sizes, crop scale, pose parameterisation
    OUT/train_histogram.json  the training images' histogram (for --hist-match), if any

Two networks rather than one graph: the detector's refinement passes
(``refine_passes`` in the JSON) run it again on full-resolution windows about its
box (:func:`satpose.inference.predict.detect_boxes`, torch-free, shared with the
PyTorch path), and between the networks the crop is cut from the full-size
image about the detected box, with the same numpy / OpenCV functions as the PyTorch
path (:mod:`satpose.data.preprocess`), and the network outputs are decoded with
:mod:`satpose.model.pose_param`. This module mirrors
:func:`satpose.inference.predict.infer_batch` step for step and never imports torch.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from satpose.errors import SatposeError
from satpose.geometry import Camera

EXPORT_FILE = "satpose_export.json"
EXPORT_FORMAT = "satpose-onnx"
EXPORT_VERSION = 1
#: The pose parameterisation the pose network regresses (see satpose.model.pose_param).
POSE_PARAM = "crop-relative (du, dv, log_s) translation, allocentric unit quaternion"


def is_export(path: str | Path) -> bool:
    """Whether ``path`` is a ``satpose export`` folder (rather than a run folder)."""
    return (Path(path) / EXPORT_FILE).is_file()


def camera_from_dict(d: dict) -> Camera:
    """A camera from ``satpose.inference.predict.camera_to_dict``'s fields."""
    return Camera.from_dict(d)


@dataclass(frozen=True)
class ExportInfo:
    """The contents of ``satpose_export.json``."""

    folder: Path
    detector_file: Path
    pose_file: Path
    detector_input: tuple[int, int]  # (height, width)
    pose_input: tuple[int, int]  # (height, width)
    crop_scale: float
    camera: Camera
    histogram_file: Path | None
    refine_passes: int = 0  # coarse-to-fine detector passes (absent in older exports: 0)
    refine_scale: float = 2.0

    @property
    def crop_wh(self) -> tuple[int, int]:
        return int(self.pose_input[1]), int(self.pose_input[0])

    @classmethod
    def read(cls, folder: str | Path) -> ExportInfo:
        folder = Path(folder)
        path = folder / EXPORT_FILE
        try:
            d = json.loads(path.read_text())
        except OSError as e:
            raise SatposeError(f"{path}: cannot read ({e.strerror or e})") from None
        except ValueError as e:
            raise SatposeError(f"{path}: not valid JSON ({e})") from None
        if d.get("format") != EXPORT_FORMAT:
            raise SatposeError(f"{path}: not a satpose ONNX export (format {d.get('format')!r})")
        if int(d.get("version", 0)) > EXPORT_VERSION:
            raise SatposeError(
                f"{path}: export version {d['version']} is newer than this satpose reads "
                f"({EXPORT_VERSION}); upgrade satpose"
            )
        try:
            det = folder / d["detector"]["file"]
            pose = folder / d["pose"]["file"]
            hist = d.get("train_histogram")
            info = cls(
                folder,
                det,
                pose,
                tuple(int(v) for v in d["detector"]["input_size"]),
                tuple(int(v) for v in d["pose"]["input_size"]),
                float(d["crop_scale"]),
                camera_from_dict(d["camera"]),
                folder / hist if hist else None,
                int(d["detector"].get("refine_passes", 0)),
                float(d["detector"].get("refine_scale", 2.0)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise SatposeError(f"{path}: missing or bad field ({e!r})") from None
        for f in (info.detector_file, info.pose_file):
            if not f.is_file():
                raise SatposeError(f"{f}: missing (named in {path.name})")
        return info


# The two detector helpers below are numpy copies of satpose.model.detector's
# (that module imports torch); tests/test_export.py checks that they agree.


def detector_input(img: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """Full float image ``(H, W)`` resized (area) to the detector's ``(h, w)``."""
    h, w = input_size
    return cv2.resize(np.asarray(img, dtype=np.float32), (w, h), interpolation=cv2.INTER_AREA)


def boxes_from_normalized(box_n: np.ndarray, width: int, height: int) -> np.ndarray:
    """Normalised boxes ``(..., 4)`` back to pixels of an image ``width x height``."""
    scale = np.array([width, height, width, height], dtype=np.float64)
    return np.asarray(box_n, dtype=np.float64) * scale - 0.5


def _session(path: Path, threads: int | None, providers: Sequence[str] | None):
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


class OnnxPredictor:
    """Detector + pose network of an export folder on ONNX Runtime.

    >>> p = OnnxPredictor.load("export/")            # doctest: +SKIP
    >>> [pred] = p.predict([gray_uint8_image])       # doctest: +SKIP
    """

    def __init__(
        self,
        info: ExportInfo,
        *,
        camera: Camera | None = None,
        matcher=None,
        threads: int | None = None,
        providers: Sequence[str] | None = None,
    ) -> None:
        self.info = info
        self.camera = camera if camera is not None else info.camera
        self.matcher = matcher
        self.detector = _session(info.detector_file, threads, providers)
        self.pose = _session(info.pose_file, threads, providers)

    @classmethod
    def load(cls, folder: str | Path, **kwargs) -> OnnxPredictor:
        return cls(ExportInfo.read(folder), **kwargs)

    def train_matcher(self):
        """The histogram matcher onto the training images (``--hist-match``)."""
        from satpose.data.preprocess import HistogramMatcher

        path = self.info.histogram_file
        if path is None or not path.is_file():
            raise SatposeError(f"{self.info.folder}: the export holds no training histogram")
        try:
            return HistogramMatcher.from_dict(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError) as e:
            raise SatposeError(f"{path}: not a histogram record ({e})") from None

    def infer(self, images: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
        """Poses of 8-bit gray images: ``q (N, 4)``, ``r (N, 3)``, ``box (N, 4)`` and the
        per-image ``det_ms`` / ``pose_ms`` (as :func:`~satpose.inference.predict.infer_batch`)."""
        from satpose.data.preprocess import apply_crop, crop_window, to_float
        from satpose.inference.predict import decode_batch, detect_boxes

        n = len(images)
        if n == 0:
            return {
                "q": np.zeros((0, 4)),
                "r": np.zeros((0, 3)),
                "box": np.zeros((0, 4)),
                "box_coarse": np.zeros((0, 4)),
            }
        imgs = [self.matcher(im) if self.matcher is not None else np.asarray(im) for im in images]
        for im in imgs:
            if im.ndim != 2 or im.dtype != np.uint8:
                raise SatposeError(f"expected 8-bit grayscale images, got {im.dtype} {im.shape}")
        t0 = time.perf_counter()

        def run_detector(x: np.ndarray) -> np.ndarray:
            return self.detector.run(None, {"image": x.astype(np.float32)})[0]

        boxes, coarse = detect_boxes(
            run_detector,
            imgs,
            self.info.detector_input,
            self.info.refine_passes,
            self.info.refine_scale,
        )
        t1 = time.perf_counter()
        crops = [crop_window(b, self.info.crop_wh, scale=self.info.crop_scale) for b in boxes]
        pose_in = np.stack([to_float(apply_crop(im, c)) for im, c in zip(imgs, crops, strict=True)])
        t_par, q_par = self.pose.run(["t", "q"], {"image": pose_in[:, None].astype(np.float32)})
        t_par, q_par = t_par.astype(np.float64), q_par.astype(np.float64)
        q, r = decode_batch(t_par, q_par, imgs, crops, self.camera)
        t2 = time.perf_counter()
        return {
            "q": q,
            "r": r,
            "box": boxes,
            "box_coarse": coarse,
            "det_ms": np.full(n, 1e3 * (t1 - t0) / n),
            "pose_ms": np.full(n, 1e3 * (t2 - t1) / n),
        }

    def predict(self, images: Sequence[np.ndarray], batch_size: int = 16) -> list:
        """:class:`~satpose.inference.predict.Prediction` per 8-bit gray image."""
        from satpose.inference.predict import Prediction

        out = []
        for s in range(0, len(images), batch_size):
            res = self.infer(images[s : s + batch_size])
            for i in range(len(res["q"])):
                timings = {
                    "detector_ms": float(res["det_ms"][i]),
                    "pose_ms": float(res["pose_ms"][i]),
                }
                out.append(Prediction(res["q"][i], res["r"][i], res["box"][i], timings))
        return out


def predict_files(
    export: str | Path,
    images: Sequence[Path],
    out: Path,
    *,
    camera: Camera | None = None,
    hist_match: bool = False,
    batch_size: int = 16,
    threads: int | None = None,
    progress: bool = True,
) -> tuple[int, list[Path]]:
    """``satpose predict EXPORT IMAGES... --out OUT`` on ONNX Runtime: writes OUT.csv
    (Kelvins 2019 layout) and OUT.json (boxes, timings); returns (count, written files)."""
    from tqdm.auto import tqdm

    from satpose.data.images import list_images, read_gray
    from satpose.inference.predict import write_predictions

    pred = OnnxPredictor.load(export, camera=camera, threads=threads)
    if hist_match:
        pred.matcher = pred.train_matcher()
    paths = list_images(images)
    results = []
    for s in tqdm(range(0, len(paths), batch_size), desc="predict (onnx)", disable=not progress):
        chunk = paths[s : s + batch_size]
        for p, r in zip(chunk, pred.predict([read_gray(p) for p in chunk]), strict=True):
            r.filename = p.name
            results.append(r)
    return len(results), write_predictions(out, results, pred.camera)
