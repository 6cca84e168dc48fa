"""The one evaluator: a split's images through the inference pipeline, scored against
its labels (per-image table and summary in the :mod:`satpose.metrics` layouts).

Used by training-time validation (networks being trained) and by ``satpose
evaluate`` (a run folder's best networks); it imports nothing from training.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from satpose.geometry import Camera
from satpose.inference.pipeline import Pipeline


def true_boxes(
    labels: Sequence,
    images: Sequence[np.ndarray],
    camera: Camera,
    keypoints: np.ndarray | None = None,
) -> np.ndarray:
    """The labels' true boxes ``(N, 4)`` in pixels of their images (from the
    spacecraft's ``keypoints`` where a label has no box; default Tango's)."""
    from satpose.data.boxes import label_box_at

    pairs = zip(labels, images, strict=True)
    out = [label_box_at(lb, camera, (im.shape[1], im.shape[0]), keypoints) for lb, im in pairs]
    return np.stack(out) if out else np.zeros((0, 4))


def _as_pipeline(model, cfg, device, spacecraft=None) -> tuple[Pipeline, list]:
    """``model`` as a pipeline, and the torch modules to put in eval mode meanwhile."""
    if isinstance(model, Pipeline):
        return model, []
    from satpose.inference.torch_backend import torch_pipeline

    detector, pose_net = model
    amp = bool(cfg.runtime.amp) if cfg is not None else False
    pipe = torch_pipeline(detector, pose_net, cfg, device, amp=amp, spacecraft=spacecraft)
    return pipe, [detector, pose_net]


def evaluate_labels(
    model,
    labels: Sequence,
    split,
    camera: Camera,
    cfg=None,
    device="cpu",
    matcher=None,
    *,
    batch_size: int | None = None,
    progress: bool = False,
    desc: str = "evaluate",
    spacecraft=None,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Score ``labels`` (with poses) of ``split`` (its ``image_path(label)`` finds each
    image) through the detector + crop + pose pipeline.

    ``model`` is a :class:`~satpose.inference.pipeline.Pipeline` (any backend) or a
    ``(detector, pose_net)`` pair of torch modules, run with the settings of ``cfg``
    (a :class:`~satpose.config.TrainConfig`; AMP as ``cfg.runtime.amp``) and put in
    eval mode meanwhile (their modes are restored). ``camera`` is the dataset's,
    scaled to each image; ``matcher`` maps each image first (histogram matching).
    ``batch_size`` defaults to ``cfg.data.batch_size`` (16 without ``cfg``).
    ``spacecraft``: the object of a ``(detector, pose_net)`` pair (default Tango); a
    pipeline's is its settings'.

    Returns ``(summary, rows)``: :func:`satpose.metrics.summarize` of the
    :func:`satpose.metrics.per_image_table` rows, plus ``mean_iou_coarse`` (mean IoU
    of the detector's first, whole-image pass alone, None without boxes),
    ``pose_box`` (:func:`pose_box_summary`),
    ``mean_ms_per_image`` (detector + pose wall time), ``n_flagged`` (images whose
    detection is flagged) and the summaries per background and per object size
    (:func:`group_summaries`).
    """
    pipe, modules = _as_pipeline(model, cfg, device, spacecraft)
    bs = batch_size or (int(cfg.data.batch_size) if cfg is not None else 16)
    modes = [m.training for m in modules]
    try:
        for m in modules:
            m.eval()
        cat, per_method = _infer_split(pipe, labels, split, camera, matcher, bs, desc, progress)
    finally:
        for m, mode in zip(modules, modes, strict=True):
            m.train(mode)
    return _scored(cat, per_method, labels)


def _infer_split(
    pipe: Pipeline, labels: Sequence, split, camera: Camera, matcher, bs: int, desc, progress
) -> tuple[dict[str, np.ndarray], dict[str, list]]:
    """The pipeline's outputs on ``labels``' images, batch by batch: ``(each output and
    the true boxes joined, (N, ...); each method's poses, a list of per-batch (q, r))``."""
    from tqdm.auto import tqdm

    from satpose.data.images import read_gray

    body = pipe.settings.spacecraft.keypoints
    keys = ("q", "r", "box", "box_coarse", "box_pose", "det_ms", "pose_ms")
    parts: dict[str, list] = {
        k: [] for k in (*keys, "gt", "method", "width", "flagged", "confidence")
    }
    per_method: dict[str, list] = {}
    with tqdm(total=len(labels), desc=desc, disable=not progress) as bar:
        for s in range(0, len(labels), bs):
            chunk = labels[s : s + bs]
            imgs = [read_gray(split.image_path(lb)) for lb in chunk]
            res = pipe.infer(imgs, camera, matcher=matcher)
            for k in keys:
                parts[k].append(res[k])
            parts["method"].append(np.asarray(res.get("method", ["pose"] * len(chunk))))
            for name, pose in res.get("poses", {}).items():
                per_method.setdefault(name, []).append(pose)
            parts["gt"].append(true_boxes(chunk, imgs, camera, body))
            parts["width"].append(np.array([im.shape[1] for im in imgs], float))
            parts["flagged"].append(np.asarray(res.get("flagged", np.zeros(len(chunk), bool))))
            parts["confidence"].append(
                np.asarray(res.get("confidence", np.full(len(chunk), np.nan)))
            )
            bar.update(len(chunk))
    return {k: np.concatenate(v) for k, v in parts.items()}, per_method


def _scored(cat: dict[str, np.ndarray], per_method: dict[str, list], labels: Sequence):
    """:func:`evaluate_labels`'s ``(summary, rows)`` from :func:`_infer_split`'s outputs."""
    from satpose.metrics import bbox_iou, per_image_table, summarize

    names = [lb.filename for lb in labels]
    q_gt, r_gt = np.stack([lb.q for lb in labels]), np.stack([lb.r for lb in labels])
    rows = per_image_table(names, cat["q"], cat["r"], q_gt, r_gt, cat["box"], cat["gt"])
    for row, method, conf, flag in zip(
        rows, cat["method"], cat["confidence"], cat["flagged"], strict=True
    ):
        row.update(method=str(method), confidence=float(conf), flagged=float(bool(flag)))
    summary = summarize(rows)
    if len(per_method) > 1 or (per_method and "transformer" not in per_method):
        # one summary per method on the same images and boxes (Table II's rows)
        summary["methods"] = {
            name: _method_summary(name, poses, names, q_gt, r_gt, cat["box"], cat["gt"])
            for name, poses in per_method.items()
        }
        used, counts = np.unique(cat["method"].astype(str), return_counts=True)
        summary["method_counts"] = {str(k): int(v) for k, v in zip(used, counts, strict=True)}
    iou0 = bbox_iou(cat["box_coarse"], cat["gt"])
    summary["mean_iou_coarse"] = float(np.nanmean(iou0)) if np.isfinite(iou0).any() else None
    summary["pose_box"] = pose_box_summary(cat["box_pose"], cat["box"], cat["gt"])
    summary["mean_ms_per_image"] = float(np.mean(cat["det_ms"] + cat["pose_ms"]))
    summary["n_flagged"] = int(cat["flagged"].sum())
    summary["flags"] = flag_summary(cat["flagged"], np.array([r["e_rot_deg"] for r in rows]))
    summary |= group_summaries(rows, labels, cat["gt"], cat["width"])
    return summary, rows


def flag_summary(flagged: np.ndarray, e_rot_deg: np.ndarray, target_deg: float = 10.0) -> dict:
    """What ``flagged`` caught: of the images whose rotation error is over
    ``target_deg`` (wrong poses) the share flagged, and of the others the share flagged
    (None where there are none), and the counts behind both shares."""
    flagged = np.asarray(flagged, dtype=bool)
    wrong = np.nan_to_num(np.asarray(e_rot_deg, dtype=np.float64), nan=180.0) > target_deg
    return {
        "target_deg": target_deg,
        "n_wrong": int(wrong.sum()),
        "flagged_wrong": float(flagged[wrong].mean()) if wrong.any() else None,
        "flagged_right": float(flagged[~wrong].mean()) if (~wrong).any() else None,
        "n_right": int((~wrong).sum()),
        "n_flagged_wrong": int(flagged[wrong].sum()),
        "n_flagged_right": int(flagged[~wrong].sum()),
    }


def pose_box_summary(box_pose: np.ndarray, box: np.ndarray, box_gt: np.ndarray) -> dict | None:
    """IoU statistics of the pose's box (``box_pose``, the keypoints projected under
    the PnP pose) where there is one and the detector's ``box`` elsewhere: ``n_pose``
    (images with a pose box), ``mean_iou``, ``median_iou``, ``share_iou_under_half``
    over the images with a true box; None without pose boxes or true boxes."""
    from satpose.metrics import bbox_iou

    has = np.isfinite(box_pose).all(1)
    with_gt = np.isfinite(box_gt).all(1)
    if not has.any() or not with_gt.any():
        return None
    iou = np.nan_to_num(bbox_iou(np.where(has[:, None], box_pose, box), box_gt), nan=0.0)[with_gt]
    return {
        "n_pose": int(has.sum()),
        "mean_iou": float(np.mean(iou)),
        "median_iou": float(np.median(iou)),
        "share_iou_under_half": float(np.mean(iou < 0.5)),
    }


def group_summaries(rows, labels: Sequence, box_gt: np.ndarray, widths: np.ndarray) -> dict:
    """``by_background`` (the labels' ``background``, where they record one) and
    ``by_size`` (:func:`satpose.metrics.size_classes`) summaries of the rows."""
    from satpose.metrics import size_classes, summarize_groups

    groups = {"size": size_classes(box_gt, widths)}
    bg = [str(lb.extra.get("background") or "") for lb in labels]
    if any(bg):
        groups = {"background": bg, **groups}
    return summarize_groups(rows, groups)


def _method_summary(name, poses, names, q_gt, r_gt, box, gt) -> dict:
    """One pose method's summary. Keypoints + PnP finds no pose on some images by
    design (too few confident keypoints): its row is over the images where it found
    one, with ``n_found`` of ``n_images`` (every other method's pose statistics are
    None when any pose is missing, see :func:`summarize`)."""
    from satpose.metrics import per_image_table, summarize

    q, r = np.concatenate([p[0] for p in poses]), np.concatenate([p[1] for p in poses])
    found = np.isfinite(q).all(1) & np.isfinite(r).all(1)
    if name != "keypoints" or found.all() or not found.any():
        return summarize(per_image_table(names, q, r, q_gt, r_gt, box, gt))
    kept = [n for n, f in zip(names, found, strict=True) if f]
    s = summarize(
        per_image_table(kept, q[found], r[found], q_gt[found], r_gt[found], box[found], gt[found])
    )
    return s | {"n_found": int(found.sum()), "n_images": int(len(found))}
