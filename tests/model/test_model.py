"""Pose network, detector, registry, configs and losses (tiny models, CPU)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from pydantic import ValidationError

from satpose.model import (
    DetectorConfig,
    PoseNetConfig,
    create_detector,
    create_pose_net,
    list_models,
    register_model,
)
from satpose.model.detector import boxes_to_normalized, detector_input
from satpose.model.dual_transformer import quaternion_activation, sinusoidal_encoding_2d
from satpose.training.losses import (
    detector_loss,
    pose_loss,
    rotation_loss,
    translation_loss,
)

TINY_POSE = dict(
    backbone="tinynet_e",
    input_size=(64, 64),
    d_model=32,
    nhead=2,
    num_encoder_layers=1,
    num_decoder_layers=1,
    dim_feedforward=64,
    num_queries=2,
    head_hidden=32,
    dropout=0.0,
    head_dropout=0.0,
)
TINY_DET = dict(backbone="tinynet_e", input_size=(64, 96), channels=16)


def _pose_net(seed: int = 0, **kw):
    torch.manual_seed(seed)
    return create_pose_net({**TINY_POSE, **kw})


def _targets(b: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q = torch.nn.functional.normalize(torch.randn(b, 4, generator=g), dim=1)
    q = torch.where(q[:, :1] < 0, -q, q)
    return {"t": torch.randn(b, 3, generator=g) * 0.3, "q": q}


def test_pose_net_shapes_and_unit_quaternion() -> None:
    net = _pose_net()
    out = net(torch.rand(3, 1, 64, 64))
    assert out["t"].shape == (3, 3) and out["q"].shape == (3, 4)
    torch.testing.assert_close(out["q"].norm(dim=1), torch.ones(3))
    # a non-square input works too (token count follows the feature map)
    out2 = net(torch.rand(2, 1, 64, 96))
    assert out2["q"].shape == (2, 4)
    assert net.strides[TINY_POSE.get("level_t", 3)] != net.strides[TINY_POSE.get("level_r", 4)]


def test_gradients_reach_both_channels_and_only_their_own() -> None:
    net = _pose_net()
    out = net(torch.rand(2, 1, 64, 64))
    out["t"].sum().backward()
    assert net.translation.editor.weight.grad.abs().sum() > 0
    assert net.orientation.editor.weight.grad is None  # the t loss leaves the q channel alone
    net.zero_grad(set_to_none=True)
    loss = pose_loss(net(torch.rand(2, 1, 64, 64)), _targets(2))["total"]
    loss.backward()
    for name in [
        "translation.editor.weight",
        "translation.queries",
        "orientation.editor.weight",
        "orientation.queries",
        "orientation.head.4.weight",
    ]:
        grad = dict(net.named_parameters())[name].grad
        assert grad is not None and float(grad.abs().sum()) > 0, name
    backbone_grads = [p.grad for p in net.backbone.parameters() if p.grad is not None]
    assert backbone_grads and sum(float(g.abs().sum()) for g in backbone_grads) > 0


def test_same_seed_same_network_and_output() -> None:
    x = torch.rand(2, 1, 64, 64)
    a, b, c = _pose_net(1).eval(), _pose_net(1).eval(), _pose_net(2).eval()
    with torch.no_grad():
        oa, ob, oc = a(x), b(x), c(x)
    torch.testing.assert_close(oa["t"], ob["t"], rtol=0, atol=0)
    torch.testing.assert_close(oa["q"], ob["q"], rtol=0, atol=0)
    assert not torch.allclose(oa["t"], oc["t"])


def test_pose_net_learns_a_tiny_batch() -> None:
    net = _pose_net(3)
    x = torch.rand(4, 1, 64, 64)
    tgt = _targets(4, seed=1)
    opt = torch.optim.AdamW(net.parameters(), lr=2e-3)
    losses = []
    for _ in range(25):
        loss = pose_loss(net(x), tgt)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0], losses


def test_detector_returns_valid_boxes_and_learns() -> None:
    torch.manual_seed(0)
    det = create_detector(TINY_DET)
    x = torch.zeros(4, 1, 64, 96)
    gt = torch.tensor(
        [[0.1, 0.2, 0.4, 0.5], [0.5, 0.5, 0.9, 0.8], [0.3, 0.1, 0.6, 0.4], [0.2, 0.6, 0.45, 0.95]]
    )
    for i, b in enumerate(gt):
        x0, y0, x1, y1 = (b * torch.tensor([96, 64, 96, 64])).long().tolist()
        x[i, 0, y0:y1, x0:x1] = 0.8
    box = det(x).detach()
    assert box.shape == (4, 4)
    assert bool((box[:, 0] <= box[:, 2]).all()) and bool((box[:, 1] <= box[:, 3]).all())
    assert float(box.min()) >= 0.0 and float(box.max()) <= 1.0
    opt = torch.optim.AdamW(det.parameters(), lr=3e-3)
    first = detector_loss(det(x), gt).item()
    for _ in range(30):
        loss = detector_loss(det(x), gt)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.5 * first


def test_box_normalisation_round_trip_and_detector_input() -> None:
    box = np.array([[10.0, 20.0, 300.0, 200.0]])
    n = boxes_to_normalized(box, 1920, 1200)
    np.testing.assert_allclose(n * [1920, 1200, 1920, 1200] - 0.5, box)
    np.testing.assert_allclose(
        boxes_to_normalized(np.array([-0.5, -0.5, 1919.5, 1199.5]), 1920, 1200), [0, 0, 1, 1]
    )
    t = boxes_to_normalized(torch.tensor(box), 1920, 1200)
    torch.testing.assert_close(t, torch.tensor(n))
    img = detector_input(np.zeros((1200, 1920), np.float32), (160, 256))
    assert img.shape == (160, 256) and img.dtype == np.float32


def test_positional_encoding_matches_eq2() -> None:
    pe = sinusoidal_encoding_2d(3, 5, 16)
    assert pe.shape == (15, 16)
    d = 8
    for row, col in [(0, 0), (2, 3), (1, 4)]:
        tok = pe[row * 5 + col]
        for i in range(0, d, 2):
            f = 1.0 / 10000 ** (i / d)
            assert float(tok[i]) == pytest.approx(math.sin(row * f), abs=1e-6)
            assert float(tok[i + 1]) == pytest.approx(math.cos(row * f), abs=1e-6)
            assert float(tok[d + i]) == pytest.approx(math.sin(col * f), abs=1e-6)
            assert float(tok[d + i + 1]) == pytest.approx(math.cos(col * f), abs=1e-6)
    with pytest.raises(ValueError):
        sinusoidal_encoding_2d(2, 2, 6)


def test_quaternion_activation() -> None:
    x = torch.tensor([[3.0, 0.0, 4.0, 0.0], [-1.0, -1.0, -1.0, -1.0]])
    torch.testing.assert_close(
        quaternion_activation(x), torch.tensor([[0.6, 0, 0.8, 0], [-0.5] * 4])
    )


def test_configs_validate() -> None:
    with pytest.raises(ValidationError, match="different"):
        PoseNetConfig(level_t=3, level_r=3)
    with pytest.raises(ValidationError, match="divisible"):
        PoseNetConfig(d_model=36, nhead=5)
    with pytest.raises(ValidationError):
        PoseNetConfig(dropout=1.5)
    with pytest.raises(ValidationError):
        PoseNetConfig(unknown_field=1)
    with pytest.raises(ValidationError, match="finer"):
        DetectorConfig(levels=(3, 2))
    cfg = PoseNetConfig.model_validate({"d_model": 64, "nhead": 8, "num_encoder_layers": 3})
    assert cfg.d_model == 64 and cfg.num_encoder_layers == 3


def test_old_run_configs_with_the_detector_head_field_still_load(tmp_path) -> None:
    from satpose.config import TrainConfig, load_config

    cfg = TrainConfig().to_dict()
    assert "head" not in cfg["model"]["detector"]
    cfg["model"]["detector"]["head"] = "dense"  # what run folders used to record
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert load_config(path) == TrainConfig()
    with pytest.raises(ValidationError):
        DetectorConfig.model_validate({"head": "sparse"})


def test_importing_the_package_and_registry_loads_no_model() -> None:
    code = (
        "import sys, satpose.model, satpose.model.registry as r; "
        "heavy = ('torch', 'timm', 'satpose.model.detector'); "
        "print(sorted(m for m in heavy if m in sys.modules)); "
        "print(r.list_models()); print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:3] == [
        "[]",
        "['dual_transformer', 'box_detector', 'edge_detector']",
        "True",
    ]


def test_a_failing_registration_step_is_retried() -> None:
    from satpose.model import registry

    calls = []

    def flaky() -> None:
        calls.append(1)
        if len(calls) == 1:
            raise ImportError("not yet")

    registry.on_first_lookup(flaky)
    with pytest.raises(ImportError, match="not yet"):
        list_models()
    assert "box_detector" in list_models() and len(calls) == 2
    list_models()
    assert len(calls) == 2


def test_registry() -> None:
    assert "dual_transformer" in list_models("pose")
    assert "box_detector" in list_models("detector")
    with pytest.raises(ValueError, match="unknown pose model"):
        create_pose_net({**TINY_POSE, "name": "nope"})
    with pytest.raises(ValueError, match="twice"):

        @register_model("pose")
        def dual_transformer(cfg):  # noqa: ARG001
            return None


def test_rotation_loss_values() -> None:
    q = torch.tensor([[1.0, 0.0, 0.0, 0.0]])
    q90 = torch.tensor([[math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]])
    assert float(rotation_loss(q, q)) == pytest.approx(0.0, abs=1e-7)
    assert float(rotation_loss(q, -q)) == pytest.approx(0.0, abs=1e-7)
    assert float(rotation_loss(q90, q)) == pytest.approx(1 - math.cos(math.pi / 4), abs=1e-6)
    assert float(rotation_loss(-q90, q, kind="geodesic")) == pytest.approx(math.pi / 2, abs=1e-5)
    g = torch.tensor([[0.9, 0.1, 0.2, 0.3]], requires_grad=True)
    rotation_loss(g, q, kind="geodesic").backward()
    assert torch.isfinite(g.grad).all()
    p = q.clone().requires_grad_(True)
    rotation_loss(p, q, kind="geodesic").backward()  # zero error: finite gradient
    assert torch.isfinite(p.grad).all()
    with pytest.raises(ValueError):
        rotation_loss(q, q, kind="nope")


def test_translation_detector_and_pose_loss() -> None:
    a = torch.tensor([[0.0, 0.0, 0.0]])
    b = torch.tensor([[1.0, 0.005, -0.5]])
    # smooth L1, beta 0.01: |d| - beta/2 above beta, d^2 / (2 beta) below
    expected = (1.0 - 0.005) + 0.005**2 / 0.02 + (0.5 - 0.005)
    assert float(translation_loss(a, b)) == pytest.approx(expected, rel=1e-6)
    box = torch.tensor([[0.1, 0.1, 0.5, 0.5]])
    assert float(detector_loss(box, box)) == pytest.approx(0.0, abs=1e-6)
    shifted = torch.tensor([[0.3, 0.1, 0.7, 0.5]])
    # IoU 1/3, enclosing box = union: GIoU loss 2/3; L1 mean 0.1 * weight 5
    assert float(detector_loss(shifted, box)) == pytest.approx(2 / 3 + 0.5, abs=1e-5)
    pred = {"t": a, "q": torch.tensor([[1.0, 0, 0, 0]])}
    tgt = {"t": b, "q": torch.tensor([[0.0, 1.0, 0, 0]])}
    out = pose_loss(pred, tgt, weights={"q": 2.0})
    assert set(out) == {"t", "q", "total"}
    assert float(out["q"]) == pytest.approx(1.0)
    assert float(out["total"]) == pytest.approx(float(out["t"]) + 2.0)


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).resolve().parents[2] / "configs").rglob("*.yaml")),
    ids=lambda p: f"{p.parent.name}/{p.name}",
)
def test_every_recipe_config_resolves_over_the_quick_preset(path) -> None:
    """A mistyped key in a recipe's config is found here, not hours into the recipe."""
    from satpose.config import resolve_config

    cfg = resolve_config("quick", path, {})
    assert cfg.to_dict()["model"]["pose"]["input_size"] in ([128, 128], [160, 160])
