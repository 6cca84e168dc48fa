"""Training the pose network on a crop dataset with the one trainer: the crops agree
with full renders and with the dataset they are cut from, every stage of the shipped
recipe (keypoints, transformer on the frozen rest, hard-example mining) trains and
resumes, and the run ships with another run's detector."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("moderngl")

from satpose.data import crops as cd  # noqa: E402
from satpose.render.crops import render_shards  # noqa: E402


def _cfg(tiny_config, **extra):
    base = {"optim.steps": 4, "runtime.val_every_steps": 2, "data.batch_size": 4}
    return tiny_config(**{**base, **extra})


@pytest.fixture(scope="module")
def crop_sets(tmp_path_factory):
    """``(train crops, validation crops)``: 16 and 4 rendered 48-px crops."""
    base = tmp_path_factory.mktemp("crops")
    render_shards(base / "train", seed=1, n=16, shard=8, crop=48)
    render_shards(base / "val", seed=2, n=4, shard=4, crop=48)
    return base / "train", base / "val"


def test_rendered_crops_are_the_crops_of_full_renders(tmp_path):
    from satpose.geometry import Camera, CropTransform, apply_crop
    from satpose.render import Renderer
    from satpose.render.scene import SYNTHETIC, sample_pose, sample_scene

    size, seed = (480, 300), 5
    (shard,) = render_shards(tmp_path, seed=seed, n=3, shard=3, crop=64, size=size)
    d = np.load(shard)
    cam = Camera.speed().scaled(*size)
    ren = Renderer(cam)
    for j in range(3):
        rng = np.random.default_rng([seed, j])
        q, r = sample_pose(rng, cam)
        np.testing.assert_allclose(np.r_[q, r], np.r_[d["q"][j], d["r"][j]])
        full, mask = ren.render(q, r, sample_scene(rng, cam, SYNTHETIC))
        window = CropTransform(*d["crop"][j], 64, 64)
        cut = apply_crop(full, window)
        a, b = (
            cv2.GaussianBlur(x.astype(np.float32) / 255, (0, 0), 2.0) for x in (cut, d["images"][j])
        )
        assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.9, j
        assert np.abs(a - b).mean() < 0.03, j
        # the mask is the full render's mask in the crop's window
        m_full, m_crop = apply_crop(mask, window) > 127, d["masks"][j] > 127
        assert (m_full == m_crop).mean() > 0.97, j
        assert np.isfinite(d["kp"][j]).all()
    ren.release()
    with pytest.raises(ValueError, match="larger"):
        Renderer(cam).use_camera(Camera(cam.fx, cam.fy, 0.0, 0.0, 2000, 2000))


def test_cut_crops_are_windows_about_the_true_boxes_of_a_dataset(speed_dataset, tmp_path):
    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.geometry import CropTransform, apply_crop

    shards = cd.cut_shards(speed_dataset, tmp_path, seed=3, limit=5, shard=3, crop=48)
    assert [p.name for p in shards] == ["shard_3_0000000.npz", "shard_3_0000003.npz"]
    assert cd.cut_shards(speed_dataset, tmp_path, seed=3, limit=5, shard=3, crop=48) == []
    ds = Dataset.open(speed_dataset)
    sp = ds.split("train")
    crops = cd.read_crops(tmp_path)
    assert crops.images.shape == (5, 48, 48) and tuple(crops.camera[4:]) == (320, 200)
    assert crops.masks is not None and crops.masks.max() == 255
    for j, lb in enumerate(sp.labels[:5]):
        img = read_gray(sp.image_path(lb))
        box = label_box_at(lb, ds.camera, (img.shape[1], img.shape[0]))
        x0, y0, w, h = crops.crop[j]
        # a square window about the box (jitter: 10 % shift, 15 % scale of 1.25x the side)
        assert w == h and 1.25 * 0.85 <= w / max(box[2] - box[0], box[3] - box[1]) <= 1.25 * 1.15
        centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
        assert np.all(np.abs(np.array([x0, y0]) + w / 2 - 0.5 - centre) <= 0.1 * w + 1)
        window = CropTransform(x0, y0, w, h, 48, 48)
        np.testing.assert_array_equal(crops.images[j], apply_crop(img, window))
        full = window.to_full(crops.kp[j].astype(np.float64))
        np.testing.assert_allclose(full, np.asarray(lb.extra["keypoints"]), atol=1e-3)
    np.testing.assert_allclose(crops.q, np.stack([lb.q for lb in sp.labels[:5]]))


def test_bad_crop_folders_are_one_line_errors(tmp_path, crop_sets, tiny_config):
    from satpose.errors import SatposeError
    from satpose.training.api import train

    train_dir, _ = crop_sets
    render_shards(tmp_path / "v64", seed=2, n=2, shard=2, crop=64)
    with pytest.raises(SatposeError, match="64 px crops, not 48"):
        train(
            train_dir,
            tmp_path / "bad",
            _cfg(tiny_config, **{"data.val_data": str(tmp_path / "v64")}),
        )
    with pytest.raises(SatposeError, match="48 px crops, but model.pose.input_size is 64x64"):
        train(train_dir, tmp_path / "bad", _cfg(tiny_config, **{"model.pose.input_size": [64, 64]}))
    (tmp_path / "empty").mkdir()
    with pytest.raises(SatposeError, match="no crop shards"):
        cd.read_crops(tmp_path / "empty")
    assert not (tmp_path / "bad").exists()  # bad input leaves no run folder behind


def test_keypoint_stage_trains_resumes_and_selects_on_crops(tmp_path, crop_sets, tiny_config):
    from satpose.training.api import train

    train_dir, val_dir = crop_sets
    kw = {"model.pose.heads": ["keypoints"], "data.val_data": str(val_dir)}
    run = tmp_path / "kp"
    first = train(
        train_dir, run, _cfg(tiny_config, **kw, **{"runtime.max_steps": 2}), progress=False
    )
    assert first.steps == 2 and not first.finished
    saved = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    res = train(train_dir, run, _cfg(tiny_config, **kw), progress=False)
    assert res.steps == 4 and res.finished
    rows = list(csv.DictReader((run / "history.csv").open()))
    assert [r["step"] for r in rows] == ["2", "4"]
    assert all(float(r["val_kp_median_px"]) > 0 for r in rows)
    assert all(0.0 <= float(r["val_pnp_share"]) <= 1.0 for r in rows)
    assert not (run / "detector.safetensors").exists()  # the detector is not trained here
    assert (run / "pose.safetensors").is_file()
    again = torch.load(run / "checkpoints" / "last.ckpt", weights_only=True)
    weights = [
        k for k in saved["pose"] if not k.endswith(("running_mean", "running_var", "tracked"))
    ]
    assert any(not torch.equal(again["pose"][k], saved["pose"][k]) for k in weights)
    # resumed == uninterrupted, bit for bit
    whole = tmp_path / "whole"
    train(train_dir, whole, _cfg(tiny_config, **kw), progress=False)
    end = torch.load(whole / "checkpoints" / "last.ckpt", weights_only=True)
    assert all(torch.equal(end["pose"][k], again["pose"][k]) for k in end["pose"])


def test_transformer_stage_on_the_frozen_rest_then_ships(tmp_path, crop_sets, tiny_config):
    from satpose.config import load_preset
    from satpose.fileio import atomic_write_text
    from satpose.inference.torch_backend import load_run
    from satpose.model import create_detector
    from satpose.model.weights import load_weights, save_weights
    from satpose.training.api import train
    from satpose.zoo.ship import ship

    train_dir, val_dir = crop_sets
    kp = tmp_path / "kp"
    kw = {"data.val_data": str(val_dir)}
    train(
        train_dir,
        kp,
        _cfg(tiny_config, **kw, **{"model.pose.heads": ["keypoints"]}),
        progress=False,
    )
    tq = tmp_path / "tq"
    stage = {"weights": str(kp), "optim.freeze": ["backbone", "keypoints"], **kw}
    res = train(train_dir, tq, _cfg(tiny_config, **stage), progress=False)
    # the head started from random weights: no start validation to keep
    assert [r["epoch"] for r in res.history][0] != -1
    kp_state = load_weights(kp / "pose.safetensors", kind="pose")[0]
    tq_state = load_weights(tq / "pose.safetensors", kind="pose")[0]
    assert any(k.startswith("translation.") for k in tq_state)
    for k, v in kp_state.items():  # the backbone and keypoint head did not move
        assert torch.equal(v, tq_state[k]), k
    det_run = tmp_path / "det"
    det_run.mkdir()
    cfg = load_preset("quick")
    atomic_write_text(det_run / "config.yaml", cfg.to_yaml())
    det = create_detector(cfg.model.detector)
    conf = cfg.model.detector.model_dump(mode="json")
    save_weights(det_run / "detector.safetensors", det.state_dict(), kind="detector", config=conf)
    folder = ship(
        tq, "kp", {"summary": "test"}, dest=tmp_path / "zoo" / "kp", detector_from=det_run
    )
    pipeline, config, camera = load_run(folder)
    assert list(config.model.pose.heads) == ["transformer", "keypoints"]
    assert camera.size == (960, 600)


def test_mining_repeats_the_crops_whose_keypoints_are_off(tmp_path, crop_sets, tiny_config):
    from satpose.errors import SatposeError
    from satpose.fileio import read_json
    from satpose.training.api import train
    from satpose.training.crop_data import hard_crops, keypoint_net

    train_dir, val_dir = crop_sets
    kw = {"data.val_data": str(val_dir), "model.pose.heads": ["keypoints"]}
    kp = tmp_path / "kp"
    train(train_dir, kp, _cfg(tiny_config, **kw), progress=False)
    net = keypoint_net(str(kp))
    crops = cd.read_crops(train_dir)
    hard = hard_crops(net, crops, max_px=10.0, min_good=3)
    # decoded a few crops at a time (memory), the same crops found
    assert hard_crops(net, crops, max_px=10.0, min_good=3, chunk=3).tolist() == hard.tolist()
    inside = ((crops.kp >= -0.5) & (crops.kp <= 47.5)).all(-1).sum(1)
    assert set(hard) >= set(np.flatnonzero(inside < 3))  # too few inside: always hard
    assert len(hard_crops(net, crops, max_px=1e9, min_good=1)) == int((inside < 1).sum())
    mined = tmp_path / "mined"
    stage = {**kw, "weights": str(kp), "data.mine_copies": 2, "data.mine_max_px": 10.0}
    stage["data.mine_min_good"] = 3
    train(train_dir, mined, _cfg(tiny_config, **stage), progress=False)
    record = read_json(mined / "dataset.json")
    assert read_json(mined / "mined.json")["hard"] == hard.tolist()
    assert record["n_hard"] == len(hard) and record["n_train"] == 16 + 2 * len(hard)
    with pytest.raises(SatposeError, match="needs starting weights"):
        train(train_dir, tmp_path / "m2", _cfg(tiny_config, **{**kw, "data.mine_copies": 1}))


def test_background_swap_keeps_the_spacecraft_and_replaces_the_rest(tmp_path):
    from satpose.geometry import CropTransform
    from satpose.training.background_swap import BackgroundBank, composite, swap_crop

    fg = np.full((40, 60), 200, np.uint8)
    mask = np.zeros((40, 60), np.uint8)
    mask[10:30, 20:40] = 255
    bg = np.full((40, 60), 30, np.uint8)
    out = composite(fg, mask, bg)
    assert (out[15:25, 25:35] == 200).all()  # inside the mask: the spacecraft
    assert (out[:5] == 30).all() and (out[:, :10] == 30).all()  # far outside: the background
    edge = out[10, 20:40]  # the mask's edge blends the two
    assert ((edge > 30) & (edge < 200)).all()
    (tmp_path / "bg").mkdir()
    cv2.imwrite(str(tmp_path / "bg" / "a.png"), np.tile(np.arange(120, dtype=np.uint8), (80, 1)))
    bank = BackgroundBank(tmp_path / "bg")
    window = CropTransform(30.0, 20.0, 40.0, 40.0, 20, 20)  # in a 120x80 image
    crop = swap_crop(np.zeros((20, 20), np.uint8), np.zeros((20, 20), np.uint8), window,
                     (120, 80), bank, np.random.default_rng(0))  # fmt: skip
    # no spacecraft: the crop is the background's window (columns 30-70 of the ramp)
    assert crop.min() >= 30 and crop.max() <= 70 and crop[:, -1].mean() > crop[:, 0].mean()


def test_crop_training_swaps_backgrounds_only_when_asked(tmp_path, crop_sets, tiny_config):
    from satpose.errors import SatposeError
    from satpose.training.sources import open_source

    train_dir, _ = crop_sets
    (tmp_path / "bg").mkdir()
    cv2.imwrite(str(tmp_path / "bg" / "a.png"), np.full((600, 960), 255, np.uint8))
    cfg = _cfg(tiny_config, **{"data.augment.background_p": 1.0})
    with pytest.raises(SatposeError, match="data.backgrounds"):
        open_source(train_dir, cfg).train_dataset()
    cfg = _cfg(
        tiny_config, **{"data.augment.background_p": 1.0, "data.backgrounds": str(tmp_path / "bg")}
    )
    swapped = open_source(train_dir, cfg).train_dataset()
    plain = open_source(train_dir, _cfg(tiny_config)).train_dataset()
    crops = swapped.crops
    j = int(swapped.indices[0])
    outside = crops.masks[j] == 0
    # a white background where the spacecraft is not (augmentation noise aside)
    assert swapped[0]["crop_image"][0].numpy()[outside].mean() > 0.8
    assert plain[0]["crop_image"][0].numpy()[outside].mean() < 0.5


def test_image_training_swaps_backgrounds_by_the_masks(tmp_path, speed_dataset, tiny_config):
    from satpose.data.images import read_gray
    from satpose.training.sources import open_source

    (tmp_path / "bg").mkdir()
    cv2.imwrite(str(tmp_path / "bg" / "a.png"), np.full((100, 160), 255, np.uint8))  # resized
    extra = {"data.augment.background_p": 1.0, "data.backgrounds": str(tmp_path / "bg")}
    extra |= {"model.detector.refine_train_fraction": 0.0, "data.augment.blur_noise_p": 0.0}
    src = open_source(speed_dataset, tiny_config(**extra))
    item = src.train_dataset()[0]
    lb = src.splits.train[0]
    mask = read_gray(src.splits.train_split.mask_path(lb)) > 127
    det = item["det_image"][0].numpy()
    small = cv2.resize(mask.astype(np.float32), det.shape[::-1], interpolation=cv2.INTER_AREA)
    assert det[small == 0].mean() > 0.95  # all but the spacecraft is the white background
    plain = open_source(speed_dataset, tiny_config()).train_dataset()[0]["det_image"][0].numpy()
    assert plain[small == 0].mean() < 0.5


def _with_spacecraft(src, dst, n: int | None = None):
    """A copy of crop folder ``src`` whose spacecraft is Tango's first ``n`` keypoints
    (its shards' ``kp`` cut to them; ``n=None``: 6, the shards left with all 11)."""
    from satpose.spacecraft import Spacecraft, builtin, write_spacecraft

    t = builtin("tango")
    k = 6 if n is None else n
    dst.mkdir()
    for f in cd.shard_files(src):
        with np.load(f) as z:
            rec = {key: z[key] for key in z.files}
        if n is not None:
            rec["kp"] = rec["kp"][:, :n]
        np.savez(dst / f.name, **rec)
    write_spacecraft(dst, Spacecraft(f"tango{k}", t.keypoints[:k], t.centre, 0.6, 1.2))
    return dst


def test_crops_of_another_spacecraft_train_for_its_keypoints(tmp_path, crop_sets, tiny_config):
    from satpose.errors import SatposeError
    from satpose.spacecraft import read_spacecraft
    from satpose.training.api import train

    train_dir, val_dir = crop_sets
    six, six_val = (_with_spacecraft(d, tmp_path / d.name, 6) for d in crop_sets)
    kw = {"model.pose.heads": ["keypoints"], "data.val_data": str(six_val)}
    res = train(six, tmp_path / "run6", _cfg(tiny_config, **kw), progress=False)
    assert res.finished and res.models["pose"].keypoint_head.out.out_channels == 6
    assert read_spacecraft(tmp_path / "run6").n_keypoints == 6
    rows = list(csv.DictReader((tmp_path / "run6" / "history.csv").open()))
    assert all(float(r["val_kp_median_px"]) > 0 for r in rows)
    # validation crops of another object, and shards that do not fit their spacecraft.json
    bad = {"data.val_data": str(val_dir)}
    with pytest.raises(SatposeError) as e:
        train(six, tmp_path / "bad", _cfg(tiny_config, **bad), progress=False)
    assert "\n" not in str(e.value) and str(e.value).startswith(f"{val_dir}: shows 'tango'")
    wrong = _with_spacecraft(train_dir, tmp_path / "wrong")
    with pytest.raises(SatposeError, match="crops hold 11 keypoints, its spacecraft.json names 6"):
        train(wrong, tmp_path / "bad", _cfg(tiny_config), progress=False)
    assert not (tmp_path / "bad").exists()


def test_warped_crops_carry_warped_pose_targets(crop_sets, tiny_config):
    # with the transformer trained, a warped crop's pose targets decode to a pose that
    # puts the keypoints near their warped pixels (not on the unwarped ones); with the
    # transformer frozen the targets stay the crop's own
    from satpose.geometry import CropTransform, project_points
    from satpose.model.pose_param import decode_pose, encode_pose
    from satpose.tango import KEYPOINTS
    from satpose.training.sources import open_source

    train_dir, _ = crop_sets
    warp = {"data.augment.rotate_p": 1.0, "data.augment.photometric_p": 0.0}
    trained = open_source(train_dir, _cfg(tiny_config, **warp)).train_dataset()
    frozen_cfg = _cfg(tiny_config, **warp, **{"optim.freeze": ["transformer"]})
    frozen = open_source(train_dir, frozen_cfg).train_dataset()
    c, cam = trained.crops, trained.camera
    moved = 0
    for i in range(len(trained)):
        item, still = trained[i], frozen[i]
        j = int(trained.indices[i])
        crop = CropTransform(*c.crop[j], c.size, c.size)
        np.testing.assert_allclose(item["kp"].numpy(), still["kp"].numpy(), atol=1e-5)
        t0, q0 = encode_pose(c.q[j], c.r[j], crop, cam)
        np.testing.assert_allclose(still["t"].numpy(), t0[0], atol=1e-6)
        q, r = decode_pose(item["t"].numpy()[None], item["q"].numpy()[None], crop, cam)
        pose_kp = crop.to_crop(project_points(KEYPOINTS, q[0], r[0], cam))
        warped = item["kp"].numpy()
        near = np.linalg.norm(pose_kp - warped, axis=1).max()
        assert near < 0.05 * c.size, near
        moved += np.linalg.norm(c.kp[j] - warped, axis=1).mean() > 3 * near
    assert moved >= len(trained) // 2
