"""Pre-training the pose network's keypoint head on crops rendered directly.

From random weights the keypoint head learns only from very many distinct views
(docs/shipped_models.md): far more than a set of full 960x600 renders that a CPU can
make and decode. So this stage renders the training crops themselves: each a window
about the (jittered) true box of a SPEED-like pose, rendered at the window's own
resolution through the shifted camera and cut to the crop size by the pipeline's own
:func:`~satpose.geometry.apply_crop` (about 15 ms a crop on one core), written in
shards of 1,000; the trainer adds new shards to its pool as they appear, so
rendering and training run side by side. The network is the quick preset's pose
network with the keypoint head alone; the loss, :func:`keypoint_loss`, the same as in
``satpose train``; the run folder it writes (``pose.safetensors``, ``config.yaml``,
``dataset.json``, ``history.csv``) is shipped with another run's detector
(``python -m satpose.zoo.ship RUN NAME --detector-from DETECTOR_RUN``), and a fine-tune
from it (``satpose train --weights``) starts the transformer head from random weights.

    python -m satpose.training.crop_keypoints render CROPS --n 8000 --seed 11
    python -m satpose.training.crop_keypoints render VAL --n 500 --seed 12
    python -m satpose.training.crop_keypoints train RUN --crops CROPS --val VAL --steps 13000

Training resumes from ``RUN/last.pt``; every ``--eval-every`` steps it scores the
validation crops (keypoint error in crop pixels; the pipeline's PnP pose from them) and
writes the networks. Written here because no library renders and trains this way.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

SHARD = "shard_{seed}_{start:07d}.npz"


def render_shards(
    out: Path,
    *,
    seed: int,
    n: int,
    start: int = 0,
    shard: int = 1000,
    crop: int = 128,
    size: tuple[int, int] = (960, 600),
    scale: float = 1.25,
    jitter: tuple[float, float] = (0.1, 0.15),
) -> list[Path]:
    """Render crops ``start .. start + n`` of ``seed`` into shards under ``out`` (those
    already there are kept); returns the shards written. Each holds ``images (m, crop,
    crop)`` uint8, ``kp (m, 11, 2)`` crop pixels, ``crop (m, 4)`` the window (x0, y0,
    width, height) in full-image pixels, ``q``, ``r``, ``earth`` and the camera."""
    from satpose.geometry import Camera, CropTransform, apply_crop, crop_window, project_points
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.renderer import Renderer
    from satpose.render.scene import SYNTHETIC, sample_pose, sample_scene
    from satpose.tango import KEYPOINTS

    w, h = size
    cam = Camera.speed().scaled(w, h)
    side = 1024  # the largest window rendered (larger ones are rendered at this side)
    ren = Renderer(Camera(cam.fx, cam.fy, side / 2, side / 2, side, side))
    verts = ren.mesh.vertices
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for s0 in range(start, start + n, shard):
        path = out / SHARD.format(seed=seed, start=s0)
        if path.exists():
            continue
        m = min(shard, start + n - s0)
        rec = {
            "images": np.zeros((m, crop, crop), np.uint8),
            "kp": np.zeros((m, len(KEYPOINTS), 2), np.float32),
            "q": np.zeros((m, 4)),
            "r": np.zeros((m, 3)),
            "crop": np.zeros((m, 4)),
            "earth": np.zeros(m, bool),
        }
        for j in range(m):
            rng = np.random.default_rng([seed, s0 + j])
            q, r = sample_pose(rng, cam)
            scene = sample_scene(rng, cam, SYNTHETIC)
            uv = project_points(verts, q, r, cam)
            uv = uv[np.isfinite(uv).all(1)]
            box = np.clip([*uv.min(0), *uv.max(0)], -0.5, [w - 0.5, h - 0.5, w - 0.5, h - 0.5])
            cw = crop_window(box, (crop, crop), scale=scale, jitter=jitter, rng=rng)
            x0, y0 = int(np.floor(cw.x0)), int(np.floor(cw.y0))
            nw = min(int(np.ceil(cw.width)) + 2, side)
            ren.use_camera(Camera(cam.fx, cam.fy, cam.cx - x0, cam.cy - y0, nw, nw))
            img = apply_camera_effects(ren.layers(q, r, scene), scene, cam)
            # outside the full image there is nothing (apply_crop pads with 0 there too)
            xs, ys = np.arange(nw) + x0, np.arange(nw) + y0
            img[(ys < 0) | (ys >= h), :] = 0
            img[:, (xs < 0) | (xs >= w)] = 0
            local = CropTransform(cw.x0 - x0, cw.y0 - y0, cw.width, cw.height, crop, crop)
            rec["images"][j] = apply_crop(img, local)
            rec["kp"][j] = cw.to_crop(project_points(KEYPOINTS, q, r, cam))
            rec["q"][j], rec["r"][j] = q, r
            rec["crop"][j] = [cw.x0, cw.y0, cw.width, cw.height]
            rec["earth"][j] = scene.earth is not None
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **rec, camera=np.array([cam.fx, cam.fy, cam.cx, cam.cy, w, h]))
        tmp.rename(path)
        written.append(path)
    ren.release()
    return written


def augment_crop(img: np.ndarray, kp: np.ndarray, rng: np.random.Generator):
    """A training crop in [0, 1] and its keypoints: an in-plane rotation (any angle),
    a little zoom and shift, gamma / gain / offset, blur and noise."""
    import cv2

    s = img.shape[0]
    c = (s - 1) / 2.0
    m = cv2.getRotationMatrix2D((c, c), rng.uniform(-180, 180), np.exp(rng.uniform(-0.1, 0.1)))
    m[:, 2] += rng.uniform(-0.06, 0.06, 2) * s
    x = cv2.warpAffine(img, m, (s, s), flags=cv2.INTER_LINEAR, borderValue=0)
    x = x.astype(np.float32) / 255.0
    if rng.random() < 0.8:
        g, a, b = np.exp(rng.normal(0, 0.25)), np.exp(rng.normal(0, 0.25)), rng.normal(0, 0.04)
        x = np.clip(a * np.power(x, g) + b, 0, 1)
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.2))
    if rng.random() < 0.5:
        x = np.clip(x + rng.normal(0, rng.uniform(0.01, 0.06), x.shape), 0, 1)
    return x.astype(np.float32), (kp @ m[:, :2].T + m[:, 2]).astype(np.float32)


class ShardPool:
    """The crops of every shard in a folder, grown by :meth:`refresh`."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.files = Path(folder), []
        self.images = np.zeros((0, 1, 1), np.uint8)
        self.kp = np.zeros((0, 11, 2), np.float32)
        self.refresh()

    def refresh(self) -> None:
        files = sorted(str(p) for p in self.folder.glob("shard_*.npz") if ".tmp" not in p.name)
        new = [f for f in files if f not in self.files]
        if new:
            parts = [np.load(f) for f in new]
            ims = [p["images"] for p in parts]
            self.images = np.concatenate(([self.images] if len(self.images) else []) + ims)
            self.kp = np.concatenate([self.kp, *(p["kp"] for p in parts)])
            self.files += new

    def __len__(self) -> int:
        return len(self.images)


def load_val(folder: Path) -> dict:
    """All crops of ``folder``'s shards, with their records, as one dict of arrays."""
    parts = [np.load(p) for p in sorted(Path(folder).glob("shard_*.npz"))]
    if not parts:
        from satpose.errors import SatposeError

        raise SatposeError(f"{folder}: no shard_*.npz (render them first)")
    d = {k: np.concatenate([p[k] for p in parts]) for k in ("images", "kp", "q", "r", "crop")}
    d["camera"] = parts[0]["camera"]
    return d


def score(net, val: dict, batch: int = 100) -> dict:
    """Keypoint error (crop pixels) and the pipeline's PnP pose on validation crops."""
    import torch

    from satpose.geometry import Camera, CropTransform
    from satpose.geometry.pnp import solve_pnp
    from satpose.inference.decode import KeypointSettings, heatmap_keypoints
    from satpose.metrics import relative_translation_error, rotation_error_deg
    from satpose.tango import KEYPOINTS

    fx, fy, cx, cy, w, h = val["camera"]
    cam = Camera(fx, fy, cx, cy, int(w), int(h))
    s = val["images"].shape[1]
    crops = [CropTransform(*c, s, s) for c in val["crop"]]
    net.eval()
    with torch.no_grad():
        maps = [
            net(torch.from_numpy(val["images"][i : i + batch, None] / np.float32(255)))["heatmaps"]
            for i in range(0, len(crops), batch)
        ]
    uv, conf = heatmap_keypoints(torch.cat(maps).numpy(), crops)
    uv_crop = np.stack([c.to_crop(u) for c, u in zip(crops, uv, strict=True)])
    inside = ((val["kp"] >= 0) & (val["kp"] <= s - 1)).all(-1)
    err = np.linalg.norm(uv_crop - val["kp"], axis=-1)[inside]
    ks, e_r, e_t = KeypointSettings(), [], []
    for i in range(len(crops)):
        res = solve_pnp(
            uv[i],
            KEYPOINTS,
            cam,
            confidence=conf[i],
            min_confidence=ks.min_confidence,
            ransac_px=ks.ransac_px,
            min_inliers=ks.min_inliers,
        )
        ok = res.ok
        e_r.append(float(rotation_error_deg(res.q, val["q"][i])) if ok else 180.0)
        e_t.append(float(relative_translation_error(res.r, val["r"][i])) if ok else 1.0)
    e_r, e_t = np.array(e_r), np.array(e_t)
    return {
        "val_kp_median_px": float(np.median(err)),
        "val_kp_mean_px": float(np.mean(err)),
        "val_pnp_solved": float(np.mean(e_t < 1.0)),
        "val_median_rot_deg": float(np.median(e_r)),
        "val_share_rot_over_90": float(np.mean(e_r > 90)),
        "val_median_t_rel": float(np.median(e_t)),
    }


def _network_config(preset: str = "quick"):
    """The preset's config with the pose network's keypoint head alone."""
    from satpose.config import apply_overrides, load_preset

    return apply_overrides(load_preset(preset), {"model.pose.heads": ["keypoints"]})


def _write_run(run: Path, net, cfg, val: dict, row: dict, best: bool) -> None:
    """The run folder's records; the network as ``pose.safetensors`` when ``best``."""
    import csv

    from satpose.fileio import atomic_write_text
    from satpose.model.weights import save_weights

    fx, fy, cx, cy, w, h = (float(v) for v in val["camera"])
    camera = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": int(w), "height": int(h)}
    record = {"path": "rendered crops", "layout": "speed", "camera": camera | {"dist": [0.0] * 5}}
    atomic_write_text(run / "dataset.json", json_text(record))
    atomic_write_text(run / "config.yaml", cfg.to_yaml())
    if best:
        save_weights(
            run / "pose.safetensors",
            net.state_dict(),
            kind="pose",
            config=cfg.model.pose.model_dump(mode="json"),
        )
    history = run / "history.csv"
    new = not history.is_file()
    with history.open("a", newline="") as f:
        out = csv.DictWriter(f, fieldnames=list(row))
        if new:
            out.writeheader()
        out.writerow(row)


def json_text(d: dict) -> str:
    import json

    return json.dumps(d, indent=2) + "\n"


def train(
    run: Path,
    crops: Path,
    val_dir: Path,
    *,
    steps: int,
    minutes: float | None = None,
    batch: int = 32,
    lr: float = 2e-3,
    warmup: int = 500,
    eval_every: int = 500,
    seed: int = 0,
) -> dict | None:
    """Train (or go on training) ``run`` for ``steps`` steps in all, at most ``minutes``
    of this call; the cosine ends at ``steps``. Returns the last validation row."""
    import torch

    from satpose.model import create_pose_net
    from satpose.training.losses import keypoint_loss

    run = Path(run)
    run.mkdir(parents=True, exist_ok=True)
    cfg = _network_config()
    net = create_pose_net(cfg.model.pose).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(net.parameters(), lr, weight_decay=1e-4)

    def factor(s: int) -> float:  # linear warm-up, then a cosine down to 2 %
        cos = 0.5 * (1 + math.cos(math.pi * min(1.0, s / steps)))
        return min(1.0, (s + 1) / warmup) * (0.02 + 0.98 * cos)

    sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
    step, best, last, elapsed0 = 0, math.inf, None, 0.0
    if (run / "last.pt").is_file():
        st = torch.load(run / "last.pt", weights_only=False)
        net.load_state_dict(st["net"])
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        step, best, elapsed0 = st["step"], st["best"], st["seconds"]
    pool, val = ShardPool(crops), load_val(val_dir)
    s = val["images"].shape[1]
    t0 = time.monotonic()
    losses: list[float] = []
    while step < steps and (minutes is None or time.monotonic() - t0 < 60 * minutes):
        if step % 200 == 0:
            pool.refresh()
        rng = np.random.default_rng([seed, step])
        idx = rng.integers(0, len(pool), batch)
        xb, kb = zip(*(augment_crop(pool.images[i], pool.kp[i], rng) for i in idx), strict=True)
        x = torch.from_numpy(np.stack(xb))[:, None]
        kp = torch.from_numpy(np.stack(kb))
        net.train()
        hm = net(x)["heatmaps"]
        l1, js = keypoint_loss(hm, kp, ((kp >= 0) & (kp <= s - 1)).all(-1), net.heatmap_stride, 4.0)
        opt.zero_grad(set_to_none=True)
        (l1 / (s / 2) + js).backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        sched.step()
        step += 1
        losses.append(l1.item())
        if step % eval_every == 0 or step == steps:
            seconds = elapsed0 + time.monotonic() - t0
            last = {"step": step, "samples": step * batch, "pool": len(pool)}
            last |= {"train_kp_l1_px": float(np.mean(losses)), **score(net, val)}
            last |= {"lr": opt.param_groups[0]["lr"], "time_s": round(seconds, 1)}
            losses = []
            is_best = last["val_kp_median_px"] < best
            best = min(best, last["val_kp_median_px"])
            _write_run(run, net, cfg, val, last, is_best)
            state = {"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict()}
            torch.save(state | {"step": step, "best": best, "seconds": seconds}, run / "tmp.pt")
            os.replace(run / "tmp.pt", run / "last.pt")
            print(json_text(last).replace("\n", " "), flush=True)
    return last


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render training or validation crops into shards")
    r.add_argument("out", type=Path)
    r.add_argument("--n", type=int, required=True)
    r.add_argument("--seed", type=int, required=True)
    r.add_argument("--start", type=int, default=0)
    r.add_argument("--shard", type=int, default=1000)
    t = sub.add_parser("train", help="train (or go on training) a run on the shards")
    t.add_argument("run", type=Path)
    t.add_argument("--crops", type=Path, required=True)
    t.add_argument("--val", type=Path, required=True)
    t.add_argument("--steps", type=int, required=True, help="in all; the cosine ends there")
    t.add_argument("--minutes", type=float, default=None, help="of this call")
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--eval-every", type=int, default=500)
    t.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    if a.cmd == "render":
        for p in render_shards(a.out, seed=a.seed, n=a.n, start=a.start, shard=a.shard):
            print(p, flush=True)
        return 0
    import torch

    torch.set_num_threads(a.threads)
    train(
        a.run,
        a.crops,
        a.val,
        steps=a.steps,
        minutes=a.minutes,
        batch=a.batch,
        lr=a.lr,
        eval_every=a.eval_every,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
