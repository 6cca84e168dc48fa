"""The synthetic generator: mesh, exact projection (with and without distortion),
masks and boxes agreeing with labels, determinism, shards, resume, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from satpose.data.labels import read_labels, write_labels
from satpose.data.layout import Dataset
from satpose.errors import SatposeError
from satpose.geometry import Camera, project_points, quat_from_axis_angle
from satpose.locks import LOCK_DIR
from satpose.tango import KEYPOINTS

SMALL = (160, 100)


@pytest.fixture(scope="module")
def pinhole_renderer():
    from satpose.render import Renderer

    r = Renderer(Camera.speed(), (320, 200))
    assert r.camera == Camera.speed().scaled(320, 200)
    yield r
    r.release()


@pytest.fixture(scope="module")
def distorted_renderer():
    from satpose.render import Renderer

    r = Renderer(Camera.speedplus().scaled(320, 200))
    yield r
    r.release()


def _all_files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset, less the (empty) lock files of the renders that wrote it."""
    files = (p for p in root.rglob("*") if p.is_file() and LOCK_DIR not in p.parts)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in files}


# -- the model --------------------------------------------------------------------------
def test_mesh_holds_the_eleven_keypoints():
    from satpose.render.mesh import MLI, ROD, tango_mesh

    m = tango_mesh()
    for k, kp in enumerate(KEYPOINTS):
        d = np.linalg.norm(m.vertices - kp, axis=1).min()
        assert d < 1e-9, f"keypoint {k} is not a mesh vertex (nearest {d:.2e} m)"
    # body corners belong to foil faces, antenna tips to rods
    for k in range(8):
        near = np.linalg.norm(m.vertices - KEYPOINTS[k], axis=1) < 1e-9
        assert MLI in set(m.materials[near])
    for k in range(8, 11):
        near = np.linalg.norm(m.vertices - KEYPOINTS[k], axis=1) < 1e-9
        assert set(m.materials[near]) == {ROD}
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0)
    # nothing sticks out beyond the published envelope (1.09 x 1.07 x 0.33 m)
    ext = m.vertices.max(axis=0) - m.vertices.min(axis=0)
    assert np.all(ext < [1.11, 1.09, 0.34])


# -- exact projection -------------------------------------------------------------------
def _body_only_renderer(camera: Camera):
    from satpose.render import Renderer
    from satpose.render.mesh import MLI, Mesh, tango_mesh

    m = tango_mesh()
    keep = np.repeat(m.materials.reshape(-1, 3)[:, 0] == MLI, 3)
    return Renderer(camera, mesh=Mesh(m.vertices[keep], m.normals[keep], m.materials[keep]))


def _silhouette_polygon(q, r, camera: Camera) -> np.ndarray:
    """The exact image outline of the (convex) body: the hull of the pinhole
    projection of its corners, with each hull edge sampled densely in 3-D and
    projected through ``camera`` (so distortion bends it as it should)."""
    pin = Camera(camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height)
    uv = project_points(KEYPOINTS[:8], q, r, pin).astype(np.float32)
    hull = cv2.convexHull(uv, returnPoints=False).ravel()
    pts = []
    for a, b in zip(hull, np.roll(hull, -1), strict=True):
        t = np.linspace(0, 1, 200, endpoint=False)[:, None]
        pts.append(KEYPOINTS[a] * (1 - t) + KEYPOINTS[b] * t)
    return project_points(np.concatenate(pts), q, r, camera)


def _area_centroid(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    return np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)


@pytest.mark.parametrize("distorted", [False, True], ids=["pinhole", "speedplus_distortion"])
def test_rendered_silhouette_lands_where_project_points_puts_it(distorted):
    from satpose.render.scene import SceneParams

    camera = (Camera.speedplus() if distorted else Camera.speed()).scaled(320, 200)
    renderer = _body_only_renderer(camera)
    try:
        # off-centre and close, so that a missing distortion or a half-pixel shift shows
        q = quat_from_axis_angle(np.array([0.3, -0.5, 0.8]), 0.9)
        for r in (np.array([0.75, 0.3, 5.0]), np.array([-0.8, -0.3, 5.0])):
            lay = renderer.layers(q, r, SceneParams())
            edges = np.concatenate([lay.mask[0], lay.mask[-1], lay.mask[:, 0], lay.mask[:, -1]])
            assert not edges.any()  # wholly in frame, so the polygon is all visible
            ys, xs = np.mgrid[0 : camera.height, 0 : camera.width]
            cov = lay.coverage.astype(np.float64)
            centroid = np.array([(cov * xs).sum(), (cov * ys).sum()]) / cov.sum()
            poly = _silhouette_polygon(q, r, camera)
            expected = _area_centroid(poly)
            assert np.abs(centroid - expected).max() < 0.15, (centroid, expected)
            # the MSAA coverage integrates to the polygon's area
            x, y = poly[:, 0], poly[:, 1]
            area = 0.5 * abs((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())
            assert cov.sum() == pytest.approx(area, rel=0.02)
    finally:
        renderer.release()


def test_distortion_matters_for_the_check():
    """The centroid check above can fail: rendering a distorted camera's pose as a
    plain pinhole puts the silhouette more than 0.15 px off."""
    from satpose.render.scene import SceneParams

    camera = Camera.speedplus().scaled(320, 200)
    pin = Camera(camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height)
    renderer = _body_only_renderer(pin)
    try:
        q = quat_from_axis_angle(np.array([0.3, -0.5, 0.8]), 0.9)
        r = np.array([0.75, 0.3, 5.0])
        cov = renderer.layers(q, r, SceneParams()).coverage.astype(np.float64)
        ys, xs = np.mgrid[0 : camera.height, 0 : camera.width]
        centroid = np.array([(cov * xs).sum(), (cov * ys).sum()]) / cov.sum()
        expected = _area_centroid(_silhouette_polygon(q, r, camera))
        assert np.abs(centroid - expected).max() > 0.3
    finally:
        renderer.release()


@pytest.mark.parametrize("which", ["pinhole_renderer", "distorted_renderer"])
def test_visible_keypoints_fall_on_the_mask(which, request):
    from satpose.render import keypoint_visibility
    from satpose.render.scene import image_rng, sample_pose, sample_scene

    renderer = request.getfixturevalue(which)
    cam = renderer.camera
    n_visible = 0
    for i in range(6):
        rng = image_rng(3, "check", i)
        q, r = sample_pose(rng, cam)
        r = r * (6.0 / np.linalg.norm(r))  # close enough that the rods are pixels wide
        img, mask = renderer.render(q, r, sample_scene(rng, cam))
        assert img.dtype == np.uint8 and img.shape == (cam.height, cam.width)
        lay = renderer.layers(q, r, sample_scene(image_rng(3, "check", i), cam))
        vis = keypoint_visibility(lay, q, r, cam)
        uv = project_points(KEYPOINTS, q, r, cam)
        dist = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5)
        for (u, v), ok in zip(uv, vis, strict=True):
            if ok:
                n_visible += 1
                assert dist[int(round(v)), int(round(u))] <= 1.5
    assert n_visible >= 30


def test_occluded_keypoints_are_flagged(pinhole_renderer):
    """Seen from body +x, the four corners of the x = -0.37 face hide behind the body."""
    from satpose.geometry import quat_from_matrix
    from satpose.render import keypoint_visibility
    from satpose.render.scene import SceneParams

    cam = pinhole_renderer.camera
    # camera axes in body coordinates: x = body y, y = body -z, z (forward) = body -x
    q = quat_from_matrix(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]]))
    r = np.array([0.0, 0.16, 5.0])
    lay = pinhole_renderer.layers(q, r, SceneParams())
    vis = keypoint_visibility(lay, q, r, cam)
    assert vis[[2, 3, 6, 7]].all()  # the face towards the camera
    assert not vis[[0, 1, 4, 5]].any()  # the face behind it
    assert vis[[8, 9]].all()  # rod tips stick out sideways


# -- Earth, stars, camera effects ---------------------------------------------------------
def test_earth_has_the_apparent_size_of_a_low_orbit(pinhole_renderer):
    from satpose.render.scene import Earth, SceneParams

    cam = pinhole_renderer.camera
    alt = 500.0
    rho = np.arcsin(6371.0 / (6371.0 + alt))
    theta = rho + 0.1  # Earth centre off to +x, limb crossing the image
    d = (float(np.sin(theta)), 0.0, float(np.cos(theta)))
    earth = Earth(d, alt, tuple(np.eye(3).ravel()))
    far = (0.0, 0.0, 1000.0)  # spacecraft out of the way
    lay = pinhole_renderer.layers(
        np.array([1.0, 0, 0, 0]), np.array(far), SceneParams(earth=earth, sun=(-d[0], 0.0, -d[2]))
    )
    row = lay.earth[int(cam.cy)]
    u_limb = cam.cx + cam.fx * np.tan(theta - rho)
    edge = np.flatnonzero(row > 0.5)
    assert edge.size and abs(edge[0] - u_limb) <= 2.0
    # terminator: the same Earth lit from behind the camera is bright, lit from behind it dark
    night = pinhole_renderer.layers(
        np.array([1.0, 0, 0, 0]), np.array(far), SceneParams(earth=earth, sun=d)
    )
    assert lay.radiance[:, -40:].mean() > 0.05 > night.radiance[:, -40:].mean()


def test_lightbox_is_a_different_domain(speedplus_dataset):
    ds = Dataset.open(speedplus_dataset)

    def stats(split):
        s = ds.split(split)
        bg = []
        for lb in s.labels:
            img = cv2.imread(str(s.image_path(lb)), cv2.IMREAD_GRAYSCALE).astype(np.float64)
            mask = cv2.imread(str(s.mask_path(lb)), cv2.IMREAD_GRAYSCALE) > 0
            bg.append(np.median(img[~mask]))
        return np.array(bg), [lb.extra["background"] for lb in s.labels]

    box_bg, box_kinds = stats("lightbox/test")
    syn_bg, syn_kinds = stats("synthetic/train")
    assert set(box_kinds) == {"black"}  # no Earth behind the lightbox
    assert "earth" in syn_kinds
    black = np.array([k == "black" for k in syn_kinds])
    # the faintly lit room vs black space (sensor noise clipped at 0 has median 0)
    assert np.median(box_bg) > 10 > 5 > np.median(syn_bg[black])


# -- datasets -----------------------------------------------------------------------------
def test_labels_agree_with_masks_and_boxes(speed_dataset):
    from satpose.data.boxes import mask_bbox

    ds = Dataset.open(speed_dataset)
    assert ds.split_names() == ["train", "test"]
    assert ds.camera == Camera.speed().scaled(320, 200)
    n_vis = 0
    kinds = []
    for name in ("train", "test"):
        s = ds.split(name)
        assert len(s) == (24 if name == "train" else 8)
        for lb in s.labels:
            assert lb.has_pose
            mask = cv2.imread(str(s.mask_path(lb)), cv2.IMREAD_GRAYSCALE)
            assert mask.shape == (200, 320)
            assert set(np.unique(mask)) <= {0, 255}
            assert s.mask_path(lb).read_bytes()[24] == 1  # a 1-bit PNG
            assert lb.extra["bbox"] == mask_bbox(mask > 0)
            uv = np.asarray(lb.extra["keypoints"])
            np.testing.assert_allclose(uv, project_points(KEYPOINTS, lb.q, lb.r, ds.camera))
            dist = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5)
            for (u, v), vis in zip(uv, lb.extra["keypoints_visible"], strict=True):
                if vis:
                    n_vis += 1
                    # far targets' rods are thinner than a pixel: allow 2 px there
                    assert dist[int(round(v)), int(round(u))] <= 2.0, lb.filename
            assert lb.extra["distance"] == pytest.approx(np.linalg.norm(lb.r))
            kinds.append(lb.extra["background"])
    assert n_vis > 200
    assert {"black", "earth"} <= set(kinds)


def test_validate_passes_on_both_layouts(speed_dataset, speedplus_dataset):
    from satpose.data.validate import validate_dataset

    for root in (speed_dataset, speedplus_dataset):
        report = validate_dataset(root)
        assert report.ok, report.problems[:3]
    ds = Dataset.open(speedplus_dataset)
    assert ds.layout == "speedplus"
    assert ds.split_names() == ["synthetic/train", "synthetic/validation", "lightbox/test"]
    assert ds.camera == Camera.speedplus().scaled(320, 200)
    names = [lb.filename for n in ds.split_names()[:2] for lb in ds.split(n).labels]
    assert len(names) == len(set(names)) == 16  # train and validation share synthetic/images


def test_same_seed_same_bytes_any_workers_or_shards(tmp_path):
    from satpose.render import render_dataset

    kw = dict(n_train=4, n_test=2, size=SMALL, seed=5, progress=False)
    a = _all_files(render_dataset(tmp_path / "a", **kw))
    b = _all_files(render_dataset(tmp_path / "b", workers=2, **kw))
    for k in (1, 2, 3):
        render_dataset(tmp_path / "c", shard=(k, 3), **kw)
    c = _all_files(tmp_path / "c")
    assert a == b == c
    assert not any(name.endswith(".tmp") for name in a)
    d = _all_files(render_dataset(tmp_path / "d", **{**kw, "seed": 6}))
    assert d["train.json"] != a["train.json"]
    assert d["images/train/img000001.jpg"] != a["images/train/img000001.jpg"]


def test_shards_merge_only_when_all_are_done(tmp_path):
    from satpose.render import render_dataset

    kw = dict(n_train=3, n_test=1, size=SMALL, seed=0, progress=False)
    render_dataset(tmp_path, shard=(1, 2), **kw)
    assert not (tmp_path / "train.json").exists()
    with pytest.raises(SatposeError, match="lacks"):
        render_dataset(tmp_path, merge_only=True, **kw)
    render_dataset(tmp_path, shard=(2, 2), **kw)
    assert len(read_labels(tmp_path / "train.json")) == 3
    render_dataset(tmp_path, merge_only=True, **kw)  # idempotent
    with pytest.raises(SatposeError, match="shard"):
        render_dataset(tmp_path, shard=(3, 2), **kw)


def test_interrupted_run_resumes_without_rerendering(tmp_path, monkeypatch):
    from satpose.render import generate, render_dataset

    kw = dict(n_train=5, n_test=1, size=SMALL, seed=2, progress=False)
    full = _all_files(render_dataset(tmp_path / "full", **kw))

    real = generate._render_job
    calls = []

    def dying(renderer, plan, job):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(job.filename)
        return real(renderer, plan, job)

    monkeypatch.setattr(generate, "_render_job", dying)
    with pytest.raises(KeyboardInterrupt):
        render_dataset(tmp_path / "cut", **kw)
    assert not (tmp_path / "cut" / "train.json").exists()
    monkeypatch.setattr(generate, "_render_job", lambda *a: calls.append(a[2].filename) or real(*a))
    calls.clear()
    # a temporary file that a killed writer left behind an hour ago
    stale = tmp_path / "cut" / "images" / "train" / ".img000005.jpg.abc.tmp"
    stale.write_bytes(b"half")
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    render_dataset(tmp_path / "cut", **kw)
    assert len(calls) == 3  # only the 6 - 3 unfinished images
    assert _all_files(tmp_path / "cut") == full


def test_refuses_a_non_empty_folder(tmp_path):
    from satpose.render import render_dataset

    kw = dict(n_train=1, n_test=0, size=SMALL, progress=False)
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SatposeError, match="not empty"):
        render_dataset(tmp_path, **kw)
    render_dataset(tmp_path, overwrite=True, **kw)
    assert (tmp_path / "notes.txt").read_text() == "mine"
    with pytest.raises(SatposeError, match="other parameters"):
        render_dataset(tmp_path, **{**kw, "seed": 9})


def test_refuses_to_resume_a_render_of_an_older_format(tmp_path):
    """Other pixels for the same seed: a partial render of format 1 is not mixed with
    this renderer's images."""
    from satpose.render import generate, render_dataset

    kw = dict(n_train=2, n_test=0, size=SMALL, seed=0, progress=False)
    render_dataset(tmp_path, shard=(1, 2), **kw)
    state = tmp_path / generate.STATE_DIR / generate.MANIFEST
    manifest = json.loads(state.read_text())
    assert manifest["format"] == generate.FORMAT_VERSION >= 2
    render_dataset(tmp_path, shard=(2, 2), **kw)  # the same format resumes
    state.write_text(json.dumps({**manifest, "format": 1}))
    with pytest.raises(SatposeError, match="older renderer"):
        render_dataset(tmp_path, **kw)


def test_poses_file_is_rendered_exactly(tmp_path, speed_dataset):
    from satpose.render import render_dataset

    src = read_labels(speed_dataset / "train.json")[:3]
    for i, lb in enumerate(src):
        lb.filename = f"img{100 + i:06d}.jpg"
        lb.extra = {}
    poses = tmp_path / "poses.json"
    write_labels(poses, src, layout="speed")
    out = render_dataset(
        tmp_path / "out", n_train=0, n_test=0, size=SMALL, poses=poses, progress=False
    )
    got = read_labels(out / "train.json")
    assert [lb.filename for lb in got] == [lb.filename for lb in src]
    for a, b in zip(got, src, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.r, b.r)
    assert (out / "images" / "train" / "img000100.jpg").is_file()


def test_cli_renders_and_reports_bad_input_in_one_line(tmp_path):
    run = [sys.executable, "-m", "satpose", "render"]
    ok = subprocess.run(
        [*run, str(tmp_path / "o"), "--train", "2", "--test", "1", "--size", "160x100"],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert json.loads((tmp_path / "o" / "camera.json").read_text())["Nu"] == 160
    bad = subprocess.run(
        [*run, str(tmp_path / "p"), "--train", "2", "--size", "big"], capture_output=True, text=True
    )
    assert bad.returncode == 2
    assert bad.stderr.strip().count("\n") == 0 and "--size" in bad.stderr


# -- scene statistics -------------------------------------------------------------------
def test_pose_and_scene_distribution_is_speed_like():
    from satpose.geometry import matrix_from_quat
    from satpose.render.scene import image_rng, sample_pose, sample_scene

    cam = Camera.speed()
    qs, rs, earth = [], [], 0
    for i in range(1500):
        rng = image_rng(0, "stats", i)
        q, r = sample_pose(rng, cam)
        qs.append(q)
        rs.append(r)
        earth += sample_scene(rng, cam).earth is not None
    d = np.linalg.norm(rs, axis=1)
    assert d.min() >= 3.0 and d.max() <= 40.5
    assert 9.0 < np.median(d) < 11.0
    assert np.abs(matrix_from_quat(np.array(qs)).mean(axis=0)).max() < 0.06  # uniform SO(3)
    assert 0.44 < earth / 1500 < 0.56
    uv = project_points(KEYPOINTS, np.array(qs), np.array(rs), cam)
    outside = (uv[..., 0] < 0) | (uv[..., 0] > 1919) | (uv[..., 1] < 0) | (uv[..., 1] > 1199)
    assert 0.0 < outside.mean() < 0.01  # SPEED: 0.4 % of keypoints fall outside the image


# -- properties ---------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 12))
def test_shards_are_disjoint_and_cover_everything(n_jobs, n_shards):
    from satpose.render.generate import Job, shard_jobs

    jobs = [Job("train", i, f"img{i:06d}.jpg", "synthetic") for i in range(n_jobs)]
    parts = [shard_jobs(jobs, (k, n_shards)) for k in range(1, n_shards + 1)]
    flat = [j for p in parts for j in p]
    assert sorted(flat, key=lambda j: j.index) == jobs
    assert max(map(len, parts)) - min(map(len, parts)) <= 1  # balanced
