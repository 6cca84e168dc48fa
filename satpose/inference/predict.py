"""The predictor over image files, for a shipped model or a run folder (PyTorch) or an
export folder (ONNX Runtime, no torch), loaded by :mod:`satpose.inference.load`: list
the images, read them, run the one pipeline
(:mod:`satpose.inference.pipeline`) batch by batch, write ``OUT.csv`` and ``OUT.json``.

One bad file costs one prediction, not all of them: an image that is missing, not an
image, damaged, truncated or not of the camera's aspect ratio is a :class:`Failure`
(listed in ``OUT.json`` with its reason) and every other image is predicted; ``strict``
stops at the first one instead.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from satpose.data.images import ImageReadError, list_images, read_gray
from satpose.data.validate import check_images, describe_problems
from satpose.errors import SatposeError
from satpose.geometry import Camera
from satpose.inference.pipeline import Pipeline

if TYPE_CHECKING:
    from satpose.inference.load import LoadedModel, ModelSource
    from satpose.spacecraft import Spacecraft

__all__ = [
    "Failure",
    "PredictRun",
    "Prediction",
    "Predictor",
    "list_images",
    "predict_files",
    "train_matcher",
    "write_predictions",
]


@dataclass
class Prediction:
    """One image's result: attitude ``q`` (q_vbs2tango, scalar first), position ``r``
    (metres, camera frame), the detector's box (full-image pixels) and timings (ms);
    ``confidence`` and ``flagged``: for a model with a ``calibration.json``
    (:mod:`satpose.inference.confidence`) the confidence is 1 minus the calibrated
    probability that the attitude is more than 10 deg off, and ``flagged`` marks the
    poses likely that wrong; without one the confidence is the detector's (NaN when it
    gives none); either way ``flagged`` also marks no spacecraft found or an unreadable
    detector output (:class:`satpose.inference.pipeline.Detections`)."""

    q: np.ndarray
    r: np.ndarray
    box: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    filename: str = ""
    confidence: float = float("nan")
    flagged: bool = False
    #: which method gave the pose (transformer, keypoints, fused, or failed), and with
    #: the keypoint head the keypoints (K, 2) in image pixels, their confidences and
    #: the PnP pose's RMS reprojection error (px)
    method: str = ""
    keypoints: np.ndarray | None = None
    keypoint_confidence: np.ndarray | None = None
    reproj_px: float = float("nan")
    #: the box of the keypoints projected under a PnP pose (None without one)
    box_pose: np.ndarray | None = None


@dataclass(frozen=True)
class Failure:
    """An image that gave no prediction: its file name, its path and why."""

    filename: str
    path: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


@dataclass
class PredictRun:
    """What :func:`predict_files` did: the predictions, the failures, the files written."""

    predictions: list[Prediction]
    failed: list[Failure]
    written: list[Path]


def train_matcher(folder: str | Path | ModelSource):
    """The histogram matcher onto the training images (``--hist-match``) recorded in a
    run folder, a shipped model or an export folder
    (:func:`satpose.inference.load.histogram_matcher`)."""
    from satpose.inference.load import histogram_matcher, resolve_model

    return histogram_matcher(resolve_model(folder))


class Predictor:
    """A pipeline with its camera and histogram matcher, over images and image files.

    >>> p = Predictor.load("runs/quick")               # doctest: +SKIP
    >>> [pred] = p.predict([gray_uint8_image])         # doctest: +SKIP
    """

    def __init__(self, pipeline: Pipeline, camera: Camera, matcher=None) -> None:
        self.pipeline, self.camera, self.matcher = pipeline, camera, matcher

    @classmethod
    def from_run(
        cls, run: Path, *, device: str = "cpu", camera: Camera | None = None, matcher=None
    ) -> Predictor:
        """A run folder's best networks on PyTorch."""
        from satpose.inference.torch_backend import load_run

        pipe, _, run_cam = load_run(run, device)
        return cls(pipe, camera if camera is not None else run_cam, matcher)

    @classmethod
    def from_export(
        cls, folder: Path, *, camera: Camera | None = None, matcher=None, threads=None
    ) -> Predictor:
        """An export folder's networks on ONNX Runtime."""
        from satpose.inference.onnx_backend import load_export

        pipe, info = load_export(folder, threads=threads)
        return cls(pipe, camera if camera is not None else info.camera, matcher)

    @classmethod
    def from_loaded(cls, loaded: LoadedModel, *, camera: Camera | None = None) -> Predictor:
        """The predictor of a :func:`~satpose.inference.load.load_pipeline` result, on
        ``camera`` (default: the one recorded with the model)."""
        cam = camera if camera is not None else loaded.camera
        return cls(loaded.pipeline, cam, loaded.matcher)

    @classmethod
    def load(
        cls,
        path: str | Path | ModelSource,
        *,
        device: str = "cpu",
        camera: Camera | None = None,
        hist_match: bool = False,
        threads: int | None = None,
        tta: bool | None = None,
    ) -> Predictor:
        """A shipped model, a run folder (PyTorch on ``device``) or an export folder
        (ONNX Runtime, no torch import), resolved once
        (:func:`~satpose.inference.load.load_pipeline`); ``hist_match`` loads the
        training histogram's matcher; ``tta`` turns test-time augmentation on or off
        (None: as the model's settings say,
        :meth:`~satpose.inference.pipeline.PipelineSettings.with_tta`)."""
        from satpose.inference.load import load_pipeline

        kw = dict(device=device, hist_match=hist_match, threads=threads, tta=tta)
        return cls.from_loaded(load_pipeline(path, **kw), camera=camera)

    def infer(self, images: Sequence[np.ndarray]) -> dict[str, np.ndarray]:
        """One batch through the pipeline (see :meth:`Pipeline.infer`)."""
        return self.pipeline.infer(images, self.camera, matcher=self.matcher)

    def predict(self, images: Sequence[np.ndarray], batch_size: int = 16) -> list[Prediction]:
        """Poses of 8-bit gray images; the camera is scaled to each image's size."""
        out: list[Prediction] = []
        for s in range(0, len(images), batch_size):
            res = self.infer(images[s : s + batch_size])
            for i in range(len(res["q"])):
                timings = {
                    "detector_ms": float(res["det_ms"][i]),
                    "pose_ms": float(res["pose_ms"][i]),
                }
                conf, flag = float(res["confidence"][i]), bool(res["flagged"][i])
                pred = Prediction(
                    res["q"][i], res["r"][i], res["box"][i], timings, confidence=conf, flagged=flag
                )
                pred.method = str(res["method"][i]) if "method" in res else ""
                if "keypoints" in res:
                    pred.keypoints = res["keypoints"][i]
                    pred.keypoint_confidence = res["keypoint_confidence"][i]
                    pred.reproj_px = float(res["reproj_px"][i])
                if "box_pose" in res and np.isfinite(res["box_pose"][i]).all():
                    pred.box_pose = res["box_pose"][i]
                out.append(pred)
        return out

    def predict_files(
        self,
        paths: Sequence[Path],
        batch_size: int = 16,
        progress: bool = True,
        *,
        failed: list[Failure] | None = None,
    ) -> list[Prediction]:
        """:meth:`predict` on image files, read ``batch_size`` at a time.

        Every file's header is checked first (:func:`satpose.data.validate.check_images`).
        With a ``failed`` list, unusable images are appended to it and the others
        predicted; without one, the first unusable image is a SatposeError."""
        from tqdm.auto import tqdm

        paths = [Path(p) for p in paths]
        bad: dict[str, str] = {}
        for problem in check_images(paths, self.camera):
            if failed is None:
                raise SatposeError(str(problem))
            bad[problem.file] = problem.reason
        name = self.pipeline.backend.name
        results: list[Prediction] = []
        for s in tqdm(
            range(0, len(paths), batch_size), desc=f"predict ({name})", disable=not progress
        ):
            imgs, kept = [], []
            for p in paths[s : s + batch_size]:
                reason = bad.get(str(p))
                if reason is None:
                    try:
                        imgs.append(read_gray(p))
                        kept.append(p)
                        continue
                    except ImageReadError as e:  # decodes badly despite a sound header
                        if failed is None:
                            raise
                        reason = e.reason
                failed.append(Failure(p.name, str(p), reason))  # type: ignore[union-attr]
            for p, r in zip(kept, self.predict(imgs, batch_size=batch_size), strict=True):
                r.filename = p.name
                results.append(r)
        return results


def predict_files(
    model: str | Path | ModelSource,
    images: Sequence[Path],
    out: Path,
    *,
    camera: Camera | None = None,
    hist_match: bool = False,
    device: str = "cpu",
    batch_size: int = 16,
    threads: int | None = None,
    progress: bool = True,
    strict: bool = False,
    tta: bool | None = None,
    domain: str | None = None,
) -> PredictRun:
    """``satpose predict MODEL IMAGES... --out OUT`` for a shipped model, a run or an
    export folder (resolved once, :func:`~satpose.inference.load.load_pipeline`):
    writes OUT.csv (Kelvins 2019 layout; with a SPEED+ ``domain``, ``lightbox`` or
    ``sunlamp``, the 2021 layout) and OUT.json (boxes, timings, failed images).

    Unusable images are listed in ``failed`` and the rest predicted (``strict``: the
    first one is a SatposeError); when no image at all is usable, a SatposeError
    lists them and nothing is written. ``tta``: see :meth:`Predictor.load`."""
    kw = dict(camera=camera, hist_match=hist_match, threads=threads, tta=tta)
    pred = Predictor.load(model, device=device, **kw)
    paths = list_images(images)
    failed: list[Failure] | None = None if strict else []
    results = pred.predict_files(paths, batch_size=batch_size, progress=progress, failed=failed)
    failed = failed or []
    # a pose that could not be estimated (a keypoint-only network whose PnP failed) is
    # listed as failed, never written into the submission as NaN
    posed = []
    for r in results:
        if np.all(np.isfinite(r.q)) and np.all(np.isfinite(r.r)):
            posed.append(r)
        else:
            failed.append(Failure(r.filename, r.filename, f"no pose estimate ({r.method})"))
    results = posed
    if not results:
        raise SatposeError(
            f"none of the {len(paths)} images can be used:\n{describe_problems(failed)}"
        )
    spacecraft = getattr(pred.pipeline.settings, "spacecraft", None)
    written = write_predictions(
        out, results, pred.camera, failed, spacecraft=spacecraft, domain=domain
    )
    return PredictRun(results, failed, written)


def _method_fields(p: Prediction) -> dict:
    """The JSON fields of the pose method (and keypoints, when there are any)."""
    d: dict = {"method": p.method} if p.method else {}
    if p.keypoints is not None:
        d["keypoints"] = [[float(u), float(v)] for u, v in p.keypoints]
        d["keypoint_confidence"] = [float(c) for c in p.keypoint_confidence]
        d["reprojection_px"] = None if math.isnan(p.reproj_px) else p.reproj_px
        d["box_pose"] = None if p.box_pose is None else [float(v) for v in p.box_pose]
    return d


def write_predictions(
    out: Path,
    predictions: Sequence[Prediction],
    camera: Camera,
    failed: Sequence[Failure] = (),
    *,
    spacecraft: Spacecraft | None = None,
    domain: str | None = None,
) -> list[Path]:
    """``OUT.csv`` in the Kelvins 2019 layout (``filename, q1..q4, r1..r3``, no header;
    with a ``domain`` the SPEED+ 2021 layout, ``domain, filename, q1..q4, r1..r3``, so
    that the two domains' files joined end to end are one submission)
    and ``OUT.json`` with the ``spacecraft`` the model is for (name, keypoint count,
    identity; left out when None), boxes, detector confidences and flags, the pose
    method (and with the keypoint head the keypoints, their confidences and the
    reprojection error), timings and the ``failed`` images (file name, path, reason).
    ``out`` may be given with or without a ``.csv`` / ``.json`` suffix. Both are written
    atomically."""
    from satpose.data.submission import SPEEDPLUS_DOMAINS, SubmissionRow, write_submission
    from satpose.fileio import atomic_write_text

    out = Path(out)
    base = out.with_suffix("") if out.suffix.lower() in (".csv", ".json") else out
    csv_path, json_path = base.with_name(base.name + ".csv"), base.with_name(base.name + ".json")
    if domain is not None and domain not in SPEEDPLUS_DOMAINS:
        raise SatposeError(f"domain {domain!r}: one of {', '.join(SPEEDPLUS_DOMAINS)}")
    rows = [SubmissionRow(p.filename, p.q, p.r, domain) for p in predictions]
    write_submission(csv_path, rows, challenge="speed" if domain is None else "speedplus")
    doc: dict = {"camera": camera.to_dict()}
    if spacecraft is not None:
        doc["spacecraft"] = {
            "name": spacecraft.name,
            "keypoints": spacecraft.n_keypoints,
            "identity": spacecraft.identity,
        }
    doc |= {
        "predictions": [
            {
                "filename": p.filename,
                "q": [float(v) for v in p.q],
                "r": [float(v) for v in p.r],
                "box": [float(v) for v in p.box],
                "confidence": None if math.isnan(p.confidence) else p.confidence,
                "flagged": p.flagged,
                **_method_fields(p),
                "timings_ms": p.timings,
            }
            for p in predictions
        ],
        "failed": [{"filename": f.filename, "path": f.path, "reason": f.reason} for f in failed],
    }
    atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
    return [csv_path, json_path]
