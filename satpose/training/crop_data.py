"""Training on a crop dataset (:mod:`satpose.data.crops`): its torch dataset, its
validation and hard-example mining.

Items are the pose network's part of :class:`~satpose.training.torch_data.PoseTrainDataset`'s
(``crop_image``, ``t``, ``q``, ``crop``, ``kp``, ``kp_valid``, ``index``): the crop is
already cut, so there is no detector input. Training crops get the photometric
augmentation of image datasets (:func:`~satpose.training.torch_data.augment_crop`)
and, with probability ``data.augment.rotate_p``, an in-plane rotation (any angle) with
a little zoom and shift: the keypoint targets follow the warp exactly, the
transformer's pose targets follow it as nearly as a rigid pose can
(:func:`warped_pose_targets`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from satpose.config import TrainConfig
from satpose.data.crops import CropSet, crop_camera
from satpose.errors import SatposeError
from satpose.geometry import CropTransform
from satpose.model.pose_param import encode_pose
from satpose.tango import KEYPOINTS
from satpose.training.torch_data import augment_crop


def warped_pose_targets(
    t: np.ndarray,
    q: np.ndarray,
    affine: np.ndarray,
    kp: np.ndarray,
    crop: CropTransform,
    camera,
    body: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The transformer's targets ``(t_param, q_param)`` of a crop warped by ``affine``:
    the targets turned with the warp (:func:`~satpose.model.pose_param.warp_targets`),
    then the pose refined to put the ``body`` keypoints (K, 3) on their warped pixels
    ``kp`` (K, 2, crop pixels). A 2-D turn of an off-centre view is no rigid view; the
    refined pose is the nearest one (on the crop-training warps, the keypoints' worst
    distance from their warped pixels: median 0.544 px of 160 against 0.916 px unrefined;
    tests/model/test_pose_param.py)."""
    from satpose.geometry.pnp import refine_pose
    from satpose.model.pose_param import decode_pose, warp_targets

    t2, q2 = warp_targets(t, q, affine, crop.out_w)
    q0, r0 = decode_pose(t2[None], q2[None], crop, camera)
    q1, r1 = q0[0], r0[0]
    ok = np.isfinite(kp).all(1)
    if ok.sum() >= 4:
        qr, rr = refine_pose(crop.to_full(kp[ok]), body[ok], camera, q1, r1)
        if np.isfinite(qr).all() and np.isfinite(rr).all() and rr[2] > 0:
            q1, r1 = qr, rr
    t3, q3 = encode_pose(q1, r1, crop, camera)
    return t3[0], q3[0]


def warp_crop(
    img: np.ndarray, kp: np.ndarray, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An 8-bit crop turned in-plane by any angle about its centre, zoomed by up to
    10 % and shifted by up to 6 % of its side, and its keypoints ``(K, 2)`` mapped the
    same way (outside the crop there is nothing: black)."""
    import cv2

    s = img.shape[0]
    c = (s - 1) / 2.0
    m = cv2.getRotationMatrix2D((c, c), rng.uniform(-180, 180), np.exp(rng.uniform(-0.1, 0.1)))
    m[:, 2] += rng.uniform(-0.06, 0.06, 2) * s
    out = cv2.warpAffine(img, m, (s, s), flags=cv2.INTER_LINEAR, borderValue=0)
    return out, (kp @ m[:, :2].T + m[:, 2]).astype(np.float32), m


def _inside(kp: np.ndarray, s: int) -> np.ndarray:
    return ((kp >= -0.5) & (kp <= s - 0.5)).all(-1)


class CropTrainDataset(Dataset):
    """The crops ``indices`` of a :class:`CropSet` as training (or validation) items;
    item randomness from ``(seed, epoch, index)``, as for image datasets."""

    def __init__(
        self,
        crops: CropSet,
        cfg: TrainConfig,
        *,
        seed: int,
        indices: np.ndarray | None = None,
        train: bool = True,
        backgrounds=None,
        body: np.ndarray | None = None,
    ) -> None:
        self.crops, self.cfg, self.seed, self.train = crops, cfg, int(seed), train
        self.backgrounds = backgrounds if crops.masks is not None else None
        self.indices = np.arange(len(crops)) if indices is None else np.asarray(indices)
        self.camera = crop_camera(crops)
        self.warp = train and cfg.data.augment.enabled
        # the transformer's targets are warped too where the run trains that head
        heads, frozen = cfg.model.pose.heads, cfg.optim.freeze
        self.pose_targets = "transformer" in heads and "transformer" not in frozen
        self.body = KEYPOINTS if body is None else np.asarray(body, dtype=np.float64)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        j = int(self.indices[i])
        c = self.crops
        rng = np.random.default_rng([self.seed, self.epoch, int(i), 7])
        img, kp, s = c.images[j], c.kp[j].astype(np.float32), c.size
        aug = self.cfg.data.augment
        rng_bg = np.random.default_rng([self.seed, self.epoch, int(i), 13])
        swap = self.train and aug.enabled and self.backgrounds is not None
        if swap and rng_bg.random() < aug.background_p:
            from satpose.training.background_swap import swap_crop

            window = CropTransform(*c.crop[j], s, s)
            size = (self.camera.width, self.camera.height)
            img = swap_crop(img, c.masks[j], window, size, self.backgrounds, rng_bg)
        crop = CropTransform(*c.crop[j], s, s)
        t, q = encode_pose(c.q[j], c.r[j], crop, self.camera)
        t, q = t[0], q[0]
        if self.warp and aug.rotate_p > 0 and rng.random() < aug.rotate_p:
            img, kp, m = warp_crop(img, kp, rng)
            if self.pose_targets:
                t, q = warped_pose_targets(t, q, m, kp, crop, self.camera, self.body)
        x = augment_crop(img, aug, rng) if self.train else img.astype(np.float32) / 255.0
        return {
            "crop_image": torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))[None],
            "t": torch.from_numpy(t.astype(np.float32)),
            "q": torch.from_numpy(q.astype(np.float32)),
            "crop": torch.from_numpy(crop.as_array()),
            "kp": torch.from_numpy(np.nan_to_num(kp)),
            "kp_valid": torch.from_numpy(_inside(kp, s)),
            "index": torch.tensor(i),
        }


def network_outputs(net, images: np.ndarray, batch: int = 100) -> dict[str, np.ndarray]:
    """The pose network's outputs (numpy) on 8-bit crops ``images (N, s, s)``, in
    batches, without gradients (the caller sets the network's mode)."""
    param = next(net.parameters())
    with torch.no_grad():
        parts = [
            net(torch.from_numpy(images[i : i + batch, None] / np.float32(255)).to(param.device))
            for i in range(0, len(images), batch)
        ]
    return {k: torch.cat([p[k] for p in parts]).float().cpu().numpy() for k in parts[0]}


def _as_failed(q: np.ndarray, r: np.ndarray, q_gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses with the unsolved rows (not finite) replaced by a half turn of the truth at
    the camera's centre: 180 deg and 100 % relative error, the worst a crop scores."""
    from satpose.geometry.quaternion import multiply

    bad = ~(np.isfinite(q).all(1) & np.isfinite(r).all(1))
    q, r = q.copy(), r.copy()
    q[bad] = multiply(q_gt[bad], np.array([0.0, 1.0, 0.0, 0.0]))
    r[bad] = 0.0
    return q, r


def evaluate_crops(
    net, crops: CropSet, cfg: TrainConfig, keypoints: np.ndarray | None = None
) -> tuple[dict[str, Any], list[dict]]:
    """Score the pose network on validation crops, decoded as the pipeline decodes
    (:func:`~satpose.inference.decode.decode_outputs` with the config's thresholds and
    the spacecraft's ``keypoints`` (K, 3), default Tango's; no test-time aids):
    ``(summary, rows)`` as :func:`satpose.metrics.summarize` and
    :func:`~satpose.metrics.per_image_table` give them (no boxes), a crop without a
    pose counted as 180 deg and 100 %; the summary also holds ``methods`` (each
    method alone, the same rule), ``kp_median_px`` (the keypoints' median error in
    crop pixels, over those inside the crop) and ``pnp_share`` (crops with a PnP
    pose)."""
    from satpose.inference.decode import KeypointSettings, decode_outputs
    from satpose.metrics import per_image_table, summarize

    mode = net.training
    net.eval()
    try:
        out = network_outputs(net, crops.images, cfg.data.batch_size * 4)
    finally:
        net.train(mode)
    s, cam = crops.size, crop_camera(crops)
    windows = [CropTransform(*c, s, s) for c in crops.crop]
    settings = KeypointSettings.from_config(cfg.model.pose.keypoints)
    dec = decode_outputs(out, windows, [cam] * len(windows), settings, keypoints)
    names = [str(i) for i in range(len(crops))]

    def table(q, r):
        q, r = _as_failed(q, r, crops.q)
        return per_image_table(names, q, r, crops.q, crops.r)

    rows = table(dec["q"], dec["r"])
    summary = summarize(rows)
    summary["methods"] = {m: summarize(table(*qr)) for m, qr in dec["poses"].items()}
    if "keypoints" in dec:
        uv = np.stack([w.to_crop(u) for w, u in zip(windows, dec["keypoints"], strict=True)])
        inside = _inside(crops.kp, s)
        err = np.linalg.norm(uv - crops.kp, axis=-1)[inside]
        summary["kp_median_px"] = float(np.median(err)) if err.size else None
        summary["pnp_share"] = float(np.mean(dec["pnp_ok"]))
    summary["mean_iou_coarse"] = None
    return summary, rows


def keypoint_net(source: str):
    """The pose network of a run folder or shipped model with its keypoint head alone,
    in eval mode (SatposeError when its weights have no keypoint head)."""
    from satpose.model import create_pose_net
    from satpose.model.config import PoseNetConfig
    from satpose.model.weights import load_state_dict_checked, load_weights
    from satpose.zoo import resolve_run

    path = resolve_run(source) / "pose.safetensors"
    state, config = load_weights(path, kind="pose")
    if "keypoints" not in config.get("heads", []):
        raise SatposeError(f"{path}: no keypoint head to mine hard crops with")
    net = create_pose_net(PoseNetConfig(**{**config, "heads": ["keypoints"]})).eval()
    heads = tuple(m for mods in net.HEAD_MODULES.values() for m in mods)
    load_state_dict_checked(net, state, path, optional=heads)  # a transformer head dropped
    return net


def hard_crops(net, crops: CropSet, max_px: float, min_good: int, chunk: int = 1000) -> np.ndarray:
    """Indices of the crops on which the pose network ``net`` (no test-time aids) puts
    fewer than ``min_good`` keypoints within ``max_px`` crop pixels of the truth
    (keypoints outside the crop never count): too few for a PnP pose where the
    pipeline asks for 6 inliers within 4 crop pixels. Decoded ``chunk`` crops at a
    time: the heatmaps of a whole crop folder do not fit in memory."""
    from satpose.model.heatmaps import decode_heatmaps

    mode = net.training
    net.eval()
    try:
        uv = np.concatenate(
            [
                decode_heatmaps(
                    network_outputs(net, crops.images[i : i + chunk])["heatmaps"],
                    net.heatmap_stride,
                )[0]
                for i in range(0, len(crops.images), chunk)
            ]
        )
    finally:
        net.train(mode)
    close = np.linalg.norm(uv - crops.kp, axis=-1) <= max_px
    good = (_inside(crops.kp, crops.size) & close).sum(1)
    return np.flatnonzero(good < min_good)


__all__ = [
    "CropTrainDataset",
    "evaluate_crops",
    "hard_crops",
    "keypoint_net",
    "network_outputs",
    "warp_crop",
    "warped_pose_targets",
]
