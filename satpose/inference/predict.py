"""Inference: detector on the downscaled image (then, coarse to fine, on
full-resolution windows about its box), crop about the box, pose network, decode
to ``q_vbs2tango`` and ``r`` in the camera frame.

:func:`infer_batch` is the one code path used by training-time validation,
``satpose evaluate`` and ``satpose predict``; :class:`Predictor` wraps it around a
run folder (the ONNX runtime mirrors :meth:`Predictor.predict`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError
from satpose.geometry import Camera


@dataclass
class Prediction:
    """One image's result: attitude ``q`` (q_vbs2tango, scalar first), position ``r``
    (metres, camera frame), the detector's box (full-image pixels) and timings (ms)."""

    q: np.ndarray
    r: np.ndarray
    box: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)
    filename: str = ""


def _camera_for(camera: Camera, width: int, height: int) -> Camera:
    return camera if camera.size == (width, height) else camera.scaled(width, height)


def decode_batch(t_par, q_par, imgs, crops, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Network outputs ``(n, 3)``, ``(n, 4)`` to ``q_vbs2tango`` and ``r`` per image, each
    with its crop and the camera scaled to its size (shared by PyTorch and ONNX paths)."""
    from satpose.model.pose_param import decode_pose

    n = len(imgs)
    q, r = np.zeros((n, 4)), np.zeros((n, 3))
    for i, (im, c) in enumerate(zip(imgs, crops, strict=True)):
        cam = _camera_for(camera, im.shape[1], im.shape[0])
        qi, ri = decode_pose(t_par[i : i + 1], q_par[i : i + 1], c, cam)
        q[i], r[i] = qi[0], ri[0]
    return q, r


def refine_window(box: np.ndarray, det_wh: tuple[int, int], scale: float):
    """The full-resolution window of a refinement pass: centred on ``box`` (full-image
    pixels), ``scale`` times its larger side, with the detector input's aspect
    ``det_wh = (width, height)``; a :class:`~satpose.data.preprocess.CropTransform`."""
    from satpose.data.preprocess import crop_window

    return crop_window(box, det_wh, scale=scale)


def window_box_to_full(box_n: np.ndarray, crop) -> np.ndarray:
    """A box normalised to a window's own edges (the detector's output on that window)
    back to full-image pixels: ``u = x_n * crop.width + crop.x0 - 0.5``."""
    b = np.asarray(box_n, dtype=np.float64)
    wh = np.array([crop.width, crop.height, crop.width, crop.height])
    return b * wh + np.array([crop.x0, crop.y0, crop.x0, crop.y0]) - 0.5


def detect_boxes(
    run_detector, imgs: Sequence[np.ndarray], input_size: tuple[int, int], passes: int, scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """Coarse-to-fine boxes of 8-bit gray images, in full-image pixels.

    ``run_detector`` maps a float32 batch ``(B, 1, h, w)`` in [0, 1] to normalised
    boxes ``(B, 4)`` (the PyTorch and the ONNX path each pass their own). Pass 0 sees
    the whole image area-resized to ``input_size = (h, w)``; each of ``passes``
    further passes sees the full-resolution window :func:`refine_window` about the
    previous box, and its box is mapped back with :func:`window_box_to_full` and
    clipped to the image. Returns ``(final boxes, pass-0 boxes)``, each ``(N, 4)``.
    """
    from satpose.data.preprocess import apply_crop, to_float

    h, w = input_size
    det_in = np.stack([_detector_input(to_float(im), input_size) for im in imgs])
    nbox = np.asarray(run_detector(det_in[:, None].astype(np.float32)), dtype=np.float64)
    scale_px = [np.array([im.shape[1], im.shape[0]] * 2, dtype=np.float64) for im in imgs]
    boxes = np.stack([b * s - 0.5 for b, s in zip(nbox, scale_px, strict=True)])
    coarse = boxes.copy()
    for _ in range(int(passes)):
        crops = [refine_window(b, (w, h), scale) for b in boxes]
        win = np.stack([to_float(apply_crop(im, c)) for im, c in zip(imgs, crops, strict=True)])
        nbox = np.asarray(run_detector(win[:, None].astype(np.float32)), dtype=np.float64)
        boxes = np.stack(
            [
                np.clip(window_box_to_full(b, c), -0.5, s - 0.5)
                for b, c, s in zip(nbox, crops, scale_px, strict=True)
            ]
        )
    return boxes, coarse


def _detector_input(img: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """Full float image ``(H, W)`` resized (area) to the detector's ``(h, w)`` (the
    torch-free twin of :func:`satpose.model.detector.detector_input`)."""
    import cv2

    h, w = input_size
    return cv2.resize(np.asarray(img, dtype=np.float32), (w, h), interpolation=cv2.INTER_AREA)


def infer_batch(
    detector,
    pose_net,
    images: Sequence[np.ndarray],
    camera: Camera,
    cfg,
    device,
    *,
    matcher=None,
    amp: bool = False,
) -> dict[str, np.ndarray]:
    """Poses of 8-bit gray images ``(H, W)`` (any sizes; ``camera`` is scaled to each).

    ``cfg`` is the run's :class:`~satpose.config.TrainConfig`. Returns
    ``q (N, 4)``, ``r (N, 3)``, ``box (N, 4)`` (after ``model.detector.refine_passes``
    refinement passes), ``box_coarse (N, 4)`` (pass 0 alone) and per-batch ``det_ms``/``pose_ms``
    (wall time of each stage including pre/post-processing, divided by N).
    """
    import torch

    from satpose.data.preprocess import apply_crop, crop_window, to_float

    n = len(images)
    if n == 0:
        return {
            "q": np.zeros((0, 4)),
            "r": np.zeros((0, 3)),
            "box": np.zeros((0, 4)),
            "box_coarse": np.zeros((0, 4)),
        }
    imgs = [matcher(im) if matcher is not None else np.asarray(im) for im in images]
    for im in imgs:
        if im.ndim != 2 or im.dtype != np.uint8:
            raise SatposeError(f"expected 8-bit grayscale images, got {im.dtype} {im.shape}")
    dev_type = torch.device(device).type
    use_amp = amp and dev_type == "cuda"

    def sync() -> None:
        if dev_type == "cuda":
            torch.cuda.synchronize()

    def run_detector(x: np.ndarray) -> np.ndarray:
        with torch.no_grad(), torch.autocast(dev_type, enabled=use_amp):
            out = detector(torch.from_numpy(x).to(device)).float().cpu().numpy()
        sync()
        return out

    t0 = time.perf_counter()
    dcfg = cfg.model.detector
    boxes, coarse = detect_boxes(
        run_detector, imgs, dcfg.input_size, dcfg.refine_passes, dcfg.refine_scale
    )
    t1 = time.perf_counter()
    crops = [crop_window(b, cfg.crop_wh, scale=cfg.data.crop_scale) for b in boxes]
    pose_in = np.stack([to_float(apply_crop(im, c)) for im, c in zip(imgs, crops, strict=True)])
    with torch.no_grad(), torch.autocast(dev_type, enabled=use_amp):
        out = pose_net(torch.from_numpy(pose_in)[:, None].to(device))
    t_par = out["t"].float().cpu().numpy().astype(np.float64)
    q_par = out["q"].float().cpu().numpy().astype(np.float64)
    q, r = decode_batch(t_par, q_par, imgs, crops, camera)
    sync()
    t2 = time.perf_counter()
    return {
        "q": q,
        "r": r,
        "box": boxes,
        "box_coarse": coarse,
        "det_ms": np.full(n, 1e3 * (t1 - t0) / n),
        "pose_ms": np.full(n, 1e3 * (t2 - t1) / n),
    }


def run_camera(run: Path) -> Camera:
    """The camera recorded in ``RUN/dataset.json`` at training time."""
    path = Path(run) / "dataset.json"
    try:
        d = json.loads(path.read_text())
        return Camera.from_dict(d["camera"])
    except OSError as e:
        raise SatposeError(f"{path}: cannot read ({e.strerror or e})") from None
    except (ValueError, KeyError, TypeError) as e:
        raise SatposeError(f"{path}: not a satpose dataset record ({e!r})") from None


def load_networks(run: Path, cfg, device):
    """The best detector and pose network of a run, in eval mode on ``device``."""
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.model.weights import load_state_dict_checked, load_weights

    run = Path(run)
    nets = []
    for kind, make, mcfg in (
        ("detector", create_detector, cfg.model.detector),
        ("pose", create_pose_net, cfg.model.pose),
    ):
        path = run / f"{kind}.safetensors"
        state, _ = load_weights(path, kind=kind)
        net = make(mcfg)
        load_state_dict_checked(net, state, path)
        nets.append(net.to(device).eval())
    return nets[0], nets[1]


class Predictor:
    """Detector + pose network of a trained run, ready for inference.

    >>> p = Predictor.from_run("runs/quick")          # doctest: +SKIP
    >>> [pred] = p.predict([gray_uint8_image])        # doctest: +SKIP
    """

    def __init__(self, detector, pose_net, cfg, camera: Camera, device="cpu", matcher=None):
        self.detector, self.pose_net = detector, pose_net
        self.cfg, self.camera, self.device, self.matcher = cfg, camera, device, matcher

    @classmethod
    def from_run(
        cls, run: Path, *, device: str = "cpu", camera: Camera | None = None, matcher=None
    ) -> Predictor:
        from satpose.config import load_config

        run = Path(run)
        if not run.is_dir():
            raise SatposeError(f"{run}: run folder not found")
        cfg = load_config(run / "config.yaml")
        det, pose = load_networks(run, cfg, device)
        cam = camera if camera is not None else run_camera(run)
        return cls(det, pose, cfg, cam, device, matcher)

    def predict(self, images: Sequence[np.ndarray], batch_size: int = 16) -> list[Prediction]:
        """Poses of 8-bit gray images; the camera is scaled to each image's size."""
        out: list[Prediction] = []
        for s in range(0, len(images), batch_size):
            res = infer_batch(
                self.detector,
                self.pose_net,
                images[s : s + batch_size],
                self.camera,
                self.cfg,
                self.device,
                matcher=self.matcher,
            )
            for i in range(len(res["q"])):
                timings = {
                    "detector_ms": float(res["det_ms"][i]),
                    "pose_ms": float(res["pose_ms"][i]),
                }
                out.append(Prediction(res["q"][i], res["r"][i], res["box"][i], timings))
        return out


def camera_to_dict(camera: Camera) -> dict:
    """The camera's fields as recorded in ``dataset.json`` and exports."""
    return camera.to_dict()


def write_predictions(out: Path, predictions: Sequence[Prediction], camera: Camera) -> list[Path]:
    """``OUT.csv`` in the Kelvins 2019 layout (``filename, q1..q4, r1..r3``, no header)
    and ``OUT.json`` with boxes and timings. ``out`` may be given with or without a
    ``.csv`` / ``.json`` suffix. Both are written atomically."""
    from satpose.data.submission import SubmissionRow, write_submission
    from satpose.fileio import atomic_write_text

    out = Path(out)
    base = out.with_suffix("") if out.suffix.lower() in (".csv", ".json") else out
    csv_path, json_path = base.with_name(base.name + ".csv"), base.with_name(base.name + ".json")
    rows = [SubmissionRow(p.filename, p.q, p.r) for p in predictions]
    write_submission(csv_path, rows, challenge="speed")
    doc = {
        "camera": camera_to_dict(camera),
        "predictions": [
            {
                "filename": p.filename,
                "q": [float(v) for v in p.q],
                "r": [float(v) for v in p.r],
                "box": [float(v) for v in p.box],
                "timings_ms": p.timings,
            }
            for p in predictions
        ],
    }
    atomic_write_text(json_path, json.dumps(doc, indent=2) + "\n")
    return [csv_path, json_path]
