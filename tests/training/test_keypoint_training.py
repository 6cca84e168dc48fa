"""The keypoint head's training: targets projected into the crop, the DSNT-style loss,
and a small network that overfits 20 crops to under a pixel."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("timm")

from satpose.data.boxes import label_box  # noqa: E402
from satpose.data.images import read_gray  # noqa: E402
from satpose.data.layout import Dataset  # noqa: E402
from satpose.geometry import apply_crop, crop_window  # noqa: E402
from satpose.model.heatmaps import decode_heatmaps, gaussian_logits  # noqa: E402
from satpose.training.losses import keypoint_loss  # noqa: E402
from satpose.training.torch_data import keypoint_targets  # noqa: E402


def _crops(root, size: int, n: int):
    ds = Dataset.open(root)
    split, cam = ds.split("train"), ds.camera
    xs, kps, valid, labels = [], [], [], []
    for lb in split.labels[:n]:
        img = read_gray(split.image_path(lb)).astype(np.float32) / 255.0
        c = crop_window(label_box(lb, cam), (size, size), scale=1.25)
        xs.append(apply_crop(img, c))
        kp, ok = keypoint_targets(lb.q, lb.r, cam, c)
        kps.append(kp)
        valid.append(ok)
        labels.append((lb, c))
    return np.stack(xs), np.stack(kps), np.stack(valid), labels


def test_targets_are_the_rendered_keypoints_in_crop_pixels(speed_dataset) -> None:
    _, kps, valid, labels = _crops(speed_dataset, 64, 8)
    for kp, ok, (lb, c) in zip(kps, valid, labels, strict=True):
        rendered = c.to_crop(np.asarray(lb.extra["keypoints"]))
        assert np.abs(kp - rendered).max() < 1e-3
        inside = np.all((rendered >= -0.5) & (rendered <= 63.5), axis=1)
        np.testing.assert_array_equal(ok, inside)


def test_loss_is_lowest_at_the_target_gaussian() -> None:
    rng = np.random.default_rng(0)
    kp = rng.uniform(8, 56, (2, 11, 2))
    valid = torch.ones(2, 11, dtype=torch.bool)
    target = torch.from_numpy(gaussian_logits(kp, (16, 16), 4, 4.0))
    l1, js = keypoint_loss(target, torch.from_numpy(kp), valid, 4, 4.0)
    assert float(l1) < 0.2 and float(js) < 1e-4  # only the map's truncation at the edges
    off = torch.from_numpy(gaussian_logits(kp + 6.0, (16, 16), 4, 4.0))
    l1_off, js_off = keypoint_loss(off, torch.from_numpy(kp), valid, 4, 4.0)
    assert float(l1_off) > 8.0 and float(js_off) > 0.1
    # invalid keypoints do not count
    none = torch.zeros(2, 11, dtype=torch.bool)
    assert float(keypoint_loss(off, torch.from_numpy(kp), none, 4, 4.0)[0]) == 0.0


@pytest.mark.slow
def test_keypoint_head_overfits_20_crops_to_under_a_pixel(speed_dataset) -> None:
    from satpose.model import create_pose_net

    size = 64
    xs, kps, valid, _ = _crops(speed_dataset, size, 20)
    x = torch.from_numpy(xs)[:, None]
    kp, ok = torch.from_numpy(kps), torch.from_numpy(valid)
    torch.manual_seed(0)
    cfg = {
        "backbone": "mobilenetv3_small_100",
        "input_size": [size, size],
        "heads": ["keypoints"],
        "keypoints": {"levels": [1, 2, 3], "channels": 32},
    }
    net = create_pose_net(cfg)
    opt = torch.optim.AdamW(net.parameters(), 3e-3)
    for _ in range(150):
        l1, js = keypoint_loss(net(x)["heatmaps"], kp, ok, net.heatmap_stride, 2.0)
        opt.zero_grad()
        (l1 / (size / 2) + js).backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        uv, conf = decode_heatmaps(net(x)["heatmaps"].numpy(), net.heatmap_stride)
    err = np.linalg.norm(uv - kps, axis=-1)[valid]
    assert np.median(err) < 1.0 and np.percentile(err, 90) < 1.0
    assert np.median(conf[valid]) > 0.5
