"""What a run trains: the two networks with their optimiser, scheduler and gradient
scaler, and one optimisation step on a batch.

A batch whose loss (or, without AMP, gradient norm) is NaN/Inf on any rank is
skipped on every rank: no optimiser step, and the BatchNorm statistics its forward
pass updated are put back.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from satpose.config import TrainConfig
from satpose.errors import SatposeError
from satpose.model import create_detector, create_pose_net, weights
from satpose.model.backbone import memory_format
from satpose.training.distributed import (
    DistInfo,
    all_reduce_sum,
    has_unused_parameters,
    sync_buffers,
)
from satpose.training.losses import joint_loss
from satpose.training.schedule import WarmupCosine, make_optimizer, make_scheduler

LossHook = Callable[[int, torch.Tensor], torch.Tensor]


class TrainingDiverged(SatposeError):
    """Too many batches with a non-finite loss, or non-finite weights."""


def trains_pose(cfg: TrainConfig, step: int) -> bool:
    """Whether step ``step`` trains the pose network (every ``optim.pose_every``-th
    step; never with 0)."""
    every = cfg.optim.pose_every
    return bool(every) and step % every == 0


def _freeze(pose, detector, parts: Sequence[str], train_detector: bool) -> tuple:
    """Turn off the gradients of the ``parts`` a run keeps as they are (``optim.freeze``:
    the pose network's ``backbone`` (all but its heads), a head by name, the
    ``detector``) and of the detector when the data does not train it. Returns the
    frozen modules."""
    heads = getattr(pose, "HEAD_MODULES", {})
    frozen: list[torch.nn.Module] = []
    for part in parts:
        if part == "backbone":
            frozen += _backbone_modules(pose)
        elif part != "detector":
            if not all(hasattr(pose, m) for m in heads.get(part, ("?",))):
                raise SatposeError(f"optim.freeze: the pose network has no {part} head")
            frozen += [getattr(pose, m) for m in heads[part]]
    if "detector" in parts or not train_detector:
        frozen.append(detector)
    for m in frozen:
        m.requires_grad_(False)
    return tuple(frozen)


def _backbone_modules(pose) -> list[torch.nn.Module]:
    """The pose network's modules outside its heads (its ``HEAD_MODULES``): what
    ``optim.freeze: [backbone]`` keeps and ``optim.backbone_lr`` trains."""
    heads = getattr(pose, "HEAD_MODULES", {})
    in_heads = {m for mods in heads.values() for m in mods}
    return [m for name, m in pose.named_children() if name not in in_heads]


def _finite_module(m: torch.nn.Module) -> bool:
    return all(torch.isfinite(p).all() for p in m.state_dict().values() if p.is_floating_point())


def _any_rank(flag: bool, info: DistInfo) -> bool:
    """Whether ``flag`` holds on at least one rank (the same answer on every rank)."""
    return all_reduce_sum(torch.tensor([1.0 if flag else 0.0]), info).item() != 0


#: The keypoint head's layer with one output channel per keypoint.
KEYPOINT_OUT = "keypoint_head.out."


def keypoint_count_note(module: torch.nn.Module, state: dict[str, torch.Tensor]) -> str | None:
    """Where ``state`` (weights to start from) has another number of keypoint heatmaps
    than ``module``: replaces, in place, the tensors of the head's last layer by
    ``module``'s own (random) ones and returns the line that says so; else None."""
    own = module.state_dict()
    key = KEYPOINT_OUT + "weight"
    if key not in own or key not in state or own[key].shape == state[key].shape:
        return None
    before, after = int(state[key].shape[0]), int(own[key].shape[0])
    for k in [k for k in state if k.startswith(KEYPOINT_OUT)]:
        state[k] = own[k]
    return f"keypoint head re-initialised: {before} -> {after} keypoints"


@dataclass
class Networks:
    """The detector and pose network (plain modules: saved and validated), the modules
    a step runs (DistributedDataParallel wrappers under torchrun, else the same),
    and their optimiser, scheduler and scaler."""

    pose: torch.nn.Module
    detector: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LambdaLR
    scaler: torch.amp.GradScaler
    amp_dtype: torch.dtype | None  # float16 autocast (CUDA with runtime.amp), else None
    pose_step: torch.nn.Module
    detector_step: torch.nn.Module
    frozen: tuple[torch.nn.Module, ...] = ()  # kept in eval mode, no gradients
    train_detector: bool = True
    random_heads: tuple[str, ...] = ()  # heads a fine-tune's weights lacked

    @classmethod
    def build(
        cls, cfg: TrainConfig, device: torch.device, total_steps: int, *, detector: bool = True
    ) -> Networks:
        """Fresh networks (initialised from torch's global generator, detector first);
        ``detector=False``: the data trains the pose network alone (a crop dataset);
        ``optim.freeze`` names the parts kept as they are."""
        fmt = memory_format(cfg.runtime.channels_last)
        det = create_detector(cfg.model.detector).to(device, memory_format=fmt)
        pose = create_pose_net(cfg.model.pose).to(device, memory_format=fmt)
        frozen = _freeze(pose, det, cfg.optim.freeze, detector)
        nets = cls._with_optimiser(cfg, device, total_steps, pose, det)
        nets.frozen = frozen
        nets.train_detector = detector and "detector" not in cfg.optim.freeze
        nets.train_mode()
        return nets

    @classmethod
    def _with_optimiser(cls, cfg, device, total_steps, pose, detector) -> Networks:
        det_lr, bb_lr = cfg.optim.detector_lr, cfg.optim.backbone_lr
        main, extra = list(pose.parameters()), []
        if bb_lr is not None:
            backbone = [p for m in _backbone_modules(pose) for p in m.parameters()]
            ids = {id(p) for p in backbone}
            main = [p for p in main if id(p) not in ids]
            extra.append((backbone, bb_lr))
        if det_lr is None:  # the pose network's groups, as before the detector had its own
            main += list(detector.parameters())
        else:
            extra.append((list(detector.parameters()), det_lr))
        optimizer = make_optimizer(main, cfg, extra)
        scheduler = make_scheduler(optimizer, total_steps, cfg)
        use_amp = cfg.runtime.amp and device.type == "cuda"
        scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
        amp_dtype = torch.float16 if use_amp else None
        return cls(pose, detector, optimizer, scheduler, scaler, amp_dtype, pose, detector)

    def train_mode(self) -> None:
        """Both networks in training mode, but for the frozen modules (BatchNorm
        statistics kept): before every step, since validation restores modes whole."""
        self.pose.train()
        self.detector.train(self.train_detector)
        for m in self.frozen:
            m.eval()

    @property
    def schedule(self) -> WarmupCosine:
        """The learning-rate factor (refitted by ``runtime.fit_to_minutes``)."""
        return self.scheduler.lr_lambdas[0]

    @property
    def lr(self) -> float:
        return self.optimizer.param_groups[0]["lr"]

    def load_initial(self, source: str, reinit: tuple[str, ...] = ()) -> list[str]:
        """Start from the best networks of a run folder or a shipped model (a
        fine-tune): both networks' weights, which must fit this config's networks,
        except for pose-network heads that one side lacks (a head not in the weights
        starts from random weights; one this config does not use is dropped).
        Returns a line for each such head. A run that does not train the detector
        may start from a pose-network run without one (a crop dataset's). Weights of
        a spacecraft with another number of keypoints load but for the keypoint head's
        last layer, which starts from random weights (:func:`keypoint_count_note`).
        The pose-network heads named in ``reinit`` start from random weights too."""
        from satpose.model.weights import load_state_dict_checked, load_weights
        from satpose.zoo import resolve_run

        run = resolve_run(source)
        notes = []
        for kind, module in (("detector", self.detector), ("pose", self.pose)):
            path = run / f"{kind}.safetensors"
            if kind == "detector" and not self.train_detector and not path.is_file():
                continue
            state, _ = load_weights(path, kind=kind)
            heads = getattr(module, "HEAD_MODULES", {})
            if kind == "pose" and reinit:
                state = _without_heads(state, [m for h in reinit for m in heads.get(h, ())])
                fresh = [h for h in reinit if any(hasattr(module, m) for m in heads.get(h, ()))]
                notes += [f"{path}: {h} head from random weights (optim.reinit)" for h in fresh]
                self.random_heads += tuple(fresh)
            note = keypoint_count_note(module, state) if kind == "pose" else None
            if note:
                notes.append(f"{path}: {note}")
                self.random_heads += ("keypoints",)
            optional = tuple(m for mods in heads.values() for m in mods)
            skipped = load_state_dict_checked(module, state, path, optional=optional)
            for name, mods in heads.items():
                if any(m in skipped for m in mods):
                    own = any(hasattr(module, m) for m in mods)
                    if name in reinit:
                        continue  # said above
                    self.random_heads += (name,) if own else ()
                    notes.append(
                        f"{path}: no {name} head in these weights: it starts from random weights"
                        if own
                        else f"{path}: its {name} head is not in this config: not used"
                    )
        return notes

    def load(self, state: dict[str, Any]) -> None:
        """Weights, optimiser, scheduler and scaler from a checkpoint's state
        (KeyError, RuntimeError or ValueError when it does not fit)."""
        self.pose.load_state_dict(state["pose"])
        self.detector.load_state_dict(state["detector"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.scaler.load_state_dict(state["scaler"])

    def state(self, out: Path) -> dict[str, Any]:
        """What :meth:`load` reads; TrainingDiverged when weights are not finite."""
        for m, name in ((self.pose, "pose"), (self.detector, "detector")):
            if not _finite_module(m):
                raise TrainingDiverged(f"{out}: {name} weights are not finite; not saved")
        return {
            "pose": self.pose.state_dict(),
            "detector": self.detector.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "scaler": self.scaler.state_dict(),
        }

    def save_weights(
        self, out: Path, cfg: TrainConfig, kinds: tuple[str, ...] = ("pose", "detector")
    ) -> None:
        """``pose.safetensors`` and / or ``detector.safetensors`` (``kinds``) with their
        configs."""
        for m, kind, conf in (
            (self.pose, "pose", cfg.model.pose),
            (self.detector, "detector", cfg.model.detector),
        ):
            if kind not in kinds:
                continue
            weights.save_weights(
                out / f"{kind}.safetensors",
                m.state_dict(),
                kind=kind,
                config=conf.model_dump(mode="json"),
            )

    def wrap_ddp(self, info: DistInfo, device: torch.device, cfg: TrainConfig) -> None:
        """Train through DistributedDataParallel when running under torchrun."""
        if not info.enabled:
            return
        from torch.nn.parallel import DistributedDataParallel as DDP

        ids = [device.index] if device.type == "cuda" else None
        steps = [("pose_step", self.pose, cfg.model.pose.input_size)]
        if self.train_detector:
            steps.append(("detector_step", self.detector, cfg.model.detector.input_size))
        for name, m, size in steps:
            unused = has_unused_parameters(m, size)
            setattr(self, name, DDP(m, device_ids=ids, find_unused_parameters=unused))

    def sync_buffers(self, info: DistInfo) -> None:
        """BatchNorm statistics: rank 0's on every rank."""
        sync_buffers(self.pose, info)
        sync_buffers(self.detector, info)

    def _loss(
        self, batch: dict[str, torch.Tensor], cfg: TrainConfig, device: torch.device, step: int
    ):
        amp = self.amp_dtype
        with torch.autocast(device.type, dtype=amp, enabled=amp is not None):
            # on the steps without the pose network its loss is 0 and its weights
            # get no gradient (AdamW leaves them as they are)
            pred, nbox = {}, None
            if self._trains_pose(cfg, step):
                pred = self.pose_step(batch["crop_image"].to(device, non_blocking=True))
            if self.train_detector:
                nbox = self.detector_step(batch["det_image"].to(device, non_blocking=True))
        keys = ("t", "q", "det_box", "kp", "kp_valid", "det_mask", "det_mask_valid")
        target = {k: batch[k].to(device) for k in keys if k in batch}
        kcfg = cfg.model.pose.keypoints
        stride = getattr(self.pose, "heatmap_stride", 4)
        return joint_loss(
            pred, nbox, target, cfg.loss, heatmap_stride=stride, keypoint_sigma=kcfg.sigma
        )

    def _trains_pose(self, cfg: TrainConfig, step: int) -> bool:
        """Every step without the detector, else every ``optim.pose_every``-th."""
        return not self.train_detector or trains_pose(cfg, step)

    def _optimise(self, loss: torch.Tensor, grad_clip: float, info: DistInfo) -> bool:
        """Backward pass, clipping and optimiser step; False when the gradients were
        not finite (then no step was taken)."""
        opt = self.optimizer
        opt.zero_grad(set_to_none=True)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(opt)
        # each network clipped on its own: the detector's larger gradients must not
        # scale down the pose network's
        clip = grad_clip or float("inf")
        gnorm = sum(
            torch.nn.utils.clip_grad_norm_(list(m.parameters()), clip)
            for m in (self.pose, self.detector)
        )
        ok = True
        if self.amp_dtype is None:  # with AMP the scaler skips inf/NaN gradients itself
            ok = not _any_rank(not torch.isfinite(gnorm).item(), info)
        if ok:
            self.scaler.step(opt)
            self.scaler.update()
        opt.zero_grad(set_to_none=True)
        return ok

    def train_step(
        self,
        batch: dict[str, torch.Tensor],
        cfg: TrainConfig,
        device: torch.device,
        info: DistInfo,
        *,
        step: int,
        loss_hook: LossHook | None = None,
    ) -> tuple[float, float, float] | None:
        """One step on ``batch``: ``(loss, pose_loss, detector_loss)``, or None when the
        batch was skipped as non-finite. The scheduler steps either way.
        ``loss_hook(step, loss) -> loss`` (tests only) may replace the loss."""
        buffers = [*self.pose.buffers(), *self.detector.buffers()]
        # the forward pass updates BatchNorm statistics; a skipped batch must not
        saved = [b.detach().clone() for b in buffers]
        loss, lp, ld = self._loss(batch, cfg, device, step)
        if loss_hook is not None:
            loss = loss_hook(step, loss)
        ok = not _any_rank(not torch.isfinite(loss).item(), info)
        if ok:
            ok = self._optimise(loss, cfg.optim.grad_clip, info)
        if not ok:
            with torch.no_grad():
                for b, v in zip(buffers, saved, strict=True):
                    b.copy_(v)
            self.optimizer.zero_grad(set_to_none=True)
        self.scheduler.step()
        if not ok:
            return None
        # NaN: this step did not train the pose network (its loss is not 0 there)
        lp_shown = lp.item() if self._trains_pose(cfg, step) else math.nan
        return loss.item(), lp_shown, ld.item() if self.train_detector else math.nan


def _without_heads(state: dict, modules: list[str]) -> dict:
    """``state`` without the weights of the named submodules."""
    return {k: v for k, v in state.items() if not any(k.startswith(m + ".") for m in modules)}
