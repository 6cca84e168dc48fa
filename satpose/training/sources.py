"""What a run trains on: a SPEED-layout dataset of images (both networks) or a crop
dataset (the pose network alone). The trainer's loop, checkpoint, selection and
history are the same for both; a source gives the training items, the validation,
the record written to ``dataset.json`` and which networks it selects.

- :class:`ImageSource`: the labelled images of a dataset's splits
  (:mod:`satpose.training.splits`), items of
  :class:`~satpose.training.torch_data.PoseTrainDataset`, validated through the whole
  pipeline (detector + crop + pose network, :func:`satpose.evaluation.evaluate_labels`).
- :class:`CropSource`: the crops of a crop folder (:mod:`satpose.data.crops`), items of
  :class:`~satpose.training.crop_data.CropTrainDataset`, validated on crops
  (:func:`~satpose.training.crop_data.evaluate_crops`): ``data.val_data`` (another
  crop folder) or ``data.val_fraction`` of the crops held out. With
  ``data.mine_copies`` the crops on which the starting weights find too few
  keypoints are repeated that many more times (hard-example mining, once per run:
  ``mined.json`` in the run folder).

Each source has the ``spacecraft`` its data shows (``spacecraft.json`` at the dataset's
or crop folder's root, Tango without one): the run is built for its keypoints.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from satpose.config import TrainConfig
from satpose.errors import SatposeError
from satpose.evaluation import evaluate_labels
from satpose.fileio import atomic_write_text, read_json
from satpose.spacecraft import SPACECRAFT_FILE, check_same_spacecraft, read_spacecraft

MINED = "mined.json"


def background_bank(cfg: TrainConfig):
    """The :class:`~satpose.training.background_swap.BackgroundBank` of
    ``data.backgrounds`` (None without one); SatposeError when
    ``data.augment.background_p`` asks for backgrounds there are none of."""
    d = cfg.data
    if d.augment.background_p > 0 and not d.backgrounds:
        raise SatposeError("data.augment.background_p: give the backgrounds (data.backgrounds)")
    if not d.backgrounds or d.augment.background_p == 0:
        return None
    from satpose.training.background_swap import BackgroundBank

    return BackgroundBank(Path(d.backgrounds))


class ImageSource:
    """A SPEED / SPEED+ layout dataset's labelled images."""

    kinds = ("pose", "detector")  # the networks its validation selects

    def __init__(self, data: Path, cfg: TrainConfig, *, skip_bad_images: bool = False) -> None:
        from satpose.data.layout import Dataset
        from satpose.training.splits import check_split_images, select_splits

        self.data, self.cfg = Path(data), cfg
        self.ds = Dataset.open(self.data)
        self.spacecraft = self.ds.spacecraft
        # every image checked before the first step: one message listing the bad ones
        self.splits = check_split_images(
            self.ds, select_splits(self.ds, cfg), skip_bad=skip_bad_images
        )

    def train_dataset(self):
        from satpose.training.splits import build_matcher
        from satpose.training.torch_data import PoseTrainDataset

        sp, cfg = self.splits, self.cfg
        return PoseTrainDataset(
            sp.train,
            sp.train_split.image_path,
            self.ds.camera,
            cfg,
            seed=cfg.seed,
            matcher=build_matcher(self.ds, cfg.data.hist_match_target),
            mask_path=sp.train_split.mask_path,
            backgrounds=background_bank(cfg),
            keypoints=self.spacecraft.keypoints,
        )

    def prepare(self, out: Path, is_main: bool) -> list[str]:
        """Nothing to prepare; lines to print (none)."""
        return []

    def validate(self, nets, device) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        sp, model = self.splits, (nets.detector, nets.pose)
        return evaluate_labels(
            model, sp.val, sp.val_split, self.ds.camera, self.cfg, device,
            spacecraft=self.spacecraft,
        )  # fmt: skip

    def record(self) -> dict[str, Any]:
        sp = self.splits
        record = {
            "path": str(self.data.resolve()),
            "layout": self.ds.layout,
            "camera": self.ds.camera.to_dict(),
            "train_split": sp.train_name,
            "val_split": sp.val_name,
            "n_train": len(sp.train),
            "n_val": len(sp.val),
            "hist_match_target": self.cfg.data.hist_match_target,
        }
        if sp.skipped:
            record["skipped_images"] = [{"file": p.file, "reason": p.reason} for p in sp.skipped]
        return record

    def sample_images(self, n: int = 64) -> list[np.ndarray]:
        """Some training images (8-bit), for the run's gray-level histogram."""
        from satpose.data.images import read_gray

        sp = self.splits
        return [read_gray(sp.train_split.image_path(lb)) for lb in sp.train[:n]]


class CropSource:
    """A crop folder's crops (see the module doc)."""

    kinds = ("pose",)

    def __init__(self, data: Path, cfg: TrainConfig, *, skip_bad_images: bool = False) -> None:
        from satpose.data.crops import read_crops

        self.data, self.cfg = Path(data), cfg
        d = cfg.data
        self.crops = read_crops(self.data)
        self.spacecraft = read_spacecraft(self.data)
        _check_keypoint_count(self.data, self.crops, self.spacecraft.n_keypoints)
        want = tuple(int(v) for v in cfg.model.pose.input_size)
        if want != (self.crops.size, self.crops.size):
            raise SatposeError(
                f"{self.data}: {self.crops.size} px crops, but model.pose.input_size is "
                f"{want[0]}x{want[1]} (--set model.pose.input_size=[{self.crops.size},"
                f"{self.crops.size}] or crops of that size)"
            )
        from satpose.training.splits import split_indices

        what = f"{self.data}: crops"
        self.train_idx, held = split_indices(
            len(self.crops), cfg, hold_out=not d.val_data, what=what
        )
        if held is None:
            val = Path(d.val_data)
            check_same_spacecraft(self.spacecraft, read_spacecraft(val), what=f"{val}")
            self.val = read_crops(val)
            _check_keypoint_count(val, self.val, self.spacecraft.n_keypoints)
            if self.val.size != self.crops.size:
                raise SatposeError(f"{d.val_data}: {self.val.size} px crops, not {self.crops.size}")
        else:
            self.val = self.crops.subset(held)
        if d.max_val_images is not None and len(self.val) > d.max_val_images:
            self.val = self.val.subset(np.arange(d.max_val_images))
        self.n_hard = 0

    def train_dataset(self):
        from satpose.training.crop_data import CropTrainDataset

        if self.crops.masks is None and self.cfg.data.augment.background_p > 0:
            raise SatposeError(f"{self.data}: its shards hold no masks for background swaps")
        return CropTrainDataset(
            self.crops,
            self.cfg,
            seed=self.cfg.seed,
            indices=self.train_idx,
            backgrounds=background_bank(self.cfg),
            body=self.spacecraft.keypoints,
        )

    def prepare(self, out: Path, is_main: bool) -> list[str]:
        """Hard-example mining with the starting weights (``data.mine_copies``), once
        per run: the hard crops' indices are kept in ``RUN/mined.json``. Returns lines
        to print."""
        d = self.cfg.data
        if not d.mine_copies:
            return []
        path = Path(out) / MINED
        if path.is_file():
            hard = np.asarray(read_json(path)["hard"], dtype=np.int64)
        else:
            hard = self._mine()
            if is_main:
                record = {"max_px": d.mine_max_px, "min_good": d.mine_min_good}
                atomic_write_text(path, json.dumps(record | {"hard": hard.tolist()}) + "\n")
        self.n_hard = len(hard)
        n = len(self.train_idx)
        self.train_idx = np.concatenate([self.train_idx, *([hard] * d.mine_copies)])
        share = len(hard) / max(n, 1)
        return [f"{out}: {len(hard)} of {n} crops hard ({share:.1%}), {d.mine_copies} more copies"]

    def _mine(self) -> np.ndarray:
        from satpose.training.crop_data import hard_crops, keypoint_net

        d = self.cfg.data
        if not self.cfg.weights:
            raise SatposeError("data.mine_copies: mining needs starting weights (--weights)")
        net = keypoint_net(self.cfg.weights)
        have = net.cfg.keypoints.n_keypoints
        if have != self.spacecraft.n_keypoints:
            raise SatposeError(
                f"data.mine_copies: {self.cfg.weights} finds {have} keypoints, the crops of "
                f"{self.data} have {self.spacecraft.n_keypoints}: mine with weights of this "
                "spacecraft"
            )
        train = self.crops.subset(self.train_idx)
        return self.train_idx[hard_crops(net, train, d.mine_max_px, d.mine_min_good)]

    def validate(self, nets, device) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        from satpose.training.crop_data import evaluate_crops

        return evaluate_crops(nets.pose, self.val, self.cfg, self.spacecraft.keypoints)

    def record(self) -> dict[str, Any]:
        from satpose.data.crops import crop_camera

        return {
            "path": str(self.data.resolve()),
            "layout": "crops",
            "camera": crop_camera(self.crops).to_dict(),
            "train_split": "crops",
            "val_split": str(self.cfg.data.val_data or "crops (held out)"),
            "n_train": int(len(self.train_idx)),
            "n_val": int(len(self.val)),
            "n_hard": int(self.n_hard),
            "hist_match_target": None,
        }

    def sample_images(self, n: int = 64) -> list[np.ndarray]:
        return list(self.crops.images[self.train_idx[:n]])


def _check_keypoint_count(folder: Path, crops, n: int) -> None:
    """A one-line SatposeError when a crop folder's keypoint columns are not the
    spacecraft's ``n``."""
    k = int(crops.kp.shape[1])
    if k != n:
        raise SatposeError(
            f"{folder}: its crops hold {k} keypoints, its {SPACECRAFT_FILE} names {n}"
        )


def open_source(data: Path, cfg: TrainConfig, *, skip_bad_images: bool = False):
    """The :class:`CropSource` of a crop folder, else the :class:`ImageSource` of a
    dataset (SatposeError naming ``data`` when it is neither)."""
    from satpose.data.crops import is_crop_folder

    cls = CropSource if is_crop_folder(Path(data)) else ImageSource
    return cls(Path(data), cfg, skip_bad_images=skip_bad_images)


__all__ = ["CropSource", "ImageSource", "open_source"]
