"""The training loop: detector and pose network trained jointly, one AdamW.

Each batch carries, per image, the downscaled whole image with its true box (for
the detector) and a crop about the jittered true box with its pose targets (for
the pose network); the loss is ``pose_loss + loss.detector_weight *
detector_loss``. One loop rather than two phases: the pose network never sees
the detector's output while training (jittered true boxes stand in for it), so
the two learn independently and one pass over the data trains both.

Exactness: data order comes from :class:`ResumableSampler` (seed, epoch), sample
randomness from ``(seed, epoch, index)``, dropout from torch's RNG, which is saved
and restored with everything else, so a run killed and resumed from
``checkpoints/last.ckpt`` ends with the same weights as one never interrupted.

A batch whose loss (or gradient norm) is NaN/Inf is skipped on every rank and
counted (its BatchNorm statistics updates are undone too); more than
``optim.max_nonfinite`` of them end the run with :class:`TrainingDiverged`. Weights
are checked to be finite before every write.
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from satpose.config import TrainConfig, load_config
from satpose.data.layout import Dataset
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text
from satpose.model import weights
from satpose.training import checkpoint as ckpt
from satpose.training.distributed import (
    DistInfo,
    ResumableSampler,
    all_reduce_sum,
    barrier,
    broadcast_flag,
    has_unused_parameters,
    init_distributed,
    sync_buffers,
)

CKPT_NAME = "checkpoints/last.ckpt"
HISTORY_COLUMNS = (
    "epoch",
    "step",
    "lr",
    "loss",
    "pose_loss",
    "detector_loss",
    "nonfinite_skipped",
    "val_speed_score",
    "val_speedplus_score",
    "val_mean_iou",
    "val_mean_iou_coarse",
    "val_median_rot_deg",
    "val_median_t_rel",
    "val_mean_t_m",
    "time_s",
)


class TrainingDiverged(SatposeError):
    """Too many batches with a non-finite loss, or non-finite weights."""


@dataclass
class TrainResult:
    """What a finished (or time-capped) run reached."""

    best_score: float
    best_epoch: int
    history: list[dict[str, Any]]
    run_dir: Path
    steps: int = 0
    nonfinite_skipped: int = 0
    finished: bool = True
    stopped_by: str = ""  # "", "minutes" or "max_steps"
    models: dict[str, torch.nn.Module] = field(default_factory=dict, repr=False)  # final


def resolve_device(name: str) -> torch.device:
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise SatposeError("device 'cuda' requested but CUDA is not available")
        return torch.device("cuda")
    return torch.device("cpu")


# --------------------------------------------------------------------------- data


def _validation_name(ds: Dataset) -> str | None:
    for n in ds.split_names():
        if n.split("/")[-1] in ("validation", "val"):
            return n
    return None


def select_splits(ds: Dataset, cfg: TrainConfig) -> tuple[list, list, Any, Any, str, str]:
    """Training and validation labels (and their splits), deterministic in the seed.

    Without a validation split, ``data.val_fraction`` of the training split is held
    out. ``data.max_train_images`` / ``max_val_images`` cap the sizes.
    """
    d = cfg.data
    train_split = ds.split(d.train_split)
    train = [lb for lb in train_split.labels if lb.has_pose]
    rng = np.random.default_rng([cfg.seed, 1234])
    val_name = d.val_split or _validation_name(ds)
    if val_name is not None:
        val_split = ds.split(val_name)
        val = [lb for lb in val_split.labels if lb.has_pose]
    else:
        order = rng.permutation(len(train))
        n_val = max(1, int(round(d.val_fraction * len(train))))
        if len(train) - n_val < 1:
            raise SatposeError(f"{ds.root}: too few labelled images to hold out a validation set")
        val = [train[i] for i in sorted(order[:n_val])]
        train = [train[i] for i in sorted(order[n_val:])]
        val_split, val_name = train_split, f"{train_split.name} (held out)"
    if d.max_train_images is not None and len(train) > d.max_train_images:
        keep = np.sort(rng.permutation(len(train))[: d.max_train_images])
        train = [train[i] for i in keep]
    if d.max_val_images is not None and len(val) > d.max_val_images:
        val = val[: d.max_val_images]
    if not train or not val:
        raise SatposeError(f"{ds.root}: no labelled images in the training or validation split")
    return train, val, train_split, val_split, train_split.name, val_name


def build_matcher(ds: Dataset, name: str | None, n: int = 64):
    """A :class:`HistogramMatcher` to the images of split ``name`` (or a folder)."""
    if not name:
        return None
    from satpose.data.images import list_images, read_gray
    from satpose.data.preprocess import HistogramMatcher

    if Path(name).is_dir():
        paths = list_images([Path(name)])[:n]
    else:
        sp = ds.split(name)
        paths = [sp.image_path(lb) for lb in sp.labels[:n]]
    return HistogramMatcher.from_images(read_gray(p) for p in paths)


# --------------------------------------------------------------------------- optimisation


def make_optimizer(params_groups, cfg: TrainConfig) -> torch.optim.Optimizer:
    """AdamW; no weight decay on biases and normalisation weights (1-D tensors)."""
    decay, no_decay = [], []
    for p in params_groups:
        if p.requires_grad:
            (no_decay if p.ndim <= 1 else decay).append(p)
    o = cfg.optim
    return torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": o.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=o.lr,
        betas=tuple(o.betas),
    )


class WarmupCosine:
    """Learning-rate factor: linear warm-up, then cosine to ``min_lr_ratio`` (or flat).

    Its attributes are saved with the scheduler's state (LambdaLR keeps a callable
    object's ``__dict__``), so a refitted schedule resumes as it was."""

    def __init__(self, total_steps: int, warmup_fraction: float, min_ratio: float, kind: str):
        self.total = max(1, int(total_steps))
        self.warmup = int(round(warmup_fraction * self.total))
        self.min_ratio = float(min_ratio)
        self.kind = kind

    def refit(self, total_steps: int) -> None:
        """End the schedule at ``total_steps`` instead (warm-up kept, at most a quarter)."""
        self.total = max(1, int(total_steps))
        self.warmup = min(self.warmup, self.total // 4)

    def __call__(self, step: int) -> float:
        if self.warmup and step < self.warmup:
            return (step + 1) / self.warmup
        if self.kind == "constant":
            return 1.0
        p = min(1.0, (step - self.warmup) / max(1, self.total - self.warmup))
        return self.min_ratio + (1.0 - self.min_ratio) * 0.5 * (1.0 + math.cos(math.pi * p))


# --------------------------------------------------------------------------- run folder


def _config_core(cfg: TrainConfig) -> dict:
    """The config without the runtime section (which may change on resume)."""
    d = cfg.to_dict()
    d.pop("runtime", None)
    return d


def prepare_run_dir(out: Path, cfg: TrainConfig, *, resume: bool, overwrite: bool) -> bool:
    """Check ``out`` for a previous run; returns True when training resumes from it."""
    out = Path(out)
    last = out / CKPT_NAME
    cfg_file = out / "config.yaml"
    if not out.exists() or not any(out.iterdir()):
        return False
    if not cfg_file.is_file():
        raise SatposeError(f"{out}: folder exists and is not a satpose run (use another --out)")
    if overwrite:
        clear_run(out)
        return False
    if not resume:
        raise SatposeError(f"{out}: a run already exists here (use --resume or --overwrite)")
    old = load_config(cfg_file)
    if _config_core(old) != _config_core(cfg):
        raise SatposeError(
            f"{out}: the run there has a different config (use --overwrite or another --out)"
        )
    if not last.is_file():
        return False
    state = ckpt.load_state(last)
    if state.get("finished"):
        raise SatposeError(f"{out}: this run has finished (use --overwrite to train it again)")
    return True


#: What a run writes (and ``--overwrite`` removes); nothing else in the folder is touched.
RUN_OUTPUTS = (
    CKPT_NAME,
    "pose.safetensors",
    "detector.safetensors",
    "history.csv",
    "train_histogram.json",
    "tb",
    "eval",
)


def clear_run(out: Path) -> None:
    """Remove a previous run's outputs from ``out`` (``--overwrite``)."""
    import shutil

    for name in RUN_OUTPUTS:
        p = Path(out) / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()


def write_history(path: Path, history: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(HISTORY_COLUMNS)
    for row in history:
        w.writerow(["" if row.get(c) is None else row.get(c) for c in HISTORY_COLUMNS])
    atomic_write_text(path, buf.getvalue())


def _finite_module(m: torch.nn.Module) -> bool:
    return all(torch.isfinite(p).all() for p in m.state_dict().values() if p.is_floating_point())


# --------------------------------------------------------------------------- validation


def validate(detector, pose_net, val_labels, val_split, camera, cfg, device, matcher=None):
    """Per-image metrics of the detector + crop + pose pipeline on ``val_labels``.

    Uses the detector's boxes (as at inference) and returns
    ``(summary, per_image_rows)`` in the :mod:`satpose.metrics` layouts; the
    summary also holds ``mean_iou_coarse``, the mean IoU of the detector's first
    (downscaled whole-image) pass alone, to judge its refinement passes.
    """
    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.inference.predict import infer_batch
    from satpose.metrics import bbox_iou, per_image_table, summarize

    detector.eval()
    pose_net.eval()
    qs, rs, boxes, coarse, gt_boxes = [], [], [], [], []
    bs = cfg.data.batch_size
    try:
        for s in range(0, len(val_labels), bs):
            chunk = val_labels[s : s + bs]
            imgs = [read_gray(val_split.image_path(lb)) for lb in chunk]
            res = infer_batch(
                detector,
                pose_net,
                imgs,
                camera,
                cfg,
                device,
                matcher=matcher,
                amp=cfg.runtime.amp,
            )
            qs.append(res["q"])
            rs.append(res["r"])
            boxes.append(res["box"])
            coarse.append(res["box_coarse"])
            for lb, im in zip(chunk, imgs, strict=True):
                gt_boxes.append(label_box_at(lb, camera, (im.shape[1], im.shape[0])))
    finally:
        detector.train()
        pose_net.train()
    rows = per_image_table(
        [lb.filename for lb in val_labels],
        np.concatenate(qs),
        np.concatenate(rs),
        np.stack([lb.q for lb in val_labels]),
        np.stack([lb.r for lb in val_labels]),
        np.concatenate(boxes),
        np.stack(gt_boxes),
    )
    summ = summarize(rows)
    iou0 = bbox_iou(np.concatenate(coarse), np.stack(gt_boxes))
    summ["mean_iou_coarse"] = float(np.nanmean(iou0)) if np.isfinite(iou0).any() else None
    return summ, rows


# --------------------------------------------------------------------------- training


def _loss(pose_net, detector, batch, cfg, device, amp_dtype):
    from satpose.training.losses import detector_loss, pose_loss

    dev_type = device.type
    with torch.autocast(dev_type, dtype=amp_dtype, enabled=amp_dtype is not None):
        pred = pose_net(batch["crop_image"].to(device, non_blocking=True))
        nbox = detector(batch["det_image"].to(device, non_blocking=True))
    lc = cfg.loss
    target = {"t": batch["t"].to(device), "q": batch["q"].to(device)}
    weights = {"t": lc.t_weight, "q": lc.q_weight}
    lp = pose_loss(pred, target, weights, rotation_kind=lc.rotation, beta=lc.beta)["total"]
    ld = detector_loss(nbox.float(), batch["det_box"].to(device))
    return lp + lc.detector_weight * ld, lp.detach(), ld.detach()


def train_run(
    data: Path,
    out: Path,
    cfg: TrainConfig,
    *,
    minutes: float | None = None,
    resume: bool = True,
    overwrite: bool = False,
    progress: bool = True,
    loss_hook=None,
) -> TrainResult:
    """Train detector + pose network on dataset ``data`` into run folder ``out``.

    ``loss_hook(step, loss) -> loss`` (tests only) may replace a batch's loss.
    """
    from torch.utils.data import DataLoader

    from satpose.inference.predict import camera_to_dict
    from satpose.model.registry import create_detector, create_pose_net
    from satpose.training.torch_data import PoseTrainDataset

    t_start = time.monotonic()
    out = Path(out)
    device = resolve_device(cfg.runtime.device)
    info: DistInfo = init_distributed(device.type)
    if info.enabled and device.type == "cuda":
        device = torch.device("cuda", info.local_rank)
    if cfg.runtime.threads:
        torch.set_num_threads(cfg.runtime.threads)
    minutes = minutes if minutes is not None else cfg.runtime.minutes

    data = Path(data)
    ds = Dataset.open(data)
    camera = ds.camera
    train_labels, val_labels, train_split, val_split, train_name, val_name = select_splits(ds, cfg)
    resuming = False
    if info.is_main:
        resuming = prepare_run_dir(out, cfg, resume=resume, overwrite=overwrite)
    resuming = broadcast_flag(resuming, info)
    barrier(info)

    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    import random

    random.seed(cfg.seed)

    matcher = build_matcher(ds, cfg.data.hist_match_target)
    train_ds = PoseTrainDataset(
        train_labels,
        train_split.image_path,
        camera,
        cfg,
        seed=cfg.seed,
        matcher=matcher,
        mask_path=train_split.mask_path,
    )
    bs = cfg.data.batch_size
    if len(train_ds) < bs * info.world_size:
        raise SatposeError(
            f"{data}: {len(train_ds)} training images, fewer than one batch of {bs} per process"
        )
    sampler = ResumableSampler(train_ds, info=info, seed=cfg.seed, batch_size=bs)
    n_batches = sampler.batches_per_epoch()
    total_steps = n_batches * cfg.optim.epochs

    detector = create_detector(cfg.model.detector).to(device)
    pose_net = create_pose_net(cfg.model.pose).to(device)
    pose_params, det_params = list(pose_net.parameters()), list(detector.parameters())
    params = pose_params + det_params
    buffers = [*pose_net.buffers(), *detector.buffers()]
    optimizer = make_optimizer(params, cfg)
    o = cfg.optim
    sched = torch.optim.lr_scheduler.LambdaLR(
        optimizer, WarmupCosine(total_steps, o.warmup_fraction, o.min_lr_ratio, o.schedule)
    )
    use_amp = cfg.runtime.amp and device.type == "cuda"
    amp_dtype = torch.float16 if use_amp else None
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)

    epoch, batch_in_epoch, step, skipped = 0, 0, 0, 0
    end_step = total_steps  # lowered once by runtime.fit_to_minutes
    fitted = False
    best_score, best_epoch, history = math.inf, -1, []
    if resuming:
        state = ckpt.load_state(out / CKPT_NAME)
        try:
            pose_net.load_state_dict(state["pose"])
            detector.load_state_dict(state["detector"])
            optimizer.load_state_dict(state["optimizer"])
            sched.load_state_dict(state["scheduler"])
            scaler.load_state_dict(state["scaler"])
        except (KeyError, RuntimeError, ValueError) as e:
            raise SatposeError(f"{out / CKPT_NAME}: does not fit this config ({e})") from None
        epoch, batch_in_epoch, step = state["epoch"], state["batch_in_epoch"], state["step"]
        skipped = state["nonfinite_skipped"]
        best_score, best_epoch = state["best_score"], state["best_epoch"]
        history = list(state["history"])
        end_step, fitted = state["end_step"], state["fitted"]
        ckpt.set_rng_state(state["rng"])
        if state.get("world_size", 1) != info.world_size:
            raise SatposeError(
                f"{out / CKPT_NAME}: saved with {state.get('world_size')} processes, "
                f"resumed with {info.world_size} (the data order would differ)"
            )

    det_m, pose_m = detector, pose_net  # the plain modules (for saving / validation)
    if info.enabled:
        from torch.nn.parallel import DistributedDataParallel as DDP

        ids = [device.index] if device.type == "cuda" else None
        pose_net = DDP(
            pose_net,
            device_ids=ids,
            find_unused_parameters=has_unused_parameters(pose_m, cfg.model.pose.input_size),
        )
        detector = DDP(
            detector,
            device_ids=ids,
            find_unused_parameters=has_unused_parameters(det_m, cfg.model.detector.input_size),
        )

    writer = None
    if info.is_main:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yaml", cfg.to_yaml())
        record = {
            "path": str(data.resolve()),
            "layout": ds.layout,
            "camera": camera_to_dict(camera),
            "train_split": train_name,
            "val_split": val_name,
            "n_train": len(train_labels),
            "n_val": len(val_labels),
            "hist_match_target": cfg.data.hist_match_target,
        }
        atomic_write_text(out / "dataset.json", json.dumps(record, indent=2) + "\n")
        from satpose.data.images import read_gray

        train_hist = build_train_histogram(
            [train_split.image_path(lb) for lb in train_labels[:64]], read_gray
        )
        atomic_write_text(out / "train_histogram.json", json.dumps(train_hist) + "\n")
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(out / "tb"), purge_step=step if resuming else None)

    def state_dict(finished: bool) -> dict[str, Any]:
        for m, name in ((pose_m, "pose"), (det_m, "detector")):
            if not _finite_module(m):
                raise TrainingDiverged(f"{out}: {name} weights are not finite; not saved")
        return {
            "pose": pose_m.state_dict(),
            "detector": det_m.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": sched.state_dict(),
            "scaler": scaler.state_dict(),
            "epoch": epoch,
            "batch_in_epoch": batch_in_epoch,
            "step": step,
            "nonfinite_skipped": skipped,
            "best_score": best_score,
            "best_epoch": best_epoch,
            "history": history,
            "rng": ckpt.rng_state(),
            "world_size": info.world_size,
            "finished": finished,
            "end_step": end_step,
            "fitted": fitted,
        }

    def save(finished: bool = False) -> None:
        st = state_dict(finished)  # every rank checks finiteness
        if info.is_main:
            ckpt.save_state(out / CKPT_NAME, st)

    def save_best() -> None:
        if info.is_main:
            weights.save_weights(
                out / "pose.safetensors",
                pose_m.state_dict(),
                kind="pose",
                config=cfg.model.pose.model_dump(mode="json"),
            )
            weights.save_weights(
                out / "detector.safetensors",
                det_m.state_dict(),
                kind="detector",
                config=cfg.model.detector.model_dump(mode="json"),
            )

    def run_validation(ep: int, sums: torch.Tensor, n_seen: float) -> dict[str, Any]:
        nonlocal best_score, best_epoch
        sync_buffers(pose_m, info)  # BatchNorm statistics: rank 0's everywhere
        sync_buffers(det_m, info)
        t_val = time.monotonic()
        summ, _ = validate(det_m, pose_m, val_labels, val_split, camera, cfg, device)
        if fitter is not None:
            fitter.add_validation(time.monotonic() - t_val)
        score = summ["speed_score"]
        if score is not None and math.isfinite(score) and score < best_score:
            best_score, best_epoch = float(score), ep
            save_best()
        t2 = summ["table2"]
        row = {
            "epoch": ep,
            "step": step,
            "lr": optimizer.param_groups[0]["lr"],
            "loss": float(sums[0] / max(n_seen, 1)),
            "pose_loss": float(sums[1] / max(n_seen, 1)),
            "detector_loss": float(sums[2] / max(n_seen, 1)),
            "nonfinite_skipped": skipped,
            "val_speed_score": score,
            "val_speedplus_score": summ["speedplus_score"],
            "val_mean_iou": t2["mean_iou"],
            "val_mean_iou_coarse": summ["mean_iou_coarse"],
            "val_median_rot_deg": t2["median_rot_deg"],
            "val_median_t_rel": summ["median_t_rel"],
            "val_mean_t_m": t2["mean_t_m"],
            "time_s": round(time.monotonic() - t_start, 1),
        }
        history.append(row)
        if info.is_main:
            write_history(out / "history.csv", history)
            if writer is not None:
                for k in HISTORY_COLUMNS[3:-1]:
                    v = row[k]
                    if v is not None and k != "nonfinite_skipped":
                        writer.add_scalar(f"val/{k}" if k.startswith("val_") else k, v, step)
                writer.flush()
        return row

    from tqdm.auto import tqdm

    stopped_by = ""
    done = False
    fitter = None
    if cfg.runtime.fit_to_minutes and minutes is not None:
        fitter = BudgetFitter(minutes, t_start, total_steps, n_batches)
    lr_factor = sched.lr_lambdas[0]
    last_row: dict[str, Any] = history[-1] if history else {}
    try:
        while epoch < o.epochs:
            sampler.set_position(epoch, batch_in_epoch)
            train_ds.set_epoch(epoch)
            loader = DataLoader(
                train_ds,
                batch_size=bs,
                sampler=sampler,
                num_workers=cfg.data.workers,
                pin_memory=device.type == "cuda",
                drop_last=True,
                persistent_workers=False,
                # its own generator: the loader draws a base seed per iterator, which
                # would otherwise shift the global RNG (dropout) on every resume
                generator=torch.Generator().manual_seed(cfg.seed * 1000 + epoch),
            )
            sums = torch.zeros(3, dtype=torch.float64)
            n_seen = 0.0
            bar = tqdm(
                loader,
                total=n_batches,
                initial=batch_in_epoch,
                desc=f"epoch {epoch + 1}/{o.epochs}",
                disable=not (progress and info.is_main),
                leave=False,
                dynamic_ncols=True,
            )
            t_prev = time.monotonic()
            for batch in bar:
                # the forward pass updates BatchNorm statistics; a skipped batch must not
                saved_buffers = [b.detach().clone() for b in buffers]
                loss, lp, ld = _loss(pose_net, detector, batch, cfg, device, amp_dtype)
                if loss_hook is not None:
                    loss = loss_hook(step, loss)
                bad = torch.tensor([0.0 if torch.isfinite(loss).item() else 1.0])
                if all_reduce_sum(bad, info).item() == 0:
                    optimizer.zero_grad(set_to_none=True)
                    scaler.scale(loss).backward()
                    scaler.unscale_(optimizer)
                    # each network clipped on its own: the detector's larger gradients
                    # must not scale down the pose network's
                    clip = o.grad_clip or float("inf")
                    gnorm = sum(
                        torch.nn.utils.clip_grad_norm_(g, clip) for g in (pose_params, det_params)
                    )
                    if not use_amp:  # with AMP the scaler skips inf/NaN gradients itself
                        g_bad = torch.tensor([0.0 if torch.isfinite(gnorm).item() else 1.0])
                        bad = all_reduce_sum(g_bad, info)
                    if bad.item() == 0:
                        scaler.step(optimizer)
                        scaler.update()
                        sums += torch.tensor([loss.item(), lp.item(), ld.item()], dtype=sums.dtype)
                        n_seen += 1
                    optimizer.zero_grad(set_to_none=True)
                if bad.item() != 0:
                    with torch.no_grad():
                        for b, v in zip(buffers, saved_buffers, strict=True):
                            b.copy_(v)
                    skipped += 1
                    optimizer.zero_grad(set_to_none=True)
                    if writer is not None:
                        writer.add_scalar("train/nonfinite_skipped", skipped, step)
                    if skipped > o.max_nonfinite:
                        raise TrainingDiverged(
                            f"{out}: {skipped} batches with non-finite loss or gradients "
                            f"(more than optim.max_nonfinite = {o.max_nonfinite}); "
                            "lower optim.lr or check the data"
                        )
                sched.step()
                step += 1
                batch_in_epoch += 1
                if writer is not None and step % cfg.runtime.log_every == 0 and n_seen:
                    writer.add_scalar("train/loss", float(sums[0] / n_seen), step)
                    writer.add_scalar("train/pose_loss", float(sums[1] / n_seen), step)
                    writer.add_scalar("train/detector_loss", float(sums[2] / n_seen), step)
                    writer.add_scalar("train/lr", optimizer.param_groups[0]["lr"], step)
                if n_seen:
                    post = {"loss": f"{float(sums[0] / n_seen):.4f}"}
                    if last_row.get("val_speed_score") is not None:
                        post["val"] = f"{last_row['val_speed_score']:.4f}"
                    bar.set_postfix(post, refresh=False)
                time_up = minutes is not None and time.monotonic() - t_start > 60.0 * minutes
                time_up = broadcast_flag(time_up, info)
                max_up = cfg.runtime.max_steps is not None and step >= cfg.runtime.max_steps
                if fitter is not None:
                    now = time.monotonic()
                    fitter.add_step(now - t_prev, step)
                    t_prev = now
                    if fitter.due():
                        new_end = fitter.end_step(step, info)
                        if new_end != end_step:
                            end_step, fitted = new_end, True
                            lr_factor.refit(end_step)
                if step >= end_step:
                    done = True
                    break
                if time_up or max_up:
                    stopped_by = "minutes" if time_up else "max_steps"
                    break
                if step % cfg.runtime.checkpoint_every == 0:
                    save()
            bar.close()
            if done:
                if batch_in_epoch < n_batches:  # the fitted schedule ended mid-epoch
                    last_row = run_validation(epoch, sums, n_seen)
                    epoch, batch_in_epoch = o.epochs, 0
                else:
                    epoch, batch_in_epoch = o.epochs, 0
                    last_row = run_validation(o.epochs - 1, sums, n_seen)
                save(finished=True)
                break
            if stopped_by:
                if stopped_by == "minutes" and batch_in_epoch < n_batches:
                    last_row = run_validation(epoch, sums, n_seen)
                save()
                break
            ep_done = epoch
            epoch += 1
            batch_in_epoch = 0
            if (ep_done + 1) % cfg.runtime.val_every == 0 or epoch >= o.epochs:
                last_row = run_validation(ep_done, sums, n_seen)
            save(finished=epoch >= o.epochs)
    finally:
        if writer is not None:
            writer.close()
    sync_buffers(pose_m, info)
    sync_buffers(det_m, info)
    barrier(info)
    return TrainResult(
        best_score=best_score,
        best_epoch=best_epoch,
        history=history,
        run_dir=out,
        steps=step,
        nonfinite_skipped=skipped,
        finished=epoch >= o.epochs,
        stopped_by=stopped_by,
        models={"pose": pose_m, "detector": det_m},
    )


class BudgetFitter:
    """``runtime.fit_to_minutes``: the step at which the schedule must end for the run to
    finish within ``minutes``, re-estimated every ``every`` steps from the measured time
    per training step and of the last validation. Rank 0 decides for every rank."""

    def __init__(self, minutes: float, t_start: float, max_end: int, n_batches: int) -> None:
        self.budget = 60.0 * minutes * (1.0 - self.RESERVE)
        self.t_start, self.max_end, self.n_batches = t_start, max_end, n_batches
        self.train_s, self.timed, self.val_s = 0.0, 0, 0.0

    RESERVE = 0.05  # of the budget, for the final checkpoint and slack
    WARM = 3  # first steps not timed (worker start-up, allocations)
    FIRST, EVERY = 12, 25  # first fit after 12 timed steps, then every 25 steps

    def add_step(self, seconds: float, step: int) -> None:
        if step > self.WARM:
            self.train_s += seconds
            self.timed += 1

    def add_validation(self, seconds: float) -> None:
        self.val_s = seconds

    def due(self) -> bool:
        return self.timed >= self.FIRST and (self.timed - self.FIRST) % self.EVERY == 0

    def end_step(self, step: int, info: DistInfo) -> int:
        per = self.train_s / max(1, self.timed)
        left = self.budget - (time.monotonic() - self.t_start)
        guess = step + left / per
        n_val = int(guess // self.n_batches) - step // self.n_batches + 1
        left -= n_val * self.val_s
        new = int(min(self.max_end, max(step + 1, step + left / per)))
        t = all_reduce_sum(torch.tensor([float(new) if info.is_main else 0.0]), info)
        return int(t.item())


def build_train_histogram(paths: list[Path], read) -> dict:
    """Mean CDF of a sample of training images (``evaluate --hist-match`` maps test
    images onto it)."""
    from satpose.data.preprocess import HistogramMatcher

    return HistogramMatcher.from_images(read(p) for p in paths).to_dict()
