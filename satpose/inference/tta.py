"""Test-time augmentation: each network also sees exact mirror or quarter-turn copies
of its input, and their answers are mapped back and averaged.

Only transforms that are exact on the pixel grid are used, so that mapping an answer
back is exact too (no resampling):

- the detector's input mirrored left-right and top-bottom (a box's edges swap and
  reflect, ``x_n -> 1 - x_n`` in the normalised coordinates of its input); the boxes
  are averaged, the least confidence kept;
- the pose network's square crop turned by quarter-turns (``np.rot90``); each copy's
  keypoint heatmaps are turned back and their softmax probabilities averaged. A
  mirror would change the spacecraft's handedness, so the pose network never sees
  one. Other outputs (the transformer's crop-relative ``t`` and ``q``) come from the
  unturned crop alone: a turned crop's allocentric pose is not its turned pose.

Measured on the shipped quick model (docs/model.md): the mean IoU up by 0.016, the
keypoints found on more images and the median rotation error down by a quarter, for
about 2.3 times the time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from satpose.model.heatmaps import softmax_maps

#: the detector's views: (mirror left-right, mirror top-bottom)
FLIPS = ((False, False), (True, False), (False, True))


def _flip(x: np.ndarray, lr: bool, tb: bool) -> np.ndarray:
    if lr:
        x = x[..., ::-1]
    if tb:
        x = x[..., ::-1, :]
    return x


def _unflip_boxes(out: np.ndarray, lr: bool, tb: bool) -> np.ndarray:
    """Normalised boxes ``(B, 4 or 5)`` of a mirrored input back to the original's."""
    b = np.array(out, dtype=np.float64)
    if lr:
        b[:, [0, 2]] = 1.0 - b[:, [2, 0]]
    if tb:
        b[:, [1, 3]] = 1.0 - b[:, [3, 1]]
    return b


def detect_flipped(run_detector: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """``run_detector`` on ``x (B, 1, h, w)`` and its mirror copies (one batch of
    ``3B``): the mean box, and the least confidence of the copies when it gives one."""
    n = len(x)
    views = np.concatenate([_flip(x, lr, tb) for lr, tb in FLIPS])
    out = np.asarray(run_detector(np.ascontiguousarray(views)), dtype=np.float64)
    if out.ndim != 2 or out.shape[0] != len(views):
        return out  # not a box batch: the caller's shape check reports it
    parts = [_unflip_boxes(out[i * n : (i + 1) * n], *f) for i, f in enumerate(FLIPS)]
    merged = np.mean(parts, axis=0)
    if out.shape[1] == 5:
        merged[:, 4] = np.min([p[:, 4] for p in parts], axis=0)
    return merged


def pose_rotated(
    run_pose: Callable[[np.ndarray], Mapping[str, np.ndarray]], x: np.ndarray, turns: int
) -> dict[str, np.ndarray]:
    """``run_pose`` on crops ``x (B, 1, H, W)`` turned by ``0 .. turns - 1`` quarter-
    turns (``turns`` 1, 2 or 4; 4 needs square crops), in one batch of ``turns * B``:
    the heatmaps turned back and averaged as probabilities (returned as their log)
    with the copies' disagreement on each keypoint (``keypoint_spread``,
    :func:`peak_spread`), every other output of the unturned crops."""
    if turns not in (1, 2, 4):
        raise ValueError(f"turns must be 1, 2 or 4, got {turns}")
    if turns == 4 and x.shape[-1] != x.shape[-2]:
        raise ValueError(f"quarter-turns need square crops, got {x.shape[-2]}x{x.shape[-1]}")
    if turns == 1:
        return dict(run_pose(x))
    n, step = len(x), 4 // turns  # two views: the crop and its half-turn
    ks = [i * step for i in range(turns)]
    views = np.concatenate([np.rot90(x, k, axes=(-2, -1)) for k in ks])
    out = run_pose(np.ascontiguousarray(views))
    res = {name: np.asarray(v)[:n] for name, v in out.items()}
    if "heatmaps" in out:
        hm = np.asarray(out["heatmaps"])
        probs = [
            softmax_maps(np.rot90(hm[i * n : (i + 1) * n], -k, axes=(-2, -1)))
            for i, k in enumerate(ks)
        ]
        res["heatmaps"] = np.log(np.maximum(np.mean(probs, axis=0), 1e-30)).astype(np.float32)
        res["keypoint_spread"] = peak_spread(np.stack(probs))
    return res


def peak_spread(probs: np.ndarray) -> np.ndarray:
    """``(B, K)``: how far apart the turned copies put each keypoint, from their
    heatmap probabilities turned back ``(T, B, K, h, w)``: the RMS distance of each
    copy's peak cell from the copies' mean peak, over the map's width (a share of the
    crop's side). A network that sees the same view turned and answers alike is sure
    of it; one that puts a keypoint at its symmetric counterpart on some turns is not."""
    t, b, k, h, w = probs.shape
    flat = probs.reshape(t, b, k, h * w).argmax(-1)
    peaks = np.stack([flat % w, flat // w], axis=-1).astype(np.float64)  # (T, B, K, 2)
    d2 = np.sum((peaks - peaks.mean(0)) ** 2, axis=-1)
    return (np.sqrt(d2.mean(0)) / w).astype(np.float32)


__all__ = ["FLIPS", "detect_flipped", "peak_spread", "pose_rotated"]
