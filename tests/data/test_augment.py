"""Photometric augmentation (seeded) and the in-plane rotation with its label."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from satpose.data.augment import (
    PhotometricConfig,
    in_plane_rotation_matrix,
    photometric_augment,
    random_in_plane_rotation,
    rotate_in_plane,
)
from satpose.geometry import Camera, angle_between, backproject, project_points
from satpose.tango import KEYPOINTS

OPS = ["brightness", "contrast", "gamma", "blur", "noise", "erase", "flare"]


def _only(op: str | None) -> PhotometricConfig:
    return PhotometricConfig(**{f"p_{o}": (1.0 if o == op else 0.0) for o in OPS})


def _batch() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    x = torch.zeros(4, 1, 48, 64)
    x[:, :, 12:36, 16:48] = 0.3 + 0.4 * torch.rand(4, 1, 24, 32, generator=g)
    return x


def test_photometric_seeded_and_in_range() -> None:
    x = _batch()
    cfg = PhotometricConfig(**{f"p_{o}": 1.0 for o in OPS})
    a = photometric_augment(x, cfg, torch.Generator().manual_seed(5))
    b = photometric_augment(x, cfg, torch.Generator().manual_seed(5))
    c = photometric_augment(x, cfg, torch.Generator().manual_seed(6))
    assert a.shape == x.shape and a.dtype == x.dtype
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    assert torch.equal(x, _batch())  # input untouched


def test_photometric_all_off_is_identity() -> None:
    x = _batch()
    out = photometric_augment(x, _only(None), torch.Generator().manual_seed(0))
    torch.testing.assert_close(out, x)


@pytest.mark.parametrize("op", OPS)
def test_each_photometric_op_changes_the_image(op: str) -> None:
    x = _batch()
    out = photometric_augment(x, _only(op), torch.Generator().manual_seed(1))
    changed = (out - x).abs().flatten(1).amax(1)
    assert bool((changed > 1e-3).all()), op


def test_flare_brightens_and_erase_makes_flat_blocks() -> None:
    x = _batch()
    fl = photometric_augment(x, _only("flare"), torch.Generator().manual_seed(2))
    assert bool((fl >= x - 1e-6).all()) and float((fl - x).mean()) > 0
    er = photometric_augment(x, _only("erase"), torch.Generator().manual_seed(2))
    d = (er != x).flatten(1).float().mean(1)
    assert bool((d > 0).all()) and bool((d < 0.6).all())


CAMERAS = {
    "speed": Camera.speed().scaled(480, 300),
    "anisotropic": Camera(760.0, 730.0, 241.0, 147.0, 480, 300),
    "speedplus": Camera.speedplus().scaled(480, 300),
}


def _dot_image(uv: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Soft Gaussian dots (sigma 1.2 px) centred exactly at ``uv``."""
    w, h = size
    yy, xx = np.mgrid[:h, :w].astype(np.float64)
    img = np.zeros((h, w))
    for u, v in uv:
        img += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 1.2**2))
    return img.astype(np.float32)


def _centroids(img: np.ndarray, near: np.ndarray, r: int = 4) -> np.ndarray:
    out = []
    for u, v in near:
        x0, y0 = int(round(u)), int(round(v))
        p = img[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1].astype(np.float64)
        yy, xx = np.mgrid[y0 - r : y0 + r + 1, x0 - r : x0 + r + 1]
        out.append([(p * xx).sum() / p.sum(), (p * yy).sum() / p.sum()])
    return np.array(out)


@pytest.mark.parametrize("name", list(CAMERAS))
@pytest.mark.parametrize("theta_deg", [23.0, -140.0])
def test_rotated_label_projects_onto_rotated_image(name: str, theta_deg: float) -> None:
    camera = CAMERAS[name]
    q = np.array([0.3, -0.5, 0.7, 0.4])
    q = q / np.linalg.norm(q)
    r = backproject(np.array([250.0, 140.0]), np.array(9.0), camera)
    kp = project_points(KEYPOINTS, q, r, camera)
    img = _dot_image(kp, camera.size)
    out = rotate_in_plane(img, q, r, camera, np.deg2rad(theta_deg))
    # keypoints of the new label, projected with the same camera, sit on the dots
    kp2 = project_points(KEYPOINTS, out.q, out.r, camera)
    np.testing.assert_allclose(out.keypoints, kp2)
    inside = np.all((kp2 > 6) & (kp2 < np.array(camera.size) - 6), axis=1)
    # keep only isolated dots (antenna tips can sit close to corners)
    gap = np.linalg.norm(kp2[:, None] - kp2[None], axis=-1) + 1e9 * np.eye(len(kp2))
    use = inside & (gap.min(1) > 12)
    assert use.sum() >= 4
    err = np.linalg.norm(_centroids(out.image, kp2[use]) - kp2[use], axis=1)
    tol = 0.15 if name != "speedplus" else 0.35  # tangential distortion breaks exactness
    assert err.max() < tol, err
    assert np.linalg.norm(out.r) == pytest.approx(np.linalg.norm(r))
    assert out.r[2] == pytest.approx(r[2])


def test_rotation_label_algebra() -> None:
    camera = CAMERAS["speed"]
    q = np.array([1.0, 0.0, 0.0, 0.0])
    r = np.array([0.5, -0.2, 10.0])
    img = np.zeros((300, 480), np.float32)
    same = rotate_in_plane(img, q, r, camera, 0.0)
    np.testing.assert_allclose(same.q, q, atol=1e-15)
    np.testing.assert_allclose(same.r, r, atol=1e-15)
    np.testing.assert_allclose(in_plane_rotation_matrix(camera, 0.0), np.eye(3)[:2], atol=1e-12)
    a = rotate_in_plane(img, q, r, camera, 0.3)
    ab = rotate_in_plane(a.image, a.q, a.r, camera, 0.4)
    c = rotate_in_plane(img, q, r, camera, 0.7)
    assert angle_between(ab.q, c.q) < 1e-12
    np.testing.assert_allclose(ab.r, c.r, atol=1e-12)
    # hand-computed: 90 degrees about the optical axis maps x to y
    d = rotate_in_plane(img, q, r, camera, np.pi / 2)
    np.testing.assert_allclose(d.r, [0.2, 0.5, 10.0], atol=1e-12)
    np.testing.assert_allclose(d.q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-12)


def test_rotation_box_from_mask_and_errors() -> None:
    camera = CAMERAS["speed"]
    q = np.array([0.9, 0.1, -0.3, 0.2])
    q = q / np.linalg.norm(q)
    r = backproject(np.array([240.0, 150.0]), np.array(8.0), camera)
    kp = project_points(KEYPOINTS, q, r, camera)
    mask = np.zeros((300, 480), np.uint8)
    cv2.fillConvexPoly(mask, cv2.convexHull(np.rint(kp).astype(np.int32)), 1)
    out = random_in_plane_rotation(
        mask.astype(np.float32), q, r, camera, np.random.default_rng(0), mask=mask
    )
    ys, xs = np.nonzero(out.mask)
    edges = [xs.min() - 0.5, ys.min() - 0.5, xs.max() + 0.5, ys.max() + 0.5]
    np.testing.assert_allclose(out.bbox, edges)
    hull_box = np.concatenate([out.keypoints.min(0), out.keypoints.max(0)])
    assert np.all(np.abs(out.bbox - hull_box) < 2.0)
    with pytest.raises(ValueError, match="camera"):
        rotate_in_plane(np.zeros((10, 10)), q, r, camera, 0.1)


def test_numpy_photometric_is_seeded_by_rng() -> None:
    from satpose.data.augment import photometric

    img = _batch()[0, 0].numpy()
    cfg = PhotometricConfig(**{f"p_{o}": 1.0 for o in OPS})
    a = photometric(img, np.random.default_rng(3), cfg)
    b = photometric(img, np.random.default_rng(3), cfg)
    c = photometric(img, np.random.default_rng(4), cfg)
    assert a.shape == img.shape and a.dtype == np.float32
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_random_tone_curve_is_piecewise_linear_through_its_knots():
    from satpose.data.augment import random_tone_curve

    img = np.linspace(0.0, 1.0, 11, dtype=np.float32)[None]  # knots at 0, 0.2, ... 1
    draws = np.random.default_rng(3)
    ys = draws.random(6)  # what the curve draws first: its six knot values
    monotone = draws.random() < 0.5
    out = random_tone_curve(img, np.random.default_rng(3), points=4)
    if monotone:  # sorted, maybe reversed: then only the set of knot values is kept
        assert sorted(out[0, ::2].tolist()) == pytest.approx(sorted(ys.tolist()))
    else:
        np.testing.assert_allclose(out[0, ::2], ys, rtol=1e-6)
    # between knots the curve is the midpoint of its neighbours
    np.testing.assert_allclose(out[0, 1::2], (out[0, :-1:2] + out[0, 2::2]) / 2, atol=1e-6)
    assert out.dtype == np.float32 and out.min() >= 0.0 and out.max() <= 1.0


def test_random_tone_curve_monotone_when_asked():
    from satpose.data.augment import random_tone_curve

    img = np.linspace(0.0, 1.0, 200, dtype=np.float32)[None]
    for seed in range(20):
        d = np.diff(random_tone_curve(img, np.random.default_rng(seed), monotone_p=1.0)[0])
        assert (d >= -1e-7).all() or (d <= 1e-7).all()
    flips = [random_tone_curve(img, np.random.default_rng(s), monotone_p=0.0)[0] for s in range(20)]
    assert any(np.diff(np.sign(np.diff(f))).any() for f in flips)  # some are not monotone


def test_style_p_applies_the_curve_to_training_crops():
    from satpose.config.schema import AugmentConfig
    from satpose.training.torch_data import augment_crop

    img = np.tile(np.arange(64, dtype=np.uint8) * 4, (64, 1))
    plain = AugmentConfig(photometric_p=0.0, blur_noise_p=0.0)
    styled = AugmentConfig(photometric_p=0.0, blur_noise_p=0.0, style_p=1.0)
    a = augment_crop(img, plain, np.random.default_rng(0))
    b = augment_crop(img, styled, np.random.default_rng(0))
    np.testing.assert_allclose(a, img / 255.0, atol=1e-6)
    assert np.abs(a - b).max() > 0.05
    with pytest.raises(ValueError):
        AugmentConfig(style_p=1.5)
