"""Speed of the pose network and the detector: training images/s (forward +
backward + AdamW step) and forward latency at batch 1.

    python bench/bench_model.py                       # quick-preset sizes, CPU
    python bench/bench_model.py --size 224 --d-model 256 --nhead 8 --layers 2 \
        --det-size 240 384 --device cuda --amp        # paper-preset sizes

    python bench/bench_model.py --segmentation 40   # classical mask vs rendered truth

    python bench/bench_model.py --preset quick --threads 1   # a preset's two networks,
                                                  # NCHW against channels-last (NHWC)

Prints one line per measurement; median of ``--repeat`` timed runs after warm-up.
On a shared CPU, ``--threads 1`` is often faster than 2 (threads wait on each other
when another process holds a core).
"""

from __future__ import annotations

import argparse
import statistics
import time


def _timed(fn, warmup: int, repeat: int, sync) -> float:
    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_segmentation(n: int) -> None:
    """Mask IoU and box IoU of ``segment_spacecraft`` against rendered truth."""
    import numpy as np

    from satpose.data.boxes import mask_bbox
    from satpose.data.preprocess import segment_spacecraft
    from satpose.geometry import Camera
    from satpose.metrics import bbox_iou
    from satpose.render.renderer import Renderer
    from satpose.render.scene import sample_pose, sample_scene

    cam = Camera.speed().scaled(480, 300)
    renderer = Renderer(cam)
    rng = np.random.default_rng(0)
    for share, name in ((0.0, "black"), (1.0, "earth")):
        ious, box_ious, times = [], [], []
        for _ in range(n):
            q, r = sample_pose(rng, cam)
            img, mask = renderer.render(q, r, sample_scene(rng, cam, earth_share=share))
            t0 = time.perf_counter()
            m = segment_spacecraft(img)
            times.append(time.perf_counter() - t0)
            t = mask > 0
            ious.append((m & t).sum() / max((m | t).sum(), 1))
            a, b = mask_bbox(m), mask_bbox(t)
            if a is None or b is None:
                box_ious.append(0.0)
                continue
            box_ious.append(float(bbox_iou(np.asarray(a), np.asarray(b))))
        print(
            f"segmentation {name:5s} background, {n} images 480x300: mask IoU mean "
            f"{np.mean(ious):.3f} median {np.median(ious):.3f}; box IoU mean "
            f"{np.mean(box_ious):.3f} median {np.median(box_ious):.3f}; "
            f"{1e3 * np.median(times):.1f} ms/image"
        )
    renderer.release()


def bench_preset(a) -> None:
    """A preset's detector and pose network as configured (their training loss on
    random inputs and targets), in NCHW and in channels-last memory order."""
    import torch

    from satpose.config import load_preset
    from satpose.model import create_detector, create_pose_net
    from satpose.training.losses import joint_loss

    cfg = load_preset(a.preset)
    torch.set_num_threads(a.threads)
    dev, b = torch.device(a.device), a.batch
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    (dh, dw), (ph, pw) = cfg.model.detector.input_size, cfg.model.pose.input_size
    xd, xp = torch.rand(b, 1, dh, dw, device=dev), torch.rand(b, 1, ph, pw, device=dev)
    g = torch.Generator(device="cpu").manual_seed(0)
    target = {
        "t": torch.randn(b, 3, generator=g),
        "q": torch.nn.functional.normalize(torch.randn(b, 4, generator=g), dim=1),
        "det_box": torch.tensor([[0.3, 0.3, 0.6, 0.6]]).expand(b, 4),
        "kp": torch.rand(b, 11, 2, generator=g) * pw,
        "kp_valid": torch.ones(b, 11, dtype=torch.bool),
        "det_mask": (torch.rand(b, 1, dh, dw, generator=g) > 0.9).float(),
        "det_mask_valid": torch.ones(b),
    }
    target = {k: v.to(dev) for k, v in target.items()}
    print(f"preset {a.preset}: device {a.device}, threads {a.threads}, batch {b}")
    for fmt, name in ((torch.contiguous_format, "NCHW"), (torch.channels_last, "channels-last")):
        torch.manual_seed(0)
        det = create_detector(cfg.model.detector).to(dev, memory_format=fmt)
        pose = create_pose_net(cfg.model.pose).to(dev, memory_format=fmt)
        opt = torch.optim.AdamW([*det.parameters(), *pose.parameters()], lr=1e-4)

        def step(with_pose: bool, det=det, pose=pose, opt=opt) -> None:
            pred = pose(xp) if with_pose else {}
            loss = joint_loss(pred, det(xd), target, cfg.loss)[0]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        det.train()
        pose.train()
        t_d = _timed(lambda: step(False), a.warmup, a.repeat, sync)
        t_j = _timed(lambda: step(True), a.warmup, a.repeat, sync)
        det.eval()
        pose.eval()
        with torch.no_grad():
            l_d = _timed(lambda det=det: det(xd[:1]), a.warmup, a.repeat * 4, sync)
            l_p = _timed(lambda pose=pose: pose(xp[:1]), a.warmup, a.repeat * 4, sync)
        print(
            f"{name:14s} training step: detector {t_d:.3f} s, detector + pose {t_j:.3f} s; "
            f"latency at batch 1: detector {1e3 * l_d:.1f} ms, pose {1e3 * l_p:.1f} ms"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backbone", default="efficientnet_b0")
    ap.add_argument("--size", type=int, default=128, help="crop side (pixels)")
    ap.add_argument("--d-model", type=int, default=64)
    ap.add_argument("--nhead", type=int, default=4)
    ap.add_argument("--layers", type=int, default=1, help="encoder and decoder layers")
    ap.add_argument("--ff", type=int, default=None, help="dim_feedforward (2 x d_model)")
    ap.add_argument("--det-backbone", default="tinynet_d")
    ap.add_argument("--det-size", type=int, nargs=2, default=(80, 128), metavar=("H", "W"))
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--amp", action="store_true", help="bf16/fp16 autocast (GPU)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument(
        "--segmentation",
        type=int,
        default=0,
        metavar="N",
        help="only measure segment_spacecraft on N rendered images per background",
    )
    ap.add_argument("--preset", default=None, help="time this preset's networks (both layouts)")
    a = ap.parse_args()
    if a.preset:
        bench_preset(a)
        return
    if a.segmentation:
        bench_segmentation(a.segmentation)
        return

    import torch

    from satpose.model import create_detector, create_pose_net
    from satpose.training.losses import detector_loss, pose_loss

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    dev = torch.device(a.device)
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    amp = torch.autocast(dev.type, dtype=torch.float16 if dev.type == "cuda" else torch.bfloat16)
    ctx = amp if a.amp else torch.autocast(dev.type, enabled=False)
    pose = create_pose_net(
        {
            "backbone": a.backbone,
            "input_size": (a.size, a.size),
            "d_model": a.d_model,
            "nhead": a.nhead,
            "num_encoder_layers": a.layers,
            "num_decoder_layers": a.layers,
            "dim_feedforward": a.ff or 2 * a.d_model,
        }
    ).to(dev)
    det = create_detector({"backbone": a.det_backbone, "input_size": tuple(a.det_size)}).to(dev)
    n_pose = sum(p.numel() for p in pose.parameters()) / 1e6
    n_det = sum(p.numel() for p in det.parameters()) / 1e6
    print(f"device {a.device}, threads {a.threads}, amp {a.amp}")
    print(f"pose net {a.backbone} {a.size}x{a.size} d_model {a.d_model}: {n_pose:.2f} M params")
    print(f"detector {a.det_backbone} {a.det_size[0]}x{a.det_size[1]}: {n_det:.2f} M params")

    x = torch.rand(a.batch, 1, a.size, a.size, device=dev)
    tgt = {"t": torch.zeros(a.batch, 3, device=dev), "q": torch.ones(a.batch, 4, device=dev) / 2}
    xd = torch.rand(a.batch, 1, *a.det_size, device=dev)
    bd = torch.tensor([[0.3, 0.3, 0.6, 0.6]], device=dev).expand(a.batch, 4)
    opt_p = torch.optim.AdamW(pose.parameters(), lr=1e-4)
    opt_d = torch.optim.AdamW(det.parameters(), lr=1e-4)

    def step_pose():
        with ctx:
            loss = pose_loss(pose(x), tgt)["total"]
        opt_p.zero_grad(set_to_none=True)
        loss.backward()
        opt_p.step()

    def step_det():
        with ctx:
            loss = detector_loss(det(xd), bd)
        opt_d.zero_grad(set_to_none=True)
        loss.backward()
        opt_d.step()

    pose.train()
    det.train()
    t = _timed(step_pose, a.warmup, a.repeat, sync)
    print(f"pose train      batch {a.batch}: {a.batch / t:8.1f} images/s")
    t = _timed(step_det, a.warmup, a.repeat, sync)
    print(f"detector train  batch {a.batch}: {a.batch / t:8.1f} images/s")
    pose.eval()
    det.eval()
    x1, xd1 = x[:1], xd[:1]
    with torch.no_grad():
        t_p = _timed(lambda: pose(x1), a.warmup, a.repeat * 4, sync)
        t_d = _timed(lambda: det(xd1), a.warmup, a.repeat * 4, sync)
    print(f"pose latency    batch 1: {1e3 * t_p:8.2f} ms")
    print(f"detector latency batch 1: {1e3 * t_d:7.2f} ms")
    print(f"detector + pose batch 1: {1e3 * (t_p + t_d):8.2f} ms (network time only)")


if __name__ == "__main__":
    main()
