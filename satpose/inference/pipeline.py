"""The one inference pipeline: detect -> (refinement passes) -> crop -> pose network ->
decode, shared by the PyTorch and the ONNX Runtime backends.

A :class:`Backend` is two callables on float32 batches in [0, 1]: the detector,
``(B, 1, h, w) -> (B, 4)`` boxes normalised to the input's edges, or ``(B, 5)`` with
a confidence in [0, 1] after the box (``edge_detector``), and the pose
network, ``(B, 1, H, W) -> {name: (B, ...)}`` raw outputs (``t`` and ``q`` today).
Everything else, the image resizes, the refinement windows, the crops and the
decoding, is numpy / OpenCV here, so both backends run exactly the same code between
the networks and differ only by the networks' float rounding (about 1e-6).

Decoding is a separate, replaceable step (:attr:`Pipeline.decode`, by default
:func:`satpose.inference.decode.decode_outputs` with the settings' thresholds: the
transformer's pose, keypoints + PnP, or both fused): it maps the pose network's
named outputs, the crops and the cameras to ``q``, ``r`` and what else it reports.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np

from satpose.data.preprocess import to_float
from satpose.errors import SatposeError
from satpose.geometry import Camera
from satpose.geometry.crop import CropTransform, apply_crop, crop_window, detector_input
from satpose.geometry.projection import pose_box
from satpose.inference.decode import KeypointSettings, decode_outputs
from satpose.inference.tta import detect_flipped, pose_rotated
from satpose.spacecraft import Spacecraft, builtin

#: ``decode(outputs, crops, cameras) -> {"q": (N, 4), "r": (N, 3), ...}``: the pose of
#: each image and whatever else the decoding reports (method, keypoints, ...).
Decoder = Callable[[Mapping[str, np.ndarray], Sequence[CropTransform], Sequence[Camera]], dict]


@dataclass(frozen=True)
class PipelineSettings:
    """What the pipeline needs besides the networks: input sizes ``(height, width)``,
    the detector's refinement passes and the crop scale (a run's config or an export's
    JSON), and the test-time augmentation (:mod:`satpose.inference.tta`): the
    detector's inputs also mirrored (``detector_flips``), the pose network's crops
    also turned by ``pose_turns`` quarter-turns (1: none); the second crops where PnP
    failed (``retry_crop_scales``, then ``retry_coarse_scales`` about the coarse
    pass's box) and about each pose's own box (``recrop``), and the
    decoding's thresholds (``keypoints``), as in
    :class:`~satpose.model.config.KeypointHeadConfig`; ``spacecraft``: the object the
    model is for (PnP's body points, the pose boxes; Tango by default)."""

    detector_input: tuple[int, int]
    pose_input: tuple[int, int]
    crop_scale: float
    refine_passes: int = 0
    refine_scale: float = 2.0
    min_confidence: float = 0.25
    detector_flips: bool = False
    pose_turns: int = 1
    retry_crop_scales: tuple[float, ...] = ()
    recrop: bool = False
    retry_coarse_scales: tuple[float, ...] = ()
    keypoints: KeypointSettings = KeypointSettings()
    spacecraft: Spacecraft = field(default_factory=lambda: builtin("tango"))

    def with_tta(self, on: bool | None) -> PipelineSettings:
        """These settings with test-time augmentation on (the detector's mirrors and
        the crops' quarter-turns, half-turns for an oblong crop) or off; ``None``:
        unchanged."""
        if on is None:
            return self
        square = self.pose_input[0] == self.pose_input[1]
        turns = (4 if square else 2) if on else 1
        return replace(self, detector_flips=bool(on), pose_turns=turns)

    @property
    def det_wh(self) -> tuple[int, int]:
        return int(self.detector_input[1]), int(self.detector_input[0])

    @property
    def crop_wh(self) -> tuple[int, int]:
        return int(self.pose_input[1]), int(self.pose_input[0])

    @classmethod
    def from_config(cls, cfg, spacecraft: Spacecraft | None = None) -> PipelineSettings:
        """From a :class:`~satpose.config.TrainConfig` (and the run's spacecraft,
        default Tango)."""
        d = cfg.model.detector
        return cls(
            tuple(int(v) for v in d.input_size),
            tuple(int(v) for v in cfg.model.pose.input_size),
            float(cfg.data.crop_scale),
            int(d.refine_passes),
            float(d.refine_scale),
            float(d.min_confidence),
            bool(d.tta_flips),
            int(cfg.model.pose.keypoints.tta_turns),
            tuple(float(v) for v in cfg.model.pose.keypoints.retry_crop_scales),
            bool(cfg.model.pose.keypoints.recrop),
            tuple(float(v) for v in cfg.model.pose.keypoints.retry_coarse_scales),
            KeypointSettings.from_config(cfg.model.pose.keypoints),
            spacecraft or builtin("tango"),
        )

    @classmethod
    def from_export(cls, d: Mapping, spacecraft: Spacecraft | None = None) -> PipelineSettings:
        """From the fields of ``satpose_export.json`` (refinement and test-time
        augmentation absent in older exports: none; their detectors give no
        confidence; decoding thresholds absent: the defaults) and the export's
        spacecraft (default Tango)."""
        return cls(
            tuple(int(v) for v in d["detector"]["input_size"]),
            tuple(int(v) for v in d["pose"]["input_size"]),
            float(d["crop_scale"]),
            int(d["detector"].get("refine_passes", 0)),
            float(d["detector"].get("refine_scale", 2.0)),
            float(d["detector"].get("min_confidence", 0.25)),
            bool(d["detector"].get("tta_flips", False)),
            int(d["pose"].get("tta_turns", 1)),
            tuple(float(v) for v in d["pose"].get("retry_crop_scales", ())),
            bool(d["pose"].get("recrop", False)),
            tuple(float(v) for v in d["pose"].get("retry_coarse_scales", ())),
            KeypointSettings.from_dict(d["pose"].get("decoding")),
            spacecraft or builtin("tango"),
        )


@dataclass(frozen=True)
class Backend:
    """The two networks as numpy callables (see the module docstring)."""

    detect: Callable[[np.ndarray], np.ndarray]
    pose: Callable[[np.ndarray], Mapping[str, np.ndarray]]
    name: str = ""


def camera_for(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` scaled to an image of ``width x height`` (itself at its own size)."""
    return camera if camera.size == (width, height) else camera.scaled(width, height)


#: Windows are placed from boxes snapped to this grid (pixels): the two backends' boxes
#: differ by float rounding (1e-6 px in, up to 1e-3 px after a pass), and a window
#: moved by that resamples every pixel a little, which the next network amplifies
#: (boxes 5e-2 px apart after the refinement pass, poses up to 3 deg apart where the
#: transformer's is reported, on 100 test images). Snapped, both backends almost always
#: cut the same window; a quarter pixel is far below the windows' training jitter.
WINDOW_GRID_PX = 0.25


def snapped(box: np.ndarray) -> np.ndarray:
    """``box`` rounded to :data:`WINDOW_GRID_PX` (NaN stays NaN)."""
    return np.round(np.asarray(box, dtype=np.float64) / WINDOW_GRID_PX) * WINDOW_GRID_PX


def refine_window(box: np.ndarray, det_wh: tuple[int, int], scale: float) -> CropTransform:
    """The full-resolution window of a refinement pass: centred on ``box`` (full-image
    pixels, :func:`snapped`), ``scale`` times its larger side, with the detector
    input's aspect ``det_wh = (width, height)``."""
    return crop_window(snapped(box), det_wh, scale=scale)


def window_box_to_full(box_n: np.ndarray, crop: CropTransform) -> np.ndarray:
    """A box normalised to a window's own edges (the detector's output on that window)
    back to full-image pixels: ``u = x_n * crop.width + crop.x0 - 0.5``."""
    b = np.asarray(box_n, dtype=np.float64)
    wh = np.array([crop.width, crop.height, crop.width, crop.height])
    return b * wh + np.array([crop.x0, crop.y0, crop.x0, crop.y0]) - 0.5


@dataclass(frozen=True)
class Detections:
    """The detector's answer for N images: ``box`` (after the refinement passes) and
    ``coarse`` (pass 0 alone), ``(N, 4)`` full-image pixels; ``confidence (N,)``, the
    least over the passes (NaN from a detector that gives none); ``flagged (N,)``:
    confidence below the threshold, or an output that is no box (``no_box (N,)``: not
    finite, or empty), which is then replaced by the whole image so that the rest of
    the pipeline still runs."""

    box: np.ndarray
    coarse: np.ndarray
    confidence: np.ndarray
    flagged: np.ndarray
    no_box: np.ndarray


def _run_detector(
    run_detector: Callable[[np.ndarray], np.ndarray], x: np.ndarray, flips: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised boxes ``(B, 4)`` and confidences ``(B,)`` (NaN when the detector
    gives none) of a batch ``(B, h, w)``; with ``flips``, merged over its mirror copies
    (:func:`~satpose.inference.tta.detect_flipped`)."""
    x = x[:, None].astype(np.float32)
    out = detect_flipped(run_detector, x) if flips else run_detector(x)
    out = np.asarray(out, dtype=np.float64)
    if out.ndim != 2 or out.shape[0] != len(x) or out.shape[1] not in (4, 5):
        raise SatposeError(f"detector output of shape {out.shape}: expected (B, 4) or (B, 5)")
    conf = out[:, 4] if out.shape[1] == 5 else np.full(len(out), np.nan)
    return out[:, :4], conf


def _usable(boxes: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(boxes, ok)``: the boxes that are not finite or empty replaced by the whole
    image ``size (N, 4)`` = (W, H, W, H), and which boxes were fine."""
    ok = np.isfinite(boxes).all(1) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
    whole = np.concatenate([np.full((len(size), 2), -0.5), size[:, 2:] - 0.5], 1)
    return np.where(ok[:, None], boxes, whole), ok


def detect(
    run_detector: Callable[[np.ndarray], np.ndarray],
    imgs: Sequence[np.ndarray],
    settings: PipelineSettings,
) -> Detections:
    """Coarse-to-fine detection on float gray images in [0, 1] (full-image pixels).

    Pass 0 sees the whole image area-resized to the detector input; each refinement
    pass sees the full-resolution window :func:`refine_window` about the previous
    box, and its box is mapped back with :func:`window_box_to_full` and clipped to the
    image; every pass also on the mirrored inputs with ``settings.detector_flips``.
    See :class:`Detections` for the confidence and the flags.
    """
    det_in = np.stack([detector_input(im, settings.detector_input) for im in imgs])
    flips = settings.detector_flips
    nbox, conf = _run_detector(run_detector, det_in, flips)
    size = np.array([[im.shape[1], im.shape[0]] * 2 for im in imgs], dtype=np.float64)
    boxes, ok = _usable(nbox * size - 0.5, size)
    coarse = boxes.copy()
    for _ in range(int(settings.refine_passes)):
        wins = [refine_window(b, settings.det_wh, settings.refine_scale) for b in boxes]
        x = np.stack([apply_crop(im, c) for im, c in zip(imgs, wins, strict=True)])
        nbox, c = _run_detector(run_detector, x, flips)
        conf = np.fmin(conf, c)
        full = np.stack([window_box_to_full(b, w) for b, w in zip(nbox, wins, strict=True)])
        boxes, ok_pass = _usable(np.clip(full, -0.5, size - 0.5), size)
        ok &= ok_pass
    flagged = ~ok | (conf < settings.min_confidence)
    return Detections(boxes, coarse, conf, flagged, ~ok)


def detect_boxes(
    run_detector: Callable[[np.ndarray], np.ndarray],
    imgs: Sequence[np.ndarray],
    settings: PipelineSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """``(final boxes, pass-0 boxes)``, each ``(N, 4)`` full-image pixels, of
    :func:`detect`."""
    d = detect(run_detector, imgs, settings)
    return d.box, d.coarse


def _empty() -> dict[str, np.ndarray]:
    z = np.zeros
    return {
        "q": z((0, 4)),
        "r": z((0, 3)),
        "box": z((0, 4)),
        "box_coarse": z((0, 4)),
        "box_pose": z((0, 4)),
        "confidence": z(0),
        "flagged": z(0, bool),
        "retry": z(0, int),
    }


@dataclass
class Pipeline:
    """Detector + crop + pose network + decode on one :class:`Backend`.

    >>> pipe = torch_pipeline(detector, pose_net, cfg)   # doctest: +SKIP
    >>> res = pipe.infer([gray_uint8_image], camera)     # doctest: +SKIP
    """

    backend: Backend
    settings: PipelineSettings
    #: None: :func:`~satpose.inference.decode.decode_outputs` with ``settings.keypoints``
    decode: Decoder | None = None
    #: a fitted :class:`~satpose.inference.confidence.Calibration` (``calibration.json``
    #: beside the weights), or None: then ``confidence`` is the detector's
    calibration: Any = None

    def infer(
        self, images: Sequence[np.ndarray], camera: Camera, *, matcher=None
    ) -> dict[str, np.ndarray]:
        """Poses of 8-bit gray images ``(H, W)`` of any sizes (``camera`` is scaled to
        each): ``q (N, 4)``, ``r (N, 3)``, ``box (N, 4)`` (after the refinement
        passes), ``box_coarse (N, 4)`` (pass 0 alone), ``box_pose (N, 4)`` (the box of
        the keypoints projected under the reported pose where it is a PnP one, NaN
        elsewhere: on rendered test images closer to the true box than the
        detector's, docs/model.md), the detector's ``confidence
        (N,)`` and ``flagged (N,)`` (:class:`Detections`: the box, and so the pose, of
        a flagged image are not to be trusted), ``det_ms`` / ``pose_ms`` (each
        stage's wall time with its pre/post-processing, divided by N) and what the
        decoder adds (:func:`~satpose.inference.decode.decode_outputs`: ``method``,
        ``poses`` per method, keypoints, ...); ``retry (N,)``: which crop gave the
        reported pose (0 the first, ``k`` the k-th of the retries, one more than
        their count the crop about the pose's own box where only it found a PnP
        pose)."""
        n = len(images)
        if n == 0:
            return _empty()
        imgs = [matcher(im) if matcher is not None else np.asarray(im) for im in images]
        for im in imgs:
            if im.ndim != 2 or im.dtype != np.uint8:
                raise SatposeError(f"expected 8-bit grayscale images, got {im.dtype} {im.shape}")
        s = self.settings
        t0 = time.perf_counter()
        # float images throughout: a crop rounded to 8 bits would step with the window
        fimgs = [to_float(im) for im in imgs]
        det = detect(self.backend.detect, fimgs, s)
        boxes = det.box
        t1 = time.perf_counter()
        cams = [camera_for(camera, im.shape[1], im.shape[0]) for im in imgs]
        decoded = self._pose(fimgs, boxes, cams, s.crop_scale) | {"retry": np.zeros(n, int)}
        retries = [(boxes, c) for c in s.retry_crop_scales]
        retries += [(det.coarse, c) for c in s.retry_coarse_scales]
        for k, (where, scale) in enumerate(retries, 1):
            again = np.flatnonzero(~_pnp_found(decoded))
            if not len(again):
                break
            sub_imgs, sub_cams = [fimgs[i] for i in again], [cams[i] for i in again]
            new = self._pose(sub_imgs, where[again], sub_cams, scale)
            new["retry"] = np.full(len(again), k)
            decoded = _take_rows(decoded, new, again, _pnp_found(new))
        if s.recrop and "reproj_px" in decoded:
            decoded = self._recrop(fimgs, decoded, cams, len(retries) + 1)
        t2 = time.perf_counter()
        out = {
            **decoded,
            "box": boxes,
            "box_coarse": det.coarse,
            "box_pose": _pnp_boxes(decoded, cams, s.spacecraft.keypoints),
            "confidence": det.confidence,
            "det_confidence": det.confidence,
            "flagged": det.flagged,
            "det_ms": np.full(n, 1e3 * (t1 - t0) / n),
            "pose_ms": np.full(n, 1e3 * (t2 - t1) / n),
        }
        return self._calibrated(out, cams, det.no_box)

    def _calibrated(self, out: dict, cams, no_box: np.ndarray) -> dict:
        """With a calibration: ``p_wrong`` (the probability that the pose is more than
        the calibration's angle off), ``confidence`` = 1 - ``p_wrong``, and ``flagged``
        where ``p_wrong`` reaches the calibration's threshold or the detector gave no
        box. The detector's confidence is one of the calibration's kinds of evidence, so
        its own threshold no longer flags: on top of the calibrated threshold it flagged
        right poses beyond the calibration's budget (docs/model.md)."""
        cal = self.calibration
        if cal is None:
            return out
        from satpose.inference.confidence import features

        spacecraft = getattr(self.settings, "spacecraft", None)  # None: Tango
        p = cal.p_wrong(features(out, cams, spacecraft))
        flagged = np.asarray(no_box, dtype=bool) | (p >= cal.threshold)
        return out | {"p_wrong": p, "confidence": 1.0 - p, "flagged": flagged}

    def _pose(self, fimgs, boxes: np.ndarray, cams, scale: float) -> dict:
        """The decoded pose network outputs on crops ``scale`` times the boxes
        (:func:`snapped`)."""
        s = self.settings
        crops = [crop_window(snapped(b), s.crop_wh, scale=scale) for b in boxes]
        x = np.stack([apply_crop(im, c) for im, c in zip(fimgs, crops, strict=True)])
        outputs = pose_rotated(self.backend.pose, x[:, None].astype(np.float32), s.pose_turns)
        decode = self.decode or partial(
            decode_outputs, settings=s.keypoints, keypoints=s.spacecraft.keypoints
        )
        return decode(outputs, crops, cams)

    def _recrop(self, fimgs, decoded: dict, cams, retry: int) -> dict:
        """A second pose pass on crops about the box of each image's reported pose (the
        keypoints projected under it); its PnP pose replaces the first where its
        reprojection error is lower (keeping the first's ``retry``), or where the first
        is not a PnP pose (``retry`` set to ``retry``). ``recrop_deg``: the angle between
        the two passes' PnP poses (180 where either has none)."""
        from satpose.metrics import rotation_error_deg

        boxes = _pose_boxes(decoded["q"], decoded["r"], cams, self.settings.spacecraft.keypoints)
        rows = np.flatnonzero(_usable(boxes, np.zeros((len(boxes), 4)))[1])  # finite, not empty
        apart = np.full(len(boxes), 180.0)
        if not len(rows):
            return decoded | {"recrop_deg": apart}
        sub_imgs, sub_cams = [fimgs[i] for i in rows], [cams[i] for i in rows]
        new = self._pose(sub_imgs, boxes[rows], sub_cams, self.settings.crop_scale)
        found, before = _pnp_found(new), _pnp_found(decoded)[rows]
        new["retry"] = np.where(before, decoded["retry"][rows], retry)
        both = found & before
        if both.any():
            q_old, q_new = np.asarray(decoded["q"])[rows[both]], np.asarray(new["q"])[both]
            apart[rows[both]] = np.asarray(rotation_error_deg(q_old, q_new)).reshape(-1)
        rp_new, rp_old = np.asarray(new["reproj_px"]), np.asarray(decoded["reproj_px"])[rows]
        out = _take_rows(decoded, new, rows, found & (~before | (rp_new < rp_old)))
        return out | {"recrop_deg": apart}


def _pose_boxes(
    q: np.ndarray, r: np.ndarray, cams: Sequence[Camera], keypoints: np.ndarray
) -> np.ndarray:
    """``(N, 4)``: the box of the spacecraft's ``keypoints`` (K, 3) projected under each
    pose (NaN where the pose is not finite or lies behind the camera)."""
    out = np.full((len(q), 4), np.nan)
    for i, cam in enumerate(cams):
        if np.isfinite(q[i]).all() and np.isfinite(r[i]).all():
            out[i] = pose_box(keypoints, q[i], r[i], cam)
    return out


def _pnp_boxes(decoded: Mapping, cams: Sequence[Camera], keypoints: np.ndarray) -> np.ndarray:
    """The pose boxes (:func:`_pose_boxes`) of the images whose reported pose is a PnP
    one, NaN elsewhere (no keypoint method: NaN everywhere)."""
    if "reproj_px" not in decoded:
        return np.full((len(decoded["q"]), 4), np.nan)
    boxes = _pose_boxes(decoded["q"], decoded["r"], cams, keypoints)
    return np.where(_pnp_found(decoded)[:, None], boxes, np.nan)


def _pnp_found(decoded: Mapping) -> np.ndarray:
    """Which images' reported pose is a PnP one (all True for a decoder without a
    keypoint method: there is nothing to retry)."""
    if "pnp_ok" not in decoded or "method" not in decoded:
        return np.ones(len(decoded["q"]), dtype=bool)
    return np.isin(np.asarray(decoded["method"]).astype(str), ("fused", "keypoints"))


def _take_rows(decoded: dict, new: Mapping, rows: np.ndarray, ok: np.ndarray) -> dict:
    """``decoded`` with its images ``rows[ok]`` replaced by ``new``'s rows ``ok`` (``new``
    decoded on the images ``rows`` alone), in every per-image array and method pose."""

    def put(a, b):
        a = np.array(a, copy=True)
        a[rows[ok]] = np.asarray(b)[ok]
        return a

    out = {k: put(v, new[k]) for k, v in decoded.items() if k != "poses"}
    out["poses"] = {
        m: tuple(put(a, b) for a, b in zip(qr, new["poses"][m], strict=True))
        for m, qr in decoded["poses"].items()
    }
    return out
