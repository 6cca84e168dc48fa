"""Pre-training the quick preset's pose network on crops rendered directly.

From random weights the keypoint head learns only from very many distinct views
(docs/shipped_models.md): far more than a set of full 960x600 renders that a CPU can
make and decode. So it trains on crops rendered about the true box
(:mod:`satpose.training.crops`, shards that a second process can keep adding while
this one trains), in two phases:

1. ``keypoints``: the backbone and the keypoint head (the pose network with the
   keypoint head alone), :func:`keypoint_loss` as in ``satpose train``, in-plane
   rotations, zoom, shift and photometric jitter;
2. ``transformer``: the paper's dual-channel transformer head added on the frozen
   backbone and keypoint head of phase 1 (``--init``), trained on the same crops with
   ``satpose train``'s pose loss (photometric jitter only: the crop's pose is its
   label), so that the fused estimate has its fallback and its position check.

Each phase writes a run folder (``pose.safetensors``: the best validation so far,
``config.yaml``, ``dataset.json``, ``history.csv``), resumes from its ``last.pt``,
and is shipped with another run's detector (``python -m satpose.zoo.ship RUN NAME
--detector-from DETECTOR_RUN``):

    python -m satpose.training.crop_pretrain render CROPS --n 8000 --seed 11
    python -m satpose.training.crop_pretrain cut DATA CROPS --seed 21   # from a dataset's images
    python -m satpose.training.crop_pretrain render VAL --n 500 --seed 12
    python -m satpose.training.crop_pretrain train KP_RUN --crops CROPS --val VAL --steps 13000
    python -m satpose.training.crop_pretrain train RUN --phase transformer --init KP_RUN \\
        --crops CROPS --val VAL --steps 3000
    python -m satpose.training.crop_pretrain mine CROPS KP_RUN HARD   # hard crops x3
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError
from satpose.training.crops import (
    ShardPool,
    augment_crop,
    cut_shards,
    load_val,
    mine_shards,
    render_shards,
    score,
)

#: each phase: the pose network's heads, and the head it trains on the frozen rest
#: (None: the whole network)
PHASES = {
    "keypoints": (["keypoints"], None),
    "transformer": (["transformer", "keypoints"], "transformer"),
}


def _config(phase: str, size: int):
    """The quick preset with the phase's pose-network heads, for crops of ``size`` px."""
    from satpose.config import apply_overrides, load_preset

    overrides = {"model.pose.heads": PHASES[phase][0], "model.pose.input_size": [size, size]}
    return apply_overrides(load_preset("quick"), overrides)


def _append_row(path: Path, row: dict) -> None:
    """Append ``row`` to a CSV file; a row with new columns rewrites the file with them
    all (the earlier rows' new cells empty)."""
    import csv
    import io

    from satpose.fileio import atomic_write_text

    rows = list(csv.DictReader(path.open())) if path.is_file() else []
    names = list(dict.fromkeys([*(rows[0] if rows else {}), *row]))
    text = io.StringIO()
    out = csv.DictWriter(text, fieldnames=names, lineterminator="\n")
    out.writeheader()
    out.writerows([*rows, row])
    atomic_write_text(path, text.getvalue())


def _write_records(run: Path, cfg, camera: np.ndarray) -> None:
    """The run folder's ``config.yaml`` and ``dataset.json`` (the crops' camera)."""
    import json

    from satpose.fileio import atomic_write_text

    fx, fy, cx, cy, w, h = (float(v) for v in camera)
    cam = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": int(w), "height": int(h)}
    record = {"path": "rendered crops", "layout": "speed", "camera": cam | {"dist": [0.0] * 5}}
    atomic_write_text(run / "dataset.json", json.dumps(record, indent=2) + "\n")
    atomic_write_text(run / "config.yaml", cfg.to_yaml())


def _start_head(net, head: str, source: Path) -> None:
    """Put the ``head`` modules' weights of ``source`` (a run folder) into ``net``: a
    phase 2 started from another run's trained head (SatposeError when it has none or
    they do not fit)."""
    from satpose.model.weights import load_weights

    path = Path(source) / "pose.safetensors"
    prefixes = tuple(m + "." for m in net.HEAD_MODULES[head])
    state = {k: v for k, v in load_weights(path, kind="pose")[0].items() if k.startswith(prefixes)}
    own = {k: v for k, v in net.state_dict().items() if k.startswith(prefixes)}
    if state.keys() != own.keys() or any(state[k].shape != own[k].shape for k in own):
        raise SatposeError(f"{path}: no {head} head that fits this network")
    net.load_state_dict(state, strict=False)  # the head's keys alone, checked above


def _network(phase: str, cfg, init: Path | None, head_from: Path | None = None):
    """The phase's network, its trained parameters, and a function that puts it in
    training mode (the frozen modules of phase 2 keep their BatchNorm statistics);
    ``head_from``: a run whose trained head phase 2 starts from."""
    import torch

    from satpose.model import create_pose_net
    from satpose.model.weights import load_state_dict_checked, load_weights

    net = create_pose_net(cfg.model.pose).to(memory_format=torch.channels_last)
    head = PHASES[phase][1]
    if init is not None:  # any head of the init's the phase lacks (or it lacks) is skipped
        path = Path(init) / "pose.safetensors"
        heads = tuple(m for mods in net.HEAD_MODULES.values() for m in mods)
        load_state_dict_checked(net, load_weights(path, kind="pose")[0], path, optional=heads)
    if head is None:
        return net, list(net.parameters()), net.train
    if init is None:
        raise ValueError(f"phase {phase!r} starts from a keypoint run: give init")
    if head_from is not None:
        _start_head(net, head, head_from)
    trained = [getattr(net, m) for m in net.HEAD_MODULES[head]]
    net.requires_grad_(False)
    for m in trained:
        m.requires_grad_(True)

    def train_mode() -> None:
        net.eval()
        for m in trained:
            m.train()

    params = [p for m in trained for p in m.parameters()]

    return net, params, train_mode


def _loss(phase: str, net, pool: ShardPool, idx: np.ndarray, rng, cfg):
    """The phase's loss on the pool's crops ``idx`` (augmented with ``rng``)."""
    import torch

    from satpose.geometry import Camera
    from satpose.model.pose_param import encode_pose
    from satpose.training.losses import keypoint_loss, pose_loss

    geometric = phase == "keypoints"
    xb, kb = zip(
        *(augment_crop(pool.images[i], pool.kp[i], rng, geometric=geometric) for i in idx),
        strict=True,
    )
    x = torch.from_numpy(np.stack(xb))[:, None]
    out = net(x)
    if geometric:
        kp, s = torch.from_numpy(np.stack(kb)), x.shape[-1]
        valid = ((kp >= 0) & (kp <= s - 1)).all(-1)
        sigma = cfg.model.pose.keypoints.sigma
        l1, js = keypoint_loss(out["heatmaps"], kp, valid, net.heatmap_stride, sigma)
        return l1 / (s / 2) + js, l1.item()
    fx, fy, cx, cy, w, h = pool.camera
    s = x.shape[-1]
    crops = np.c_[pool.crop[idx], np.full((len(idx), 2), s)]
    t, q = encode_pose(pool.q[idx], pool.r[idx], crops, Camera(fx, fy, cx, cy, int(w), int(h)))
    target = {"t": torch.from_numpy(t).float(), "q": torch.from_numpy(q).float()}
    weights = {"t": cfg.loss.t_weight, "q": cfg.loss.q_weight}
    loss = pose_loss(out, target, weights, rotation_kind=cfg.loss.rotation, beta=cfg.loss.beta)
    return loss["total"], loss["total"].item()


def train(
    run: Path,
    crops: Path,
    val_dir: Path,
    *,
    steps: int,
    phase: str = "keypoints",
    init: Path | None = None,
    head_from: Path | None = None,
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

    from satpose.model.weights import save_weights

    run = Path(run)
    pool, val = ShardPool(crops), load_val(val_dir)
    if not len(pool):
        raise SatposeError(f"{crops}: no shard_*.npz (render or cut them first)")
    size = pool.images.shape[1]
    if val["images"].shape[1] != size:
        raise SatposeError(f"{val_dir}: {val['images'].shape[1]} px crops, not {size} like {crops}")
    run.mkdir(parents=True, exist_ok=True)
    cfg = _config(phase, size)
    net, params, train_mode = _network(phase, cfg, init, head_from)
    opt = torch.optim.AdamW(params, lr, weight_decay=1e-4)

    def factor(s: int) -> float:  # linear warm-up, then a cosine down to 2 %
        cos = 0.5 * (1 + math.cos(math.pi * min(1.0, s / steps)))
        return min(1.0, (s + 1) / warmup) * (0.02 + 0.98 * cos)

    sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
    step, best, last, elapsed0 = 0, math.inf, None, 0.0
    if (run / "last.pt").is_file():
        st = torch.load(run / "last.pt", weights_only=True)  # tensors and numbers only
        net.load_state_dict(st["net"])
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        step, best, elapsed0 = st["step"], st["best"], st["seconds"]
    _write_records(run, cfg, val["camera"])
    key = "val_kp_median_px" if phase == "keypoints" else "val_transformer_median_t_rel"
    t0, losses = time.monotonic(), []
    while step < steps and (minutes is None or time.monotonic() - t0 < 60 * minutes):
        if step % 200 == 0:
            pool.refresh()
        rng = np.random.default_rng([seed, step])
        train_mode()
        loss, shown = _loss(phase, net, pool, rng.integers(0, len(pool), batch), rng, cfg)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 5.0)
        opt.step()
        sched.step()
        step += 1
        losses.append(shown)
        if step % eval_every == 0 or step == steps:
            seconds = elapsed0 + time.monotonic() - t0
            last = {"step": step, "samples": step * batch, "pool": len(pool)}
            last |= {"train_loss": float(np.mean(losses)), **score(net, val)}
            last |= {"lr": opt.param_groups[0]["lr"], "time_s": round(seconds, 1)}
            losses = []
            if last[key] < best:
                best = last[key]
                config = cfg.model.pose.model_dump(mode="json")
                save_weights(run / "pose.safetensors", net.state_dict(), kind="pose", config=config)
            _append_row(run / "history.csv", last)
            state = {"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict()}
            torch.save(state | {"step": step, "best": best, "seconds": seconds}, run / "tmp.pt")
            os.replace(run / "tmp.pt", run / "last.pt")
            shown = (f"{k} {v}" if isinstance(v, int) else f"{k} {v:.4g}" for k, v in last.items())
            print(" ".join(shown), flush=True)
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
    r.add_argument("--crop", type=int, default=128, help="crop side in pixels")
    c = sub.add_parser("cut", help="cut crops from a SPEED-layout dataset's images into shards")
    c.add_argument("data", type=Path)
    c.add_argument("out", type=Path)
    c.add_argument("--seed", type=int, required=True, help="of the jitter; names the shards")
    c.add_argument("--split", default="train")
    c.add_argument("--limit", type=int, default=None, help="the split's first N images only")
    c.add_argument("--shard", type=int, default=1000)
    c.add_argument("--crop", type=int, default=128, help="crop side in pixels")
    m = sub.add_parser("mine", help="a pool of the shards and more copies of their hard crops")
    m.add_argument("crops", type=Path)
    m.add_argument("run", type=Path, help="the keypoint run that tells hard crops")
    m.add_argument("out", type=Path)
    m.add_argument("--copies", type=int, default=2, help="more copies of each hard crop")
    m.add_argument("--max-px", type=float, default=4.0, help="a good keypoint's error")
    m.add_argument("--min-good", type=int, default=6, help="fewer good keypoints: hard")
    m.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    t = sub.add_parser("train", help="train (or go on training) a run on the shards")
    t.add_argument("run", type=Path)
    t.add_argument("--crops", type=Path, required=True)
    t.add_argument("--val", type=Path, required=True)
    t.add_argument("--steps", type=int, required=True, help="in all; the cosine ends there")
    t.add_argument("--phase", choices=sorted(PHASES), default="keypoints")
    t.add_argument(
        "--init",
        type=Path,
        help="a run to start from (phase transformer: the keypoint run, required; phase "
        "keypoints: a fine-tune, e.g. at another crop size)",
    )
    t.add_argument(
        "--head-from",
        type=Path,
        help="phase transformer: start its head from this run's (default: --init's, if any)",
    )
    t.add_argument("--minutes", type=float, default=None, help="of this call")
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=2e-3)
    t.add_argument("--eval-every", type=int, default=500)
    t.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    a = ap.parse_args(argv)
    if a.cmd in ("render", "cut"):
        t0 = time.monotonic()

        def shown(path: Path) -> None:
            print(f"{path} ({time.monotonic() - t0:.0f} s)", flush=True)

        kw = dict(seed=a.seed, shard=a.shard, crop=a.crop, on_shard=shown)
        if a.cmd == "render":
            render_shards(a.out, n=a.n, start=a.start, **kw)
        else:
            cut_shards(a.data, a.out, split=a.split, limit=a.limit, **kw)
        return 0
    import torch

    torch.set_num_threads(a.threads)
    if a.cmd == "mine":
        kw = dict(copies=a.copies, max_px=a.max_px, min_good=a.min_good, on_shard=print)
        n, hard = mine_shards(a.crops, a.run, a.out, **kw)
        print(f"{hard} of {n} crops hard ({hard / max(n, 1):.1%}), {a.copies} more copies each")
        return 0
    kw = dict(steps=a.steps, phase=a.phase, init=a.init, minutes=a.minutes, batch=a.batch)
    kw["head_from"] = a.head_from
    train(a.run, a.crops, a.val, lr=a.lr, eval_every=a.eval_every, **kw)
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except SatposeError as e:  # bad input: one line, no traceback
        raise SystemExit(f"error: {e}") from None
