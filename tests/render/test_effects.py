"""Camera effects on compact layers against a plain full-frame reference, the sensor
noise, stars, the noise textures, the Earth's chart and the mesh winding."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.geometry import Camera
from satpose.render.camera_effects import (
    FULL_WIDTH,
    add_stars,
    apply_camera_effects,
    noise_table,
    veiling_glare,
)
from satpose.render.layers import RenderLayers
from satpose.render.scene import LIGHTBOX, SYNTHETIC, SceneParams

W, H = 960, 600
CAM = Camera.speed().scaled(W, H)


def _layers(sky=None, level=0.0, scale=1, window=None, seed=0) -> RenderLayers:
    """Layers with a random spacecraft in ``window``: partly covered edge pixels,
    highlights above the bloom threshold."""
    rad = cov = zsum = np.zeros((0, 0), np.float32)
    if window is not None:
        x0, y0, x1, y1 = window
        rng = np.random.default_rng(seed)
        cov = np.zeros((y1 - y0, x1 - x0), np.float32)
        cov[:, :] = 1.0  # up to the window's edge, so that its light spreads out of it
        cov[0] = cov[-1] = 0.5
        rad = (cov * rng.uniform(0.0, 1.6, cov.shape)).astype(np.float32)
        zsum = np.zeros_like(cov)
    earth = None if sky is None else np.ones_like(sky)
    return RenderLayers((W, H), sky, level, scale, earth, window, rad, cov, zsum, 5.0)


def _reference(lay: RenderLayers, scene: SceneParams) -> np.ndarray:
    """The effects the plain way: every step over the full frame, no noise."""
    look = scene.look
    scale = W / FULL_WIDTH
    img = lay.radiance * np.float32(scene.exposure)
    if look.bloom > 0:
        high = np.maximum(img - 0.75, 0.0)
        img += look.bloom * cv2.GaussianBlur(high, (0, 0), max(6.0 * scale, 1.0)) * 4.0
    if scene.glare > 0:
        img += veiling_glare(img.shape, np.asarray(scene.sun), scene.glare)
    img = np.maximum(img, 0.0)
    if look.gamma != 1.0:
        img = np.power(img, look.gamma, dtype=np.float32)
    img = cv2.GaussianBlur(img, (0, 0), look.blur_sigma * scale)
    return np.clip(np.rint(img * 255.0), 0, 255)


@pytest.mark.parametrize(
    "look, glare, window",
    [
        (SYNTHETIC, 0.0, (200, 160, 360, 300)),
        (SYNTHETIC, 0.2, (0, 400, 120, 600)),  # touching two image borders
        (LIGHTBOX, 0.3, (600, 80, 840, 340)),  # bloom, gamma, a lit room
        (LIGHTBOX, 0.0, None),  # nothing in view
    ],
)
def test_windowed_effects_equal_the_full_frame_ones(look, glare, window):
    look = replace(look, noise_var=0.0, stars=False)
    lay = _layers(level=look.background_level, window=window)
    scene = SceneParams(look=look, glare=glare, exposure=1.2, sun=(0.6, -0.5, -0.6), seed=3)
    got = apply_camera_effects(lay, scene, CAM).astype(np.int64)
    diff = np.abs(got - _reference(lay, scene))
    assert diff.max() <= 1  # float rounding at most
    assert (diff > 0).mean() < 0.01
    # the check can fail: blur and bloom carry the spacecraft's light out of its window
    if window is not None:
        x0, y0, x1, y1 = window
        sky = apply_camera_effects(replace(lay, window=None), scene, CAM).astype(np.int64)
        ring = np.zeros((H, W), bool)
        ring[max(y0 - 2, 0) : y1 + 2, max(x0 - 2, 0) : x1 + 2] = True
        ring[y0:y1, x0:x1] = False
        assert np.abs(got - sky)[ring].max() >= 3


def test_half_resolution_sky_is_close_to_the_full_frame_effects():
    """The Earth's sky is toned and blurred at its own (half) resolution, then
    enlarged: a small, smooth difference from blurring the enlarged sky."""
    rng = np.random.default_rng(1)
    low = cv2.GaussianBlur(rng.random((H // 2, W // 2), dtype=np.float32), (0, 0), 2.0)
    low[:, : W // 5] = 0.02  # a sharp limb
    look = replace(SYNTHETIC, noise_var=0.0)
    lay = _layers(sky=0.3 + low, scale=2, window=(400, 200, 520, 320))
    scene = SceneParams(look=look, earth=None, glare=0.1, sun=(0.2, 0.7, -0.6), seed=0)
    scene = replace(scene, look=replace(look, stars=False))
    diff = np.abs(apply_camera_effects(lay, scene, CAM).astype(np.int64) - _reference(lay, scene))
    assert diff.mean() < 0.1 and diff.max() <= 6  # the largest at the sharp limb


def test_noise_and_blur_follow_the_paper():
    look = replace(SYNTHETIC, stars=False)
    lay = _layers(level=0.5)
    img = apply_camera_effects(lay, SceneParams(look=look, seed=1), CAM).astype(np.float64) / 255
    assert img.var() == pytest.approx(0.0022, rel=0.1)
    assert img.mean() == pytest.approx(0.5, abs=0.01)
    z = (img - img.mean()) / img.std()
    assert np.mean(z**4) == pytest.approx(3.0, abs=0.15)  # Gaussian kurtosis
    assert abs(np.mean(z[:, 1:] * z[:, :-1])) < 0.02  # white: neighbours uncorrelated
    assert abs(np.mean(z[1:] * z[:-1])) < 0.02
    other = apply_camera_effects(lay, SceneParams(look=look, seed=2), CAM)
    assert np.mean(np.abs(other.astype(np.float64) / 255 - img)) > 0.02


def test_noise_table_is_zero_mean_with_the_asked_variance():
    t = noise_table(0.0022).astype(np.float64) / 255
    pairs = t[:, None] + t[None, :]  # every pair of bytes equally likely
    assert pairs.mean() == pytest.approx(0.0, abs=1e-7)
    assert pairs.var() == pytest.approx(0.0022, rel=1e-4)
    assert np.abs(pairs).max() / np.sqrt(0.0022) > 3.5  # real tails


def test_stars_are_blurred_splats_the_spacecraft_hides():
    img = np.zeros((H, W), np.float32)
    add_stars(img, np.random.default_rng(4), sigma=1.0, gain=2.0)
    n = np.random.default_rng(4).poisson(45.0 * W * H / (1920 * 1200))
    assert n > 0
    rng = np.random.default_rng(4)
    rng.poisson(45.0 * W * H / (1920 * 1200))
    x, y = rng.uniform(0, W - 1, n), rng.uniform(0, H - 1, n)
    b = (0.08 + 0.9 * rng.random(n) ** 4) * 2.0
    inner = (x > 6) & (x < W - 7) & (y > 6) & (y < H - 7)
    for xi, yi, bi in zip(x[inner], y[inner], b[inner], strict=True):
        u, v = int(xi), int(yi)
        patch = img[v - 5 : v + 7, u - 5 : u + 7]
        assert patch.sum() >= bi * 0.99  # all the star's light, blurred
        assert patch.max() < bi * 0.5  # spread over several pixels
    # a spacecraft covering the whole frame hides every star
    full = _layers(window=(0, 0, W, H))
    full.sc_coverage[:] = 1.0
    hidden = np.zeros((H, W), np.float32)
    add_stars(hidden, np.random.default_rng(4), sigma=1.0, gain=2.0, layers=full)
    assert not hidden.any()


def test_full_frame_layers_match_the_window():
    lay = _layers(level=0.1, window=(10, 20, 60, 50))
    assert lay.mask.shape == (H, W) and lay.mask.dtype == np.uint8
    assert set(np.unique(lay.mask)) == {0, 255}
    assert lay.mask[20:50, 10:60].sum() == lay.window_mask.sum() == lay.mask.sum()
    np.testing.assert_array_equal(lay.coverage[20:50, 10:60], lay.sc_coverage)
    rad = lay.radiance
    assert rad[0, 0] == pytest.approx(0.1)
    inside = lay.sc_coverage == 1.0
    np.testing.assert_allclose(rad[20:50, 10:60][inside], lay.sc_radiance[inside])
    assert np.all(lay.depth[lay.mask == 0] == 1.0e4)
    assert np.all(lay.depth[20:50, 10:60][inside] == 5.0)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_box_and_png_from_the_window_equal_the_full_masks(seed):
    from satpose.data.boxes import mask_bbox
    from satpose.render.generate import _mask_box
    from satpose.render.layers import mask_png

    rng = np.random.default_rng(seed)
    w, h = int(rng.integers(1, 40)), int(rng.integers(1, 30))
    x0, y0 = int(rng.integers(0, W - w)), int(rng.integers(0, H - h))
    lay = _layers(window=(x0, y0, x0 + w, y0 + h))
    lay.sc_coverage[:] = rng.choice([0.0, 0.25, 1.0], (h, w), p=[0.7, 0.1, 0.2])
    assert _mask_box(lay) == mask_bbox(lay.mask > 0)
    decoded = cv2.imdecode(np.frombuffer(mask_png(lay), np.uint8), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_array_equal(decoded, lay.mask)


# -- textures, the Earth's chart, the mesh ---------------------------------------------
def test_noise_textures_are_periodic_standardised_and_fixed():
    from satpose.render.textures import EARTH_BANK, crinkle_map, earth_bank, value_noise

    v = value_noise(np.random.default_rng(0), 64, 8)
    wrap = np.abs(v[:, 0] - v[:, -1]).mean()  # across the seam
    step = np.abs(np.diff(v, axis=1)).mean()  # between neighbours anywhere
    assert wrap < 2 * step
    bank = earth_bank()
    for tex, layers in zip(bank, EARTH_BANK, strict=True):
        for k, (_, _, mean, std) in enumerate(layers):
            assert tex[..., k].mean() == pytest.approx(mean, abs=1e-4)
            assert tex[..., k].std() == pytest.approx(std, rel=1e-3)
    assert np.corrcoef(bank[0][..., 0].ravel(), bank[0][..., 1].ravel())[0, 1] < 0.1
    np.testing.assert_array_equal(earth_bank()[1], bank[1])
    c = crinkle_map()
    assert np.abs(c[..., :3].mean(axis=(0, 1))).max() < 1e-4


def test_earth_chart_is_about_the_point_below_the_camera():
    from satpose.geometry import matrix_from_quat, random_quaternions
    from satpose.render.textures import earth_chart

    rot = matrix_from_quat(random_quaternions(1, np.random.default_rng(2))[0])
    d = np.array([0.3, -0.2, 0.93])
    ch = earth_chart(d / np.linalg.norm(d), rot)
    axes = np.stack([ch["chart_a"], ch["chart_b"], ch["chart_c"]])
    np.testing.assert_allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(ch["chart_c"], -d / np.linalg.norm(d))
    # north: the tangent axis leans towards the Earth's rotation axis
    assert np.dot(ch["chart_a"], ch["earth_axis"]) > 0
    assert ch["layer_m"].shape == (2, 4) and ch["layer_o"].shape == (2, 2)


def test_oriented_mesh_winds_every_triangle_about_its_normal():
    from satpose.render.mesh import tango_mesh

    m = tango_mesh()
    o = m.oriented()
    for mesh, ok in ((m, False), (o, True)):
        v = mesh.vertices.reshape(-1, 3, 3)
        n = mesh.normals.reshape(-1, 3, 3)[:, 0]
        agree = np.einsum("ij,ij->i", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), n) > 0
        assert agree.all() == ok  # the built mesh has some triangles wound the other way
    same = np.sort(m.vertices.reshape(-1, 3, 3), axis=1)
    np.testing.assert_array_equal(same, np.sort(o.vertices.reshape(-1, 3, 3), axis=1))
