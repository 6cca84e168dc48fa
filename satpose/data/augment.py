"""Augmentation: photometric (for the domain gap, on tensors) and geometric (an
in-plane rotation with the label transformed consistently, on numpy images).

Photometric ops use kornia's functional kernels (brightness, contrast, gamma,
Gaussian blur); their random parameters are drawn from an explicit
``torch.Generator``, so a seed gives the same augmentation on any device and in
any process (kornia's own random augmentations draw from torch's global RNG).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from satpose.data.boxes import mask_bbox
from satpose.geometry import (
    Camera,
    bbox_of_points,
    multiply,
    project_points,
    quat_from_axis_angle,
)
from satpose.tango import KEYPOINTS

# --------------------------------------------------------------------------- photometric


class PhotometricConfig(BaseModel):
    """Probabilities and ranges of the photometric augmentations (images in [0, 1])."""

    model_config = ConfigDict(extra="forbid")

    p_brightness: float = Field(0.5, ge=0, le=1)
    brightness: float = Field(0.15, ge=0)  # added offset in [-b, b]
    p_contrast: float = Field(0.5, ge=0, le=1)
    contrast: tuple[float, float] = (0.6, 1.4)  # multiplicative factor
    p_gamma: float = Field(0.3, ge=0, le=1)
    gamma: tuple[float, float] = (0.7, 1.5)  # log-uniform exponent
    p_blur: float = Field(0.3, ge=0, le=1)
    blur_sigma: tuple[float, float] = (0.3, 1.5)  # pixels
    p_noise: float = Field(0.5, ge=0, le=1)
    noise_std: tuple[float, float] = (0.0, 0.06)
    p_erase: float = Field(0.2, ge=0, le=1)
    erase_count: tuple[int, int] = (1, 3)
    erase_size: tuple[float, float] = (0.05, 0.2)  # fraction of the image side
    p_flare: float = Field(0.15, ge=0, le=1)
    flare_radius: tuple[float, float] = (0.05, 0.3)  # fraction of the image side
    flare_intensity: tuple[float, float] = (0.3, 1.0)


def _uniform(n: int, lo: float, hi: float, g, device=None):
    import torch

    return (lo + (hi - lo) * torch.rand(n, generator=g)).to(device)


def photometric_augment(x, cfg: PhotometricConfig | None = None, generator=None):
    """Randomly augment a batch ``(B, C, H, W)`` in [0, 1]; returns a new tensor in [0, 1].

    Each op is applied per image with its probability: brightness offset,
    contrast factor, gamma, Gaussian blur, Gaussian noise, random erasing
    (dropout of 1-3 rectangles, filled with a random gray), and a sun flare /
    glare blob (a bright Gaussian spot with a faint wide halo). All random draws
    come from ``generator`` (a CPU ``torch.Generator``).
    """
    import kornia
    import torch

    cfg = cfg or PhotometricConfig()
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    b, _, h, w = x.shape
    dev = x.device
    out = x.float().clone()

    def pick(p: float):
        return (torch.rand(b, generator=g) < p).to(dev)

    on = pick(cfg.p_brightness)
    f = _uniform(b, -cfg.brightness, cfg.brightness, g, dev) * on
    out = kornia.enhance.adjust_brightness(out, f, clip_output=False)

    on = pick(cfg.p_contrast)
    f = torch.where(on, _uniform(b, *cfg.contrast, g, dev), torch.ones(b, device=dev))
    out = kornia.enhance.adjust_contrast(out, f, clip_output=False).clamp(0, 1)

    on = pick(cfg.p_gamma)
    lg = _uniform(b, float(np.log(cfg.gamma[0])), float(np.log(cfg.gamma[1])), g, dev)
    out = kornia.enhance.adjust_gamma(out, torch.exp(lg * on))

    on = pick(cfg.p_blur)
    sig = _uniform(b, *cfg.blur_sigma, g, dev)
    if bool(on.any()):
        k = 2 * int(np.ceil(3 * cfg.blur_sigma[1])) + 1
        idx = on.nonzero().squeeze(1)
        s = sig[idx][:, None].repeat(1, 2)
        out[idx] = kornia.filters.gaussian_blur2d(out[idx], (k, k), s, border_type="reflect")

    on = pick(cfg.p_noise)
    std = _uniform(b, *cfg.noise_std, g, dev) * on
    noise = torch.randn(out.shape, generator=g).to(dev)
    out = out + noise * std[:, None, None, None]

    yy = torch.arange(h, device=dev, dtype=torch.float32)[:, None]
    xx = torch.arange(w, device=dev, dtype=torch.float32)[None, :]
    side = float(min(h, w))

    on = pick(cfg.p_erase)
    for i in on.nonzero().squeeze(1).tolist():
        n = int(torch.randint(cfg.erase_count[0], cfg.erase_count[1] + 1, (1,), generator=g))
        for _ in range(n):
            eh, ew = (_uniform(2, *cfg.erase_size, g) * side).tolist()
            y0 = float(torch.rand(1, generator=g)) * (h - eh)
            x0 = float(torch.rand(1, generator=g)) * (w - ew)
            val = float(torch.rand(1, generator=g))
            m = (yy >= y0) & (yy < y0 + eh) & (xx >= x0) & (xx < x0 + ew)
            out[i, :, m] = val

    on = pick(cfg.p_flare)
    for i in on.nonzero().squeeze(1).tolist():
        cy, cx = float(torch.rand(1, generator=g)) * h, float(torch.rand(1, generator=g)) * w
        rad = float(_uniform(1, *cfg.flare_radius, g)) * side
        amp = float(_uniform(1, *cfg.flare_intensity, g))
        d2 = (yy - cy) ** 2 + (xx - cx) ** 2
        blob = amp * torch.exp(-d2 / (2 * (0.3 * rad) ** 2)) + 0.25 * amp * torch.exp(
            -d2 / (2 * rad**2)
        )
        out[i] = out[i] + blob

    return out.clamp(0.0, 1.0).to(x.dtype)


# --------------------------------------------------------------------------- geometric


def in_plane_rotation_matrix(camera: Camera, theta: float) -> np.ndarray:
    """2x3 affine pixel map of a camera roll by ``theta`` (rad) about its optical axis.

    A point at camera coordinates p goes to ``Rz(theta) p``; its pixel moves by
    ``K Rz K^-1``, which is affine because Rz keeps z. This is exact without
    distortion for any fx, fy, and also with radial distortion (which commutes
    with a rotation about the optical axis); only the tangential terms p1, p2
    (1e-4 for SPEED+) break it slightly.
    """
    c, s = np.cos(theta), np.sin(theta)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    K = camera.K
    H = K @ Rz @ np.linalg.inv(K)
    return H[:2] / H[2, 2]


def roll_pose(q: np.ndarray, r: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """The label after a camera roll by ``theta`` (rad) about its optical axis (the
    pixel map :func:`in_plane_rotation_matrix`): ``q' = q_z(theta) * q``,
    ``r' = Rz(theta) r``."""
    qz = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.asarray(theta))
    q2 = multiply(qz, np.asarray(q, dtype=np.float64))
    c, s = np.cos(theta), np.sin(theta)
    r2 = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.asarray(r, dtype=np.float64)
    return q2, r2


@dataclass(frozen=True)
class RotatedSample:
    """An image and its label after an in-plane rotation."""

    image: np.ndarray
    q: np.ndarray
    r: np.ndarray
    bbox: np.ndarray
    keypoints: np.ndarray
    mask: np.ndarray | None


def rotate_in_plane(
    image: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    camera: Camera,
    theta: float,
    mask: np.ndarray | None = None,
    keypoints_body: np.ndarray = KEYPOINTS,
) -> RotatedSample:
    """Rotate a full image by ``theta`` (rad) about the principal point with its label.

    The image is warped with :func:`in_plane_rotation_matrix` (bilinear, 0
    outside); the label becomes ``q' = q_z(theta) * q``, ``r' = Rz(theta) r``; the
    projected keypoints are recomputed, and the box comes from the rotated mask
    when one is given (else from the keypoints, a tighter-than-true box);
    ``keypoints_body`` (K, 3) are the spacecraft's keypoints (default Tango's).
    ``camera`` must describe ``image`` (scale it with ``Camera.scaled`` first).
    """
    import cv2

    h, w = image.shape[:2]
    if (w, h) != camera.size:
        raise ValueError(f"image is {w}x{h} but the camera is {camera.width}x{camera.height}")
    A = in_plane_rotation_matrix(camera, theta)
    img2 = cv2.warpAffine(image, A, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    q2, r2 = roll_pose(q, r, theta)
    kp = project_points(keypoints_body, q2, r2, camera)
    mask2, box = None, None
    if mask is not None:
        m8 = np.asarray(mask).astype(np.uint8)
        mask2 = cv2.warpAffine(m8, A, (w, h), flags=cv2.INTER_NEAREST, borderValue=0) > 0
        box = mask_bbox(mask2)
    bbox = np.asarray(box) if box is not None else bbox_of_points(kp)
    return RotatedSample(img2, q2, r2, bbox, kp, mask2)


def random_in_plane_rotation(
    image: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    camera: Camera,
    rng: np.random.Generator,
    max_deg: float = 180.0,
    mask: np.ndarray | None = None,
    keypoints_body: np.ndarray = KEYPOINTS,
) -> RotatedSample:
    """:func:`rotate_in_plane` by an angle uniform in ``[-max_deg, max_deg]``
    (``keypoints_body``: the spacecraft's keypoints, default Tango's)."""
    theta = np.deg2rad(rng.uniform(-max_deg, max_deg))
    return rotate_in_plane(
        image, q, r, camera, float(theta), mask=mask, keypoints_body=keypoints_body
    )


def random_tone_curve(
    img: np.ndarray, rng: np.random.Generator, points: int = 4, monotone_p: float = 0.5
) -> np.ndarray:
    """Style randomisation of a gray image in [0, 1]: intensities remapped by a random
    piecewise-linear curve through (0, a), ``points`` interior knots and (1, b), each
    value uniform in [0, 1]; with probability ``monotone_p`` the values are sorted (a
    random monotone curve: another exposure and material brightness), else left as
    drawn (dark foil can turn bright and back), so shape, not brightness, is what stays.

    Written here because no augmentation library offers a non-monotone random curve
    (kornia's and albumentations' tone curves are monotone S-curves)."""
    xs = np.linspace(0.0, 1.0, points + 2)
    ys = rng.random(points + 2)
    if rng.random() < monotone_p:
        ys = np.sort(ys)
        if rng.random() < 0.5:
            ys = ys[::-1]
    return np.interp(img, xs, ys).astype(np.float32)


def photometric(
    img: np.ndarray, rng: np.random.Generator, cfg: PhotometricConfig | None = None
) -> np.ndarray:
    """:func:`photometric_augment` on one float image ``(H, W)`` in [0, 1] (numpy in
    and out), seeded from ``rng``: the per-item form a data loader worker uses."""
    import torch

    g = torch.Generator().manual_seed(int(rng.integers(0, 2**63 - 1)))
    x = torch.from_numpy(np.ascontiguousarray(img, dtype=np.float32))[None, None]
    return photometric_augment(x, cfg, g)[0, 0].numpy()
