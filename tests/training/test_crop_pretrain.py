"""Pre-training on directly rendered crops: the crops agree with full renders, both
phases train and resume where they stopped, and the run ships with another detector."""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("moderngl")

from satpose.training import crop_pretrain as cp  # noqa: E402
from satpose.training import crops as ck  # noqa: E402


def test_rendered_crops_are_the_crops_of_full_renders(tmp_path):
    from satpose.geometry import Camera, CropTransform, apply_crop
    from satpose.render import Renderer
    from satpose.render.scene import SYNTHETIC, sample_pose, sample_scene

    size, seed = (480, 300), 5
    (shard,) = ck.render_shards(tmp_path, seed=seed, n=3, shard=3, crop=64, size=size)
    d = np.load(shard)
    cam = Camera.speed().scaled(*size)
    ren = Renderer(cam)
    for j in range(3):
        rng = np.random.default_rng([seed, j])
        q, r = sample_pose(rng, cam)
        np.testing.assert_allclose(np.r_[q, r], np.r_[d["q"][j], d["r"][j]])
        full, _ = ren.render(q, r, sample_scene(rng, cam, SYNTHETIC))
        cut = apply_crop(full, CropTransform(*d["crop"][j], 64, 64))
        a, b = (
            cv2.GaussianBlur(x.astype(np.float32) / 255, (0, 0), 2.0) for x in (cut, d["images"][j])
        )
        assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.9, j
        assert np.abs(a - b).mean() < 0.03, j
        # the keypoints are the projected body keypoints in crop pixels
        assert np.isfinite(d["kp"][j]).all()
    ren.release()
    with pytest.raises(ValueError, match="larger"):
        Renderer(cam).use_camera(Camera(cam.fx, cam.fy, 0.0, 0.0, 2000, 2000))


def test_training_resumes_and_its_run_ships(tmp_path):
    from satpose.config import load_preset
    from satpose.fileio import atomic_write_text
    from satpose.inference.torch_backend import load_run
    from satpose.model import create_detector
    from satpose.model.weights import save_weights
    from satpose.zoo.ship import ship

    ck.render_shards(tmp_path / "crops", seed=1, n=8, shard=4)
    ck.render_shards(tmp_path / "val", seed=2, n=4, shard=4)
    run = tmp_path / "run"
    first = cp.train(run, tmp_path / "crops", tmp_path / "val", steps=2, batch=4, eval_every=2)
    assert first["step"] == 2 and first["pool"] == 8
    assert 0.0 <= first["val_keypoints_solved"] <= 1.0 and first["val_kp_median_px"] > 0
    saved = torch.load(run / "last.pt", weights_only=False)
    last = cp.train(run, tmp_path / "crops", tmp_path / "val", steps=4, batch=4, eval_every=2)
    assert last["step"] == 4 and last["time_s"] > first["time_s"]
    rows = list(csv.DictReader((run / "history.csv").open()))
    assert [r["step"] for r in rows] == ["2", "4"]
    again = torch.load(run / "last.pt", weights_only=False)
    weights = [
        k
        for k in saved["net"]
        if not k.endswith(("running_mean", "running_var", "batches_tracked"))
    ]
    moved = [not torch.equal(again["net"][k], saved["net"][k]) for k in weights]
    assert any(moved)  # the two steps after the resume trained the network's weights
    # phase 2: the transformer head on the frozen rest
    both = tmp_path / "both"
    kw = dict(phase="transformer", init=run, batch=4, eval_every=2)
    row = cp.train(both, tmp_path / "crops", tmp_path / "val", steps=2, **kw)
    assert row["val_fused_solved"] == 1.0 and "val_transformer_median_t_rel" in row
    from satpose.model.weights import load_weights

    kp_state = load_weights(run / "pose.safetensors", kind="pose")[0]
    both_state = load_weights(both / "pose.safetensors", kind="pose")[0]
    assert any(k.startswith("translation.") for k in both_state)
    for k, v in kp_state.items():  # the backbone and keypoint head did not move
        assert torch.equal(v, both_state[k]), k
    run = both
    # shipped with a detector of another run: predict's networks load
    det_run = tmp_path / "det"
    det_run.mkdir()
    cfg = load_preset("quick")
    atomic_write_text(det_run / "config.yaml", cfg.to_yaml())
    det = create_detector(cfg.model.detector)
    save_weights(
        det_run / "detector.safetensors",
        det.state_dict(),
        kind="detector",
        config=cfg.model.detector.model_dump(mode="json"),
    )
    folder = ship(
        run, "kp", {"summary": "test"}, dest=tmp_path / "zoo" / "kp", detector_from=det_run
    )
    pipeline, config, camera = load_run(folder)
    assert list(config.model.pose.heads) == ["transformer", "keypoints"]
    assert camera.size == (960, 600)


def test_cut_crops_are_windows_about_the_true_boxes_of_a_dataset(speed_dataset, tmp_path):
    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.geometry import CropTransform, apply_crop

    shards = ck.cut_shards(speed_dataset, tmp_path, seed=3, limit=5, shard=3, crop=48)
    assert [p.name for p in shards] == ["shard_3_0000000.npz", "shard_3_0000003.npz"]
    assert ck.cut_shards(speed_dataset, tmp_path, seed=3, limit=5, shard=3, crop=48) == []
    ds = Dataset.open(speed_dataset)
    sp = ds.split("train")
    pool = ck.ShardPool(tmp_path)
    assert pool.images.shape == (5, 48, 48) and tuple(pool.camera[4:]) == (320, 200)
    for j, lb in enumerate(sp.labels[:5]):
        img = read_gray(sp.image_path(lb))
        box = label_box_at(lb, ds.camera, (img.shape[1], img.shape[0]))
        x0, y0, w, h = pool.crop[j]
        # a square window about the box (jitter: 10 % shift, 15 % scale of 1.25x the side)
        assert w == h and 1.25 * 0.85 <= w / max(box[2] - box[0], box[3] - box[1]) <= 1.25 * 1.15
        centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
        assert np.all(np.abs(np.array([x0, y0]) + w / 2 - 0.5 - centre) <= 0.1 * w + 1)
        window = CropTransform(x0, y0, w, h, 48, 48)
        np.testing.assert_array_equal(pool.images[j], apply_crop(img, window))
        # the keypoints are the label's, in crop pixels
        full = window.to_full(pool.kp[j].astype(np.float64))
        np.testing.assert_allclose(full, np.asarray(lb.extra["keypoints"]), atol=1e-3)
    np.testing.assert_allclose(pool.q, np.stack([lb.q for lb in sp.labels[:5]]))


def test_training_takes_the_crop_size_from_the_crops_and_starts_from_init(tmp_path):
    from satpose.config import load_config
    from satpose.errors import SatposeError
    from satpose.model.weights import load_weights

    ck.render_shards(tmp_path / "c48", seed=1, n=4, shard=4, crop=48)
    ck.render_shards(tmp_path / "v48", seed=2, n=4, shard=4, crop=48)
    ck.render_shards(tmp_path / "v64", seed=2, n=4, shard=4, crop=64)
    with pytest.raises(SatposeError, match="64 px crops, not 48"):
        cp.train(tmp_path / "bad", tmp_path / "c48", tmp_path / "v64", steps=1, batch=2)
    with pytest.raises(SatposeError, match="no shard"):
        cp.train(tmp_path / "bad", tmp_path / "empty", tmp_path / "v48", steps=1, batch=2)
    assert not (tmp_path / "bad").exists()  # bad input leaves no run folder behind
    run = tmp_path / "run"
    cp.train(run, tmp_path / "c48", tmp_path / "v48", steps=1, batch=2, eval_every=1)
    assert list(load_config(run / "config.yaml").model.pose.input_size) == [48, 48]
    # a keypoint-phase network started from a run has that run's weights
    cfg = cp._config("keypoints", 48)
    net, params, _ = cp._network("keypoints", cfg, run)
    saved = load_weights(run / "pose.safetensors", kind="pose")[0]
    assert len(params) == len(list(net.parameters()))
    for k, v in net.state_dict().items():
        assert torch.equal(v, saved[k]), k


def test_mining_adds_copies_of_the_crops_whose_keypoints_are_off(tmp_path):
    from satpose.errors import SatposeError

    ck.render_shards(tmp_path / "pool", seed=3, n=6, shard=3, crop=48)
    run = tmp_path / "run"
    cp.train(run, tmp_path / "pool", tmp_path / "pool", steps=1, batch=2, eval_every=1)
    net = ck.keypoint_net(run)
    pool = ck.ShardPool(tmp_path / "pool")
    good = ck.good_keypoints(net, pool.images, pool.kp, max_px=10.0)
    inside = ((pool.kp >= 0) & (pool.kp <= 47)).all(-1).sum(1)
    assert (good <= inside).all()  # a keypoint off the crop is never good
    assert (ck.good_keypoints(net, pool.images, pool.kp, max_px=1e9) == inside).all()
    min_good = int(np.median(good)) + 1  # at least half of the crops hard
    n, n_hard = ck.mine_shards(
        tmp_path / "pool", run, tmp_path / "hard", max_px=10.0, min_good=min_good
    )
    hard = good < min_good
    assert (n, n_hard) == (6, int(hard.sum()))
    mined = ck.ShardPool(tmp_path / "hard")
    assert len(mined) == 6 + 2 * int(hard.sum())  # the pool, and two more of each hard crop
    # the links sort before the copies: shard by shard, then copy by copy
    assert np.array_equal(mined.images[6:], np.concatenate([pool.images[hard]] * 2))
    assert np.array_equal(mined.kp[6:], np.concatenate([pool.kp[hard]] * 2))
    assert ck.mine_shards(tmp_path / "pool", run, tmp_path / "hard") == (0, 0)  # kept
    # the command line: the same pool, with its own torch threads
    import torch

    args = ["mine", str(tmp_path / "pool"), str(run), str(tmp_path / "hard2"), "--threads", "2"]
    try:
        assert cp.main([*args, "--max-px", "10", "--min-good", str(min_good)]) == 0
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)
    assert len(ck.ShardPool(tmp_path / "hard2")) == len(mined)
    with pytest.raises(SatposeError, match="another folder"):
        ck.mine_shards(tmp_path / "pool", run, tmp_path / "pool")


def test_phase_2_starts_its_head_from_another_run(tmp_path):
    from satpose.errors import SatposeError
    from satpose.model.weights import load_weights

    ck.render_shards(tmp_path / "c", seed=4, n=4, shard=4, crop=48)
    kw = dict(steps=1, batch=2, eval_every=1)
    cp.train(tmp_path / "kp", tmp_path / "c", tmp_path / "c", **kw)
    cp.train(tmp_path / "tq", tmp_path / "c", tmp_path / "c", phase="transformer",
             init=tmp_path / "kp", **kw)  # fmt: skip
    cfg = cp._config("transformer", 48)
    net, _, _ = cp._network("transformer", cfg, tmp_path / "kp", head_from=tmp_path / "tq")
    kp = load_weights(tmp_path / "kp" / "pose.safetensors", kind="pose")[0]
    tq = load_weights(tmp_path / "tq" / "pose.safetensors", kind="pose")[0]
    own = net.state_dict()
    heads = [k for k in own if k.startswith(("translation.", "orientation."))]
    assert heads and all(torch.equal(own[k], tq[k]) for k in heads)  # the head from tq
    assert all(torch.equal(own[k], v) for k, v in kp.items())  # the rest from kp
    fresh, _, _ = cp._network("transformer", cfg, tmp_path / "kp")
    assert not all(torch.equal(fresh.state_dict()[k], tq[k]) for k in heads)
    with pytest.raises(SatposeError, match="no transformer head"):
        cp._network("transformer", cfg, tmp_path / "kp", head_from=tmp_path / "kp")
