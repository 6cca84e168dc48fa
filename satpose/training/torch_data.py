"""Torch datasets: what the two networks see at training time.

Each item of :class:`PoseTrainDataset` holds

- ``det_image`` (1, h, w): the whole image resized to the detector input or, for
  a fraction ``model.detector.refine_train_fraction`` of training items, a
  full-resolution window about the jittered true box (what the detector's
  refinement passes see, :func:`detector_window`); ``det_box`` (4,): the true box
  normalised to that input's own edges
  (:func:`satpose.model.detector.boxes_to_normalized`); for an ``edge_detector`` with
  a mask head, ``det_mask`` (1, h, w): the spacecraft's mask resampled the same way
  and ``det_mask_valid``: whether the label has a mask (rendered data does);
- ``crop_image`` (1, S, S): the crop about the *jittered* true box (the stand-in
  for detector errors), augmented; ``t`` (3,) and ``q`` (4,): the pose in the
  crop-relative parameterisation of :mod:`satpose.model.pose_param`; ``crop`` (6,):
  the crop window, to decode predictions.

Randomness comes from a generator seeded by ``(seed, epoch, index)``, never from a
global state, so an item is the same whichever worker loads it and a resumed run
sees exactly the samples an uninterrupted one would.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from satpose.config import AugmentConfig, TrainConfig
from satpose.data.boxes import label_box_at
from satpose.data.images import read_gray
from satpose.data.labels import Label
from satpose.data.preprocess import HistogramMatcher, add_white_noise, gaussian_blur, to_float
from satpose.errors import SatposeError
from satpose.geometry import (
    Camera,
    CropTransform,
    apply_crop,
    crop_box,
    crop_window,
    detector_input,
    project_points,
)
from satpose.model.detector import boxes_to_normalized
from satpose.model.pose_param import encode_pose
from satpose.tango import KEYPOINTS


def detector_window(
    box: np.ndarray,
    det_wh: tuple[int, int],
    fill: tuple[float, float],
    rng: np.random.Generator,
) -> CropTransform:
    """A training window for the detector's refinement passes: the box's larger side
    (in the window's aspect ``det_wh = (width, height)``) fills a fraction drawn
    uniformly from ``fill`` of the window, and the window is shifted at random so
    that the box stays inside it (the stand-in for the coarse pass's errors)."""
    f = float(rng.uniform(*fill))
    c = crop_window(box, det_wh, scale=1.0 / f)
    bw = max(float(box[2] - box[0]), 1.0)
    bh = max(float(box[3] - box[1]), 1.0)
    room_x = 0.5 * max(c.width - bw, 0.0)
    room_y = 0.5 * max(c.height - bh, 0.0)
    dx, dy = rng.uniform(-room_x, room_x), rng.uniform(-room_y, room_y)
    return CropTransform(c.x0 + dx, c.y0 + dy, c.width, c.height, c.out_w, c.out_h)


def augment_crop(img_u8: np.ndarray, aug: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Training augmentation of one 8-bit crop; float32 [0, 1] out.

    The paper's blur (sigma ``blur_sigma``) and white noise (variance ``noise_var``)
    with probability ``blur_noise_p``; photometric domain-gap augmentations from
    :mod:`satpose.data.augment` with probability ``photometric_p``; a random tone curve
    (style randomisation) with probability ``style_p``.
    """
    x = to_float(img_u8)
    if not aug.enabled:
        return x
    if aug.photometric_p > 0 and rng.random() < aug.photometric_p:
        from satpose.data.augment import photometric

        x = np.asarray(photometric(x, rng), dtype=np.float32)
    if aug.style_p > 0 and rng.random() < aug.style_p:
        from satpose.data.augment import random_tone_curve

        x = random_tone_curve(x, rng)
    if aug.blur_noise_p > 0 and rng.random() < aug.blur_noise_p:
        x = gaussian_blur(x, aug.blur_sigma)
        x = add_white_noise(x, aug.noise_var, rng)
    return np.clip(x, 0.0, 1.0).astype(np.float32)


def keypoint_targets(
    q: np.ndarray,
    r: np.ndarray,
    camera: Camera,
    crop: CropTransform,
    keypoints: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The spacecraft's ``keypoints`` (K, 3) (default Tango's 11) of pose ``(q, r)`` in
    crop pixels ``(K, 2)`` float32 and whether each lies inside the crop ``(K,)``
    (projected from the pose, so SPEED labels without keypoints get them too, and
    in-plane rotations stay consistent)."""
    body = KEYPOINTS if keypoints is None else keypoints
    uv = crop.to_crop(project_points(body, q, r, camera))
    ok = np.all(np.isfinite(uv), axis=1)
    ok &= (uv[:, 0] >= -0.5) & (uv[:, 0] <= crop.out_w - 0.5)
    ok &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= crop.out_h - 0.5)
    return np.nan_to_num(uv).astype(np.float32), ok


def _has_mask_head(dcfg) -> bool:
    return dcfg.name == "edge_detector" and dcfg.mask_head


class PoseTrainDataset(Dataset):
    """Training items for both networks from a list of labels (see the module doc);
    ``keypoints`` (K, 3): the spacecraft's (default Tango's), the keypoint targets and
    the boxes of labels without one."""

    def __init__(
        self,
        labels: list[Label],
        image_path,
        camera: Camera,
        cfg: TrainConfig,
        *,
        seed: int,
        train: bool = True,
        matcher: HistogramMatcher | None = None,
        mask_path=None,
        backgrounds=None,
        keypoints: np.ndarray | None = None,
    ) -> None:
        self.labels = [lb for lb in labels if lb.has_pose]
        self.keypoints = KEYPOINTS if keypoints is None else np.asarray(keypoints)
        if not self.labels:
            raise SatposeError("no labelled images to train on")
        self.image_path = image_path
        self.camera = camera
        self.cfg = cfg
        self.seed = int(seed)
        self.train = train
        self.matcher = matcher
        self.mask_path = mask_path
        self.backgrounds = backgrounds  # a BackgroundBank (data.augment.background_p)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.labels)

    def _mask(self, label: Label, shape: tuple[int, ...]) -> np.ndarray | None:
        """The label's spacecraft mask (bool, the image's size), None without one."""
        mask_path = self.mask_path(label) if self.mask_path is not None else None
        if mask_path is None or not Path(mask_path).is_file():
            return None
        mask = read_gray(mask_path) > 127
        return mask if mask.shape == shape else None

    def _rotate(self, label: Label, img: np.ndarray, cam: Camera, rng: np.random.Generator, mask):
        """A random in-plane rotation of the whole image with q, r, the box and the mask
        rotated consistently (:func:`satpose.data.augment.random_in_plane_rotation`)."""
        from satpose.data.augment import random_in_plane_rotation

        max_deg = self.cfg.data.augment.max_rotate_deg
        rs = random_in_plane_rotation(
            img, label.q, label.r, cam, rng, max_deg, mask=mask, keypoints_body=self.keypoints
        )
        return rs.image, rs.q, rs.r, np.asarray(rs.bbox, dtype=np.float64), rs.mask

    def _detector_item(
        self, i: int, img: np.ndarray, box: np.ndarray, mask: np.ndarray | None
    ) -> dict[str, torch.Tensor]:
        """``det_image``, ``det_box`` (see the module doc) and, for a detector with a
        mask head, ``det_mask`` (the mask resampled like the image, float16) and
        ``det_mask_valid`` (whether the label had a mask)."""
        dcfg = self.cfg.model.detector
        h, w = img.shape
        det = detector_input(to_float(img), dcfg.input_size)
        det_box = boxes_to_normalized(box, w, h)
        win = None
        # a stream of its own, so that the pose crop's draws do not depend on it
        rng_det = np.random.default_rng([self.seed, self.epoch, int(i), 11])
        if self.train and rng_det.random() < dcfg.refine_train_fraction:
            det_h, det_w = dcfg.input_size
            win = detector_window(box, (det_w, det_h), dcfg.refine_train_fill, rng_det)
            det = to_float(apply_crop(img, win))
            det_box = boxes_to_normalized(crop_box(box, win), det_w, det_h)
        out = {
            "det_image": torch.from_numpy(np.ascontiguousarray(det))[None],
            "det_box": torch.from_numpy(np.asarray(det_box, dtype=np.float32)),
        }
        if _has_mask_head(dcfg):
            m = np.zeros(img.shape, np.float32) if mask is None else mask.astype(np.float32)
            m = detector_input(m, dcfg.input_size) if win is None else apply_crop(m, win)
            out["det_mask"] = torch.from_numpy(m.astype(np.float16))[None]
            out["det_mask_valid"] = torch.tensor(mask is not None)
        return out

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        label = self.labels[i]
        rng = np.random.default_rng([self.seed, self.epoch, int(i), 7])
        img = read_gray(self.image_path(label))
        if self.matcher is not None:
            img = self.matcher(img)
        h, w = img.shape
        # labels and camera are in the dataset's image size
        cam, box = self.camera, label_box_at(label, self.camera, (w, h), self.keypoints)
        if cam.size != (w, h):
            cam = cam.scaled(w, h)
        d = self.cfg.data
        q_lab, r_lab = label.q, label.r
        aug = d.augment
        rotate = self.train and aug.enabled and aug.rotate_p > 0 and rng.random() < aug.rotate_p
        # a stream of its own, so that the other draws do not depend on it
        rng_bg = np.random.default_rng([self.seed, self.epoch, int(i), 13])
        swap = self.train and aug.enabled and self.backgrounds is not None
        swap = swap and rng_bg.random() < aug.background_p
        mask = None
        if rotate or swap or _has_mask_head(self.cfg.model.detector):
            mask = self._mask(label, img.shape)
        if swap and mask is not None:
            from satpose.training.background_swap import swap_image

            img = swap_image(img, mask.astype(np.uint8) * 255, self.backgrounds, rng_bg)
        if rotate:
            img, q_lab, r_lab, box, mask = self._rotate(label, img, cam, rng, mask)
        det_item = self._detector_item(i, img, box, mask)
        crop = self._pose_crop(box, rng)
        return {
            **det_item,
            **self._pose_item(i, apply_crop(img, crop), q_lab, r_lab, cam, crop, rng),
        }

    def _pose_crop(self, box: np.ndarray, rng: np.random.Generator) -> CropTransform:
        """The pose crop about ``box``, jittered (from ``rng``) for training."""
        d = self.cfg.data
        jitter = (d.crop_jitter, 2.0 * d.crop_jitter) if self.train and d.crop_jitter > 0 else None
        return crop_window(box, self.cfg.crop_wh, scale=d.crop_scale, jitter=jitter, rng=rng)

    def _pose_item(
        self,
        i: int,
        patch: np.ndarray,
        q_lab: np.ndarray,
        r_lab: np.ndarray,
        cam: Camera,
        crop: CropTransform,
        rng: np.random.Generator,
    ) -> dict[str, torch.Tensor]:
        """The pose network's part of item ``i`` (see the module doc) from its 8-bit
        crop ``patch``, augmented (from ``rng``) for training."""
        patch = augment_crop(patch, self.cfg.data.augment, rng) if self.train else to_float(patch)
        t, q = encode_pose(q_lab, r_lab, crop, cam)
        kp, kp_valid = keypoint_targets(q_lab, r_lab, cam, crop, self.keypoints)
        return {
            "crop_image": torch.from_numpy(np.ascontiguousarray(patch, dtype=np.float32))[None],
            "t": torch.from_numpy(t[0].astype(np.float32)),
            "q": torch.from_numpy(q[0].astype(np.float32)),
            "crop": torch.from_numpy(crop.as_array()),
            "kp": torch.from_numpy(kp),
            "kp_valid": torch.from_numpy(kp_valid),
            "index": torch.tensor(i),
        }
