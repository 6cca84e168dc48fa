"""The decoded-window cache: crops from cached levels equal crops from the image (to
resampling error), rotations and their boxes and labels agree with the full-image
rotation, the cache is built once, reused, and refused when stale or incomplete, and
a tiny run trains from it."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from satpose.data.augment import in_plane_rotation_matrix, roll_pose, rotate_in_plane  # noqa: E402
from satpose.data.boxes import label_box, mask_bbox  # noqa: E402
from satpose.data.example import write_example_dataset  # noqa: E402
from satpose.data.images import read_gray  # noqa: E402
from satpose.data.layout import Dataset  # noqa: E402
from satpose.errors import SatposeError  # noqa: E402
from satpose.geometry import (  # noqa: E402
    Camera,
    CropTransform,
    apply_crop,
    crop_window,
    project_points,  # noqa: E402
)
from satpose.tango import KEYPOINTS  # noqa: E402
from satpose.training import window_cache as wc  # noqa: E402
from satpose.training.cached_data import CachedPoseTrainDataset, cached_dataset  # noqa: E402
from satpose.training.splits import select_splits  # noqa: E402
from satpose.training.torch_data import PoseTrainDataset  # noqa: E402
from satpose.training.windows import (  # noqa: E402  # noqa: E402
    cache_params,
    cut,
    in_window,
    mask_runs,
    rotated_box,
    whole_image,
)

SIZE = (320, 200)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("wc") / "ds"
    return write_example_dataset(root, layout="speed", n_train=10, n_test=1, size=SIZE, seed=5)


def _textured(rng: np.random.Generator, w: int = 320, h: int = 200) -> np.ndarray:
    """A smooth random gray image with some sharp squares (edges to resample)."""
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 3.0)
    img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    for _ in range(6):
        x, y = rng.integers(0, w - 30), rng.integers(0, h - 30)
        img[y : y + 20, x : x + 20] = rng.uniform(0, 255)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _levels(img: np.ndarray, box: np.ndarray, params) -> list:
    win = params.box_window(box)
    mid = params.mid_window()
    return [(apply_crop(img, mid), mid), (apply_crop(img, win), win)]


# --------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("side", [20.0, 90.0])  # a full-resolution window, a shrunk one
def test_crop_from_window_equals_crop_from_image(tiny_config, side):
    rng = np.random.default_rng(1)
    img = _textured(rng)
    params = cache_params(tiny_config(), SIZE)
    box = np.array([140.0, 80.0, 140.0 + side, 80.0 + 0.7 * side])
    win = params.box_window(box)
    cached = apply_crop(img, win)
    diffs = []
    for _ in range(10):
        c = crop_window(box, (48, 48), scale=1.25, jitter=(0.1, 0.2), rng=rng)
        direct = apply_crop(img, c).astype(float)
        via = apply_crop(cached, in_window(c, win)).astype(float)
        diffs.append(np.abs(direct - via).mean())
        # the identity maps the window's own pixels: it is no shifted copy
        shifted = CropTransform(c.x0 + 2, c.y0, c.width, c.height, c.out_w, c.out_h)
        assert np.abs(direct - apply_crop(img, shifted)).mean() > 2 * max(diffs[-1], 0.5)
    limit = 0.5 if win.scale == 1.0 else 2.5  # a plain copy at full resolution
    assert max(diffs) < limit, diffs


def test_rotated_cut_equals_crop_of_rotated_image(tiny_config):
    rng = np.random.default_rng(2)
    img = _textured(rng)
    cam = Camera.speed().scaled(*SIZE)
    params = cache_params(tiny_config(), SIZE)
    box = np.array([120.0, 70.0, 190.0, 130.0])
    levels = _levels(img, box, params)
    for theta in (0.4, -2.0, 3.0):
        rot = in_plane_rotation_matrix(cam, theta)
        full = cv2.warpAffine(img, rot, SIZE, flags=cv2.INTER_LINEAR, borderValue=0)
        centre = rot @ np.array([155.0, 100.0, 1.0])
        rbox = np.concatenate([centre - 40, centre + 40])
        for c in (crop_window(rbox, (48, 48), scale=1.25), crop_window(rbox, (80, 48), 2.5)):
            direct = apply_crop(full, c).astype(float)
            via = cut(levels, c, rot, SIZE).astype(float)
            assert np.abs(direct - via).mean() < 4.0, theta  # of 0-255, sharp texture
            # the other sense of rotation gives another picture
            other = cut(levels, c, in_plane_rotation_matrix(cam, -theta), SIZE).astype(float)
            assert np.abs(direct - other).mean() > 4 * np.abs(direct - via).mean()


def test_whole_image_rotation_matches_rotated_image():
    rng = np.random.default_rng(3)
    img = _textured(rng)
    cam = Camera.speed().scaled(*SIZE)
    rot = in_plane_rotation_matrix(cam, 0.7)
    det = cv2.resize(img, (80, 50), interpolation=cv2.INTER_AREA)
    want = cv2.resize(cv2.warpAffine(img, rot, SIZE), (80, 50), interpolation=cv2.INTER_AREA)
    got = whole_image(det, rot, SIZE)
    assert np.abs(got.astype(float) - want).mean() < 3.0
    assert np.abs(det.astype(float) - want).mean() > 10.0


def test_rotated_box_from_runs_matches_rotated_mask():
    cam = Camera.speed().scaled(*SIZE)
    mask = np.zeros((SIZE[1], SIZE[0]), bool)
    mask[40:120, 230:300] = True  # a body, and a panel beside it on the same rows
    mask[60:90, 170:210] = True
    mask[100:110, 240:260] = False  # a hole
    runs = mask_runs(mask, SIZE[1])
    assert runs.shape == (SIZE[1], 4, 2) and (runs[60, :2] == [[170, 209], [230, 299]]).all()
    for theta in (0.3, 1.2, -2.5, 3.1):  # several leave the frame in part
        rot = in_plane_rotation_matrix(cam, theta)
        warped = cv2.warpAffine(mask.astype(np.uint8), rot, SIZE, flags=cv2.INTER_NEAREST) > 0
        want = mask_bbox(warped)
        got = rotated_box(runs, rot, SIZE)
        assert want is not None and got is not None
        assert np.abs(got - want).max() <= 1.5, (theta, got, want)
    assert rotated_box(mask_runs(None, SIZE[1]), rot, SIZE) is None


def test_rotation_labels_follow_the_pixels(tiny_config):
    """The rolled pose projects where the rotation's pixel map takes the keypoints,
    and a dot drawn at each keypoint lands on its rotated keypoint target."""
    cam = Camera.speed().scaled(*SIZE)
    q = np.array([0.3, -0.5, 0.6, 0.2]) / np.linalg.norm([0.3, -0.5, 0.6, 0.2])
    r = np.array([0.8, -0.4, 12.0])
    uv = project_points(KEYPOINTS, q, r, cam)
    img = np.zeros((SIZE[1], SIZE[0]), np.uint8)
    k = 0  # one bright dot, so there is no mistaking which keypoint it is
    cv2.circle(img, tuple(int(round(v)) for v in uv[k]), 2, 255, -1)
    params = cache_params(tiny_config(), SIZE)
    box = np.concatenate([uv.min(0) - 5, uv.max(0) + 5])
    levels = _levels(img, box, params)
    for theta in (0.5, -1.9):
        rot = in_plane_rotation_matrix(cam, theta)
        q2, r2 = roll_pose(q, r, theta)
        uv2 = project_points(KEYPOINTS, q2, r2, cam)
        mapped = uv @ rot[:, :2].T + rot[:, 2]
        assert np.abs(uv2 - mapped).max() < 1e-6
        ref = rotate_in_plane(img, q, r, cam, theta)
        assert np.allclose(ref.q, q2) and np.allclose(ref.r, r2)
        c = crop_window(np.concatenate([uv2.min(0), uv2.max(0)]), (64, 64), scale=1.25)
        patch = cut(levels, c, rot, SIZE)
        peak = np.unravel_index(np.argmax(patch), patch.shape)[::-1]
        assert np.abs(np.array(peak) - c.to_crop(uv2[k])).max() <= 1.5


# --------------------------------------------------------------------------- the cache


def _ensure(data: Path, cfg, run: Path, **kw) -> wc.WindowCache:
    ds = Dataset.open(data)
    sp = ds.split("train")
    return wc.ensure_window_cache(sp, sp.labels, ds.camera, cfg, run, progress=False, **kw)


def test_build_reuse_and_pickling(data, tiny_config, tmp_path, monkeypatch):
    cfg = tiny_config()
    cache = _ensure(data, cfg, tmp_path)
    assert cache.folder.parent == data / wc.CACHE_DIR
    assert (cache.folder / wc.COMPLETE_FILE).is_file() and len(cache) == 10
    ds = Dataset.open(data)
    sp = ds.split("train")
    lb = sp.labels[3]
    row = cache.row(3)
    img = read_gray(sp.image_path(lb))
    assert np.allclose(row.box, label_box(lb, ds.camera))
    assert np.array_equal(row.win, apply_crop(img, cache.params.box_window(row.box)))
    # reused: a second call builds nothing
    monkeypatch.setattr(wc, "build_window_cache", lambda *a, **k: pytest.fail("rebuilt"))
    again = _ensure(data, cfg, tmp_path)
    assert again.folder == cache.folder
    # a data-loader worker gets the folder, not the arrays
    blob = pickle.dumps(again)
    assert len(blob) < 10_000
    assert np.array_equal(pickle.loads(blob).row(3).win, row.win)
    # other parameters: another cache
    other = cfg.model_copy(deep=True)
    other.data.crop_scale = 1.5
    assert cache_params(other, SIZE) != cache.params


def test_stale_cache_is_refused_and_rebuilt(data, tiny_config, tmp_path):
    cfg = tiny_config(**{"data.crop_jitter": 0.05})
    cache = _ensure(data, cfg, tmp_path)
    key = cache.folder.name
    ds = Dataset.open(data)
    sp = ds.split("train")
    paths = [p for lb in sp.labels for p in (sp.image_path(lb), sp.mask_path(lb))]
    fp = wc.fingerprint(paths)
    wc.WindowCache.open(cache.folder, key, 10, fp)
    img = sp.image_path(sp.labels[0])
    st = img.stat()
    os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))
    with pytest.raises(wc.CacheRefused, match="stale"):
        wc.WindowCache.open(cache.folder, key, 10, wc.fingerprint(paths))
    rebuilt = _ensure(data, cfg, tmp_path)
    assert rebuilt.folder == cache.folder
    rec = json.loads((cache.folder / wc.COMPLETE_FILE).read_text())
    assert rec["fingerprint"] == wc.fingerprint(paths) != fp


class Killed(Exception):
    pass


def test_killed_build_is_incomplete_then_resumes(data, tiny_config, tmp_path, monkeypatch):
    cfg = tiny_config(**{"data.crop_scale": 1.4})
    real = wc.cache_entry
    calls = []

    def dying(src, params, matcher=None):
        calls.append(src.image.name)
        if len(calls) == 9:
            raise Killed  # in the third chunk of four rows
        return real(src, params, matcher)

    monkeypatch.setattr(wc, "CHUNK", 4)
    monkeypatch.setattr(wc, "cache_entry", dying)
    with pytest.raises(Killed):
        _ensure(data, cfg, tmp_path)
    started = [f for f in (data / wc.CACHE_DIR).iterdir() if (f / wc.PARAMS_FILE).is_file()]
    folder = next(f for f in started if not (f / wc.COMPLETE_FILE).is_file())
    with pytest.raises(wc.CacheRefused, match="incomplete"):
        wc.WindowCache.open(folder, folder.name, 10, "any")
    assert int(np.load(folder / f"{wc.FILLED}.npy").sum()) == 8
    calls.clear()
    monkeypatch.setattr(wc, "cache_entry", lambda s, p, m=None: calls.append(1) or real(s, p, m))
    cache = _ensure(data, cfg, tmp_path)
    assert cache.folder == folder and len(calls) == 2  # only the missing rows
    # the same arrays as a build from nothing
    ds = Dataset.open(data)
    sp = ds.split("train")
    sources = [
        wc.CacheSource(sp.image_path(lb), sp.mask_path(lb), label_box(lb, ds.camera))
        for lb in sp.labels
    ]
    wc.build_window_cache(tmp_path / "fresh", "k", sources, cache.params, "fp", progress=False)
    for name in ("det", "mid", "win", "runs", "window", "box"):
        assert np.array_equal(np.load(tmp_path / "fresh" / f"{name}.npy"), cache.arrays()[name])


def test_unwritable_dataset_falls_back_to_run_folder(tmp_path, tiny_config):
    data = write_example_dataset(tmp_path / "ds", layout="speed", n_train=3, n_test=1, size=SIZE)
    (data / wc.CACHE_DIR).write_text("not a folder")  # nothing can be made under it
    cache = _ensure(data, tiny_config(), tmp_path / "run")
    assert cache.folder.parent == tmp_path / "run" / wc.CACHE_DIR


# --------------------------------------------------------------------------- items


EDGE_MASKS = {
    "model.detector.name": "edge_detector",
    "model.detector.backbone": "mobilenetv3_small_050",
    "model.detector.levels": [1, 2, 3, 4],
    "model.detector.mask_head": True,
}


@pytest.mark.parametrize("rotate_p", [0.0, 1.0])
@pytest.mark.parametrize("masks", [False, True])
def test_cached_items_match_image_items(data, tiny_config, tmp_path, rotate_p, masks):
    over = {"data.augment.rotate_p": rotate_p, "model.detector.refine_train_fraction": 0.5}
    cfg = tiny_config(**over, **(EDGE_MASKS if masks else {"model.detector.mask_head": False}))
    ds = Dataset.open(data)
    splits = select_splits(ds, cfg)
    cls, extra = cached_dataset(ds, splits, cfg, None, tmp_path)
    cache = extra["cache"]
    assert cls is CachedPoseTrainDataset and cache.params.masks == masks
    sp = splits.train_split
    with pytest.raises(SatposeError, match="other images"):  # rows of other labels
        CachedPoseTrainDataset(sp.labels, sp.image_path, ds.camera, cfg, cache=cache, seed=0)
    args = (splits.train, sp.image_path, ds.camera, cfg)
    kw = {"seed": 4, "mask_path": sp.mask_path}
    a = PoseTrainDataset(*args, **kw)
    b = CachedPoseTrainDataset(*args, cache=cache, **kw)
    for epoch in (0, 1):
        a.set_epoch(epoch)
        b.set_epoch(epoch)
        for i in range(len(a)):
            x, y = a[i], b[i]
            assert x.keys() == y.keys()
            # the same draws and labels; the same windows, but for a rotated box's
            # pixel (of tiny objects too: a relative tolerance)
            assert torch.allclose(x["q"], y["q"], atol=1e-6)
            tol = 0.1 if rotate_p else 1e-6
            ca, cb = x["crop"], y["crop"]
            assert abs(float(torch.log(ca[2] / cb[2]))) < tol
            assert (ca[:2] - cb[:2]).abs().max() < tol * ca[2]
            assert (x["t"] - y["t"]).abs().max() < tol
            assert (x["det_box"] - y["det_box"]).abs().max() < tol
            if not rotate_p:
                assert torch.equal(x["kp_valid"], y["kp_valid"])
                assert (x["kp"] - y["kp"]).abs().max() < 1e-4
            for k in ("crop_image", "det_image", "det_mask")[: 3 if masks else 2]:
                assert (x[k] - y[k]).float().abs().mean() < (12 if rotate_p else 4) / 255, (i, k)
            if masks:
                assert bool(x["det_mask_valid"]) == bool(y["det_mask_valid"]) is True
                assert float(y["det_mask"].max()) > 0.5
    assert len({b[i]["crop_image"].sum().item() for i in range(3)}) == 3


def test_tiny_run_trains_from_the_cache_and_resumes_exactly(data, tiny_config, tmp_path):
    from satpose.config import apply_overrides
    from satpose.training.trainer import train_run

    cfg = tiny_config(**{"data.cache": True, "data.augment.rotate_p": 0.5})
    straight = train_run(data, tmp_path / "a", cfg, progress=False)
    assert straight.finished and straight.steps > 2
    built = [f for f in (data / wc.CACHE_DIR).iterdir() if (f / wc.COMPLETE_FILE).is_file()]
    assert built and straight.models
    stamps = {f: (f / wc.COMPLETE_FILE).stat().st_mtime_ns for f in built}
    part = train_run(
        data, tmp_path / "b", apply_overrides(cfg, {"runtime.max_steps": 1}), progress=False
    )
    assert part.stopped_by == "max_steps"
    rest = train_run(data, tmp_path / "b", cfg, progress=False)
    assert rest.finished and rest.steps == straight.steps
    for name, net in straight.models.items():
        a, b = net.state_dict(), rest.models[name].state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a), f"resumed {name} differs"
    # the later runs found the cache built
    assert {f: (f / wc.COMPLETE_FILE).stat().st_mtime_ns for f in built} == stamps
    hist = (tmp_path / "b" / "history.csv").read_text().splitlines()
    assert len(hist) == 3 and "nan" not in hist[-1]
