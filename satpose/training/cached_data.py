"""Training items cut from the window cache (:mod:`satpose.training.window_cache`).

:class:`CachedPoseTrainDataset` gives the items of :class:`PoseTrainDataset` (the
same draws from the same ``(seed, epoch, index)`` generators, the same boxes,
windows, crops and targets) with every pixel cut from the cached levels instead of
the decoded image, so they agree with the image's items to resampling error:

- the pose crop and the detector's refinement windows come from ``win`` when they
  lie inside it, else from ``mid`` (refinement windows wider than ``win``);
- an in-plane rotation (``data.augment.rotate_p``) is the same camera roll about the
  principal point as :func:`satpose.data.augment.rotate_in_plane`, with the same
  label (``roll_pose``) and the box of the rotated mask (from its cached runs); each
  crop is cut through the rotation's pixel map from the level holding its preimage
  (first shrunk, by area, to the crop's scale when that level is much finer), and
  what the rotation brings in from beyond the frame is 0, as in the rotated image;
- the detector's whole-image input is the cached ``det`` (rotated by the same map).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from satpose.config import TrainConfig
from satpose.data.augment import in_plane_rotation_matrix, roll_pose
from satpose.data.layout import Dataset
from satpose.data.preprocess import HistogramMatcher, to_float
from satpose.errors import SatposeError
from satpose.geometry import (
    bbox_of_points,
    crop_box,
    project_points,
)
from satpose.model.detector import boxes_to_normalized
from satpose.tango import KEYPOINTS
from satpose.training.splits import TrainSplits
from satpose.training.torch_data import PoseTrainDataset, _has_mask_head, detector_window
from satpose.training.window_cache import (
    CachedRow,
    WindowCache,
    ensure_window_cache,
    images_digest,
)
from satpose.training.windows import Level, cut, rotated_box, whole_image


class CachedPoseTrainDataset(PoseTrainDataset):
    """:class:`PoseTrainDataset`'s items from a :class:`WindowCache` of its labels."""

    def __init__(self, *args: Any, cache: WindowCache, **kwargs: Any) -> None:
        """:class:`PoseTrainDataset`'s arguments, and the cache of its labels."""
        super().__init__(*args, **kwargs)
        if cache.images != images_digest([self.image_path(lb) for lb in self.labels]):
            raise SatposeError(f"{cache.folder}: a window cache of other images")
        self.cache = cache
        self.frame = cache.params.image_wh
        cam = self.camera
        self.cam = cam if cam.size == self.frame else cam.scaled(*self.frame)

    def _levels(self, row: CachedRow, mask: bool = False) -> list[Level]:
        mid, win = (row.masks["mid"], row.masks["win"]) if mask else (row.mid, row.win)
        return [(mid, self.cache.params.mid_window()), (win, row.window)]

    def _cached_detector_item(
        self, i: int, row: CachedRow, box: np.ndarray, rot: np.ndarray | None
    ) -> dict[str, torch.Tensor]:
        """``det_image`` and ``det_box`` (and the mask's, with a mask head) as
        :meth:`PoseTrainDataset._detector_item` draws them."""
        dcfg = self.cfg.model.detector
        rng_det = np.random.default_rng([self.seed, self.epoch, int(i), 11])
        win = None
        if self.train and rng_det.random() < dcfg.refine_train_fraction:
            det_h, det_w = dcfg.input_size
            win = detector_window(box, (det_w, det_h), dcfg.refine_train_fill, rng_det)
            det = cut(self._levels(row), win, rot, self.frame)
            det_box = boxes_to_normalized(crop_box(box, win), det_w, det_h)
        else:
            det = whole_image(row.det, rot, self.frame)
            det_box = boxes_to_normalized(box, *self.frame)
        out = {
            "det_image": torch.from_numpy(np.ascontiguousarray(to_float(det)))[None],
            "det_box": torch.from_numpy(np.asarray(det_box, dtype=np.float32)),
        }
        if row.masks is not None:
            m = (
                whole_image(row.masks["det"], rot, self.frame)
                if win is None
                else cut(self._levels(row, mask=True), win, rot, self.frame)
            )
            out["det_mask"] = torch.from_numpy((m / 255.0).astype(np.float16))[None]
            out["det_mask_valid"] = torch.tensor(row.has_mask)
        return out

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        label = self.labels[i]
        rng = np.random.default_rng([self.seed, self.epoch, int(i), 7])
        row = self.cache.row(i)
        aug = self.cfg.data.augment
        q_lab, r_lab, box, rot = label.q, label.r, row.box, None
        if self.train and aug.enabled and aug.rotate_p > 0 and rng.random() < aug.rotate_p:
            theta = float(np.deg2rad(rng.uniform(-aug.max_rotate_deg, aug.max_rotate_deg)))
            rot = in_plane_rotation_matrix(self.cam, theta)
            q_lab, r_lab = roll_pose(q_lab, r_lab, theta)
            box = rotated_box(row.runs, rot, self.frame)
            if box is None:  # no mask: the keypoints' box, as rotate_in_plane gives
                box = bbox_of_points(project_points(KEYPOINTS, q_lab, r_lab, self.cam))
        det_item = self._cached_detector_item(i, row, box, rot)
        crop = self._pose_crop(box, rng)
        patch = cut(self._levels(row), crop, rot, self.frame)
        return {**det_item, **self._pose_item(i, patch, q_lab, r_lab, self.cam, crop, rng)}


def cached_dataset(
    ds: Dataset,
    splits: TrainSplits,
    cfg: TrainConfig,
    matcher: HistogramMatcher | None,
    run_dir: Path,
    info: Any = None,
    *,
    progress: bool = True,
) -> tuple[type[CachedPoseTrainDataset], dict[str, Any]]:
    """The trainer's dataset class and its extra argument (the window cache of the
    training labels, built first when needed) for ``data.cache: true``."""
    masks = _has_mask_head(cfg.model.detector)
    cache = ensure_window_cache(
        splits.train_split,
        splits.train,
        ds.camera,
        cfg,
        run_dir,
        matcher=matcher,
        masks=masks,
        info=info,
        progress=progress,
    )
    return CachedPoseTrainDataset, {"cache": cache}
