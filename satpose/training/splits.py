"""Which labelled images a run trains and validates on, and its histogram target."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from satpose.config import TrainConfig
from satpose.data.images import list_images, read_gray
from satpose.data.labels import Label
from satpose.data.layout import Dataset, Split
from satpose.data.preprocess import HistogramMatcher
from satpose.data.validate import Problem, check_images, describe_problems
from satpose.errors import SatposeError


@dataclass(frozen=True)
class TrainSplits:
    """Training and validation labels, the splits holding their images, and the
    names recorded in ``dataset.json``."""

    train: list[Label]
    val: list[Label]
    train_split: Split
    val_split: Split
    train_name: str
    val_name: str
    skipped: tuple[Problem, ...] = ()  # bad images left out (skip_bad_images)


def _validation_name(ds: Dataset) -> str | None:
    for n in ds.split_names():
        if n.split("/")[-1] in ("validation", "val"):
            return n
    return None


def split_indices(
    n: int, cfg: TrainConfig, *, hold_out: bool, what: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """Indices of ``n`` items to train on and, with ``hold_out``, the
    ``data.val_fraction`` held out for validation (None without); the training ones
    capped at ``data.max_train_images``; deterministic in the seed. SatposeError when
    too few are left to train on (``what`` names the items)."""
    d = cfg.data
    rng = np.random.default_rng([cfg.seed, 1234])
    train, val = np.arange(n), None
    if hold_out:
        order = rng.permutation(n)
        n_val = max(1, int(round(d.val_fraction * n)))
        if n - n_val < 1:
            raise SatposeError(f"{what}: too few to hold out a validation set")
        val, train = np.sort(order[:n_val]), np.sort(order[n_val:])
    if d.max_train_images is not None and len(train) > d.max_train_images:
        train = train[np.sort(rng.permutation(len(train))[: d.max_train_images])]
    return train, val


def select_splits(ds: Dataset, cfg: TrainConfig) -> TrainSplits:
    """Training and validation labels (and their splits), deterministic in the seed.

    Without a validation split, ``data.val_fraction`` of the training split is held
    out. ``data.max_train_images`` / ``max_val_images`` cap the sizes.
    """
    d = cfg.data
    train_split = ds.split(d.train_split)
    labelled = [lb for lb in train_split.labels if lb.has_pose]
    val_name = d.val_split or _validation_name(ds)
    what = f"{ds.root}: labelled images"
    keep, held = split_indices(len(labelled), cfg, hold_out=val_name is None, what=what)
    train = [labelled[i] for i in keep]
    if held is None:
        val_split = ds.split(val_name)
        val = [lb for lb in val_split.labels if lb.has_pose]
    else:
        val = [labelled[i] for i in held]
        val_split, val_name = train_split, f"{train_split.name} (held out)"
    if d.max_val_images is not None and len(val) > d.max_val_images:
        val = val[: d.max_val_images]
    if not train or not val:
        raise SatposeError(f"{ds.root}: no labelled images in the training or validation split")
    return TrainSplits(train, val, train_split, val_split, train_split.name, val_name)


def check_split_images(ds: Dataset, splits: TrainSplits, *, skip_bad: bool = False) -> TrainSplits:
    """Check every training and validation image before the first step (headers, end
    markers, aspect ratio: :func:`satpose.data.validate.check_images`). Bad images are
    one SatposeError listing them all, or with ``skip_bad`` are left out (listed in
    ``skipped``)."""
    paths = {
        "train": [splits.train_split.image_path(lb) for lb in splits.train],
        "val": [splits.val_split.image_path(lb) for lb in splits.val],
    }
    problems = check_images(list(dict.fromkeys(paths["train"] + paths["val"])), ds.camera)
    if not problems:
        return splits
    n = len(set(paths["train"]) | set(paths["val"]))
    if not skip_bad:
        raise SatposeError(
            f"{ds.root}: {len(problems)} of {n} training / validation images cannot be used:\n"
            f"{describe_problems(problems)}\n"
            "fix or remove them (satpose validate lists every problem of the dataset), "
            "or skip them with --skip-bad-images"
        )
    bad = {p.file for p in problems}
    train = [lb for lb, p in zip(splits.train, paths["train"], strict=True) if str(p) not in bad]
    val = [lb for lb, p in zip(splits.val, paths["val"], strict=True) if str(p) not in bad]
    if not train or not val:
        raise SatposeError(f"{ds.root}: no usable training or validation images left")
    return replace(splits, train=train, val=val, skipped=tuple(problems))


def build_matcher(ds: Dataset, name: str | None, n: int = 64) -> HistogramMatcher | None:
    """A :class:`HistogramMatcher` to the images of split ``name`` (or a folder)."""
    if not name:
        return None
    if Path(name).is_dir():
        paths = list_images([Path(name)])[:n]
    else:
        sp = ds.split(name)
        paths = [sp.image_path(lb) for lb in sp.labels[:n]]
    return HistogramMatcher.from_images(read_gray(p) for p in paths)
