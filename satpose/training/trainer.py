"""The one training loop: every stage of a model (the detector, the pose network on
crops at each size, hard-example mining, the transformer head) is a run of it.

On a dataset of images each batch carries, per image, the downscaled whole image with
its true box (for the detector) and a crop about the jittered true box with its pose
targets (for the pose network); the loss is ``pose_loss + loss.detector_weight *
detector_loss``. One loop rather than two phases: the pose network never sees the
detector's output while training (jittered true boxes stand in for it), so the two
learn independently and one pass over the data trains both. On a crop dataset the
batches hold crops alone and the pose network trains alone
(:mod:`satpose.training.sources`); ``optim.freeze`` keeps parts as they are (the
dual-channel transformer trained on a trained backbone and keypoint head).

Exactness: data order comes from :class:`ResumableSampler` (seed, epoch), sample
randomness from ``(seed, epoch, index)``, dropout from torch's global generator,
seeded for the run (:func:`satpose.training.runtime.seeded_rng`) and saved and
restored with everything else, so a run killed and resumed from
``checkpoints/last.ckpt`` ends with the same weights as one never interrupted.

A batch whose loss (or gradient norm) is NaN/Inf is skipped on every rank and
counted (its BatchNorm statistics updates are undone too); more than
``optim.max_nonfinite`` of them end the run with :class:`TrainingDiverged`. Weights
are checked to be finite before every write.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from satpose.config import TrainConfig
from satpose.errors import SatposeError
from satpose.training import checkpoint as ckpt
from satpose.training.distributed import (
    ResumableSampler,
    barrier,
    broadcast_flag,
    init_distributed,
)
from satpose.training.networks import LossHook, Networks, TrainingDiverged
from satpose.training.progress import START_EPOCH, LossMeter, Progress, TrainResult
from satpose.training.run_folder import (
    CKPT_NAME,
    for_spacecraft,
    history_row,
    log_validation,
    prepare_run_dir,
    write_history,
    write_run_records,
)
from satpose.training.runtime import resolve_device
from satpose.training.schedule import BudgetFitter
from satpose.training.selection import fine_tune_verdict
from satpose.training.sources import open_source

__all__ = ["Progress", "TrainResult", "Trainer", "TrainingDiverged"]


class Trainer:
    """One run: :meth:`setup` (run folder, data, networks, resume), then :meth:`fit`
    (epochs of steps, validations, checkpoints); :func:`~satpose.training.api.train_run`
    does both."""

    def __init__(
        self,
        data: Path,
        out: Path,
        cfg: TrainConfig,
        *,
        minutes: float | None = None,
        progress: bool = True,
        loss_hook: LossHook | None = None,
        skip_bad_images: bool = False,
    ) -> None:
        self.t_start = time.monotonic()
        self.data, self.out, self.cfg = Path(data), Path(out), cfg
        self.device = resolve_device(cfg.runtime.device)
        self.info = init_distributed(self.device.type)
        if self.info.enabled and self.device.type == "cuda":
            self.device = torch.device("cuda", self.info.local_rank)
        self.minutes = minutes if minutes is not None else cfg.runtime.minutes
        self.show_progress = progress
        self.loss_hook = loss_hook
        self.source = open_source(self.data, cfg, skip_bad_images=skip_bad_images)
        # the pose network is built for the data's spacecraft: one heatmap a keypoint
        self.spacecraft = self.source.spacecraft
        self.cfg = cfg = for_spacecraft(cfg, self.spacecraft)
        self.prog = Progress()
        self.seconds_before = 0.0  # training seconds of earlier invocations (resumed runs)
        self.writer: Any = None  # TensorBoard SummaryWriter, rank 0 only
        self.fitter: BudgetFitter | None = None
        self.stopped_by = ""
        self.last_row: dict[str, Any] = {}
        self._t_prev = 0.0

    # ----------------------------------------------------------------------- setup

    def setup(self, *, resume: bool = True, overwrite: bool = False) -> None:
        """Check the run folder (``--resume`` / ``--overwrite``), build the data and the
        networks, resume from ``last.ckpt`` if there is one, write the run records."""
        resuming = False
        if self.info.is_main:
            resuming = prepare_run_dir(
                self.out,
                self.cfg,
                resume=resume,
                overwrite=overwrite,
                spacecraft=self.spacecraft,
                data=self.data,
            )
        resuming = broadcast_flag(resuming, self.info)
        barrier(self.info)
        self._build_data()
        detector = "detector" in self.source.kinds
        self.nets = Networks.build(self.cfg, self.device, self.total_steps, detector=detector)
        self.prog.end_step = self.total_steps
        if resuming:
            self.resume()
        elif self.cfg.weights:
            from satpose.zoo import size_differences

            notes = self.nets.load_initial(self.cfg.weights, tuple(self.cfg.optim.reinit))
            notes += size_differences(self.cfg.weights, self.cfg, detector=self.nets.train_detector)
            for note in notes if self.info.is_main else ():
                tqdm.write(note)
        self.nets.wrap_ddp(self.info, self.device, self.cfg)
        if self.info.is_main:
            self._write_records(resuming)

    def _build_data(self) -> None:
        cfg = self.cfg
        for note in self.source.prepare(self.out, self.info.is_main):
            if self.info.is_main:
                tqdm.write(note)
        self.train_ds = self.source.train_dataset()
        bs = cfg.data.batch_size
        if len(self.train_ds) < bs * self.info.world_size:
            raise SatposeError(
                f"{self.data}: {len(self.train_ds)} training items, "
                f"fewer than one batch of {bs} per process"
            )
        self.sampler = ResumableSampler(self.train_ds, info=self.info, seed=cfg.seed, batch_size=bs)
        self.n_batches = self.sampler.batches_per_epoch()
        steps = cfg.optim.steps
        self.total_steps = steps or self.n_batches * cfg.optim.epochs
        self.epochs = -(-steps // self.n_batches) if steps else cfg.optim.epochs

    def resume(self) -> None:
        """Networks, optimiser, progress and RNG states from ``last.ckpt``."""
        path = self.out / CKPT_NAME
        state = ckpt.load_state(path)
        try:
            self.nets.load(state)
        except (KeyError, RuntimeError, ValueError) as e:
            raise SatposeError(f"{path}: does not fit this config ({e})") from None
        self.prog = Progress.from_state(state)
        self.seconds_before = self.prog.seconds
        ckpt.set_rng_state(state["rng"])
        if state.get("world_size", 1) != self.info.world_size:
            raise SatposeError(
                f"{path}: saved with {state.get('world_size')} processes, "
                f"resumed with {self.info.world_size} (the data order would differ)"
            )

    def _write_records(self, resuming: bool) -> None:
        from torch.utils.tensorboard import SummaryWriter

        record = self.source.record()
        if record.get("skipped_images"):
            n = len(record["skipped_images"])
            tqdm.write(f"{self.out}: {n} bad images skipped (dataset.json lists them)")
        images = self.source.sample_images()
        write_run_records(self.out, self.cfg, record, images, lambda im: im, self.spacecraft)
        purge = self.prog.step if resuming else None
        self.writer = SummaryWriter(str(self.out / "tb"), purge_step=purge)

    # ----------------------------------------------------------------------- training

    def fit(self) -> TrainResult:
        """Train to the end of the schedule, or until ``minutes`` / ``runtime.max_steps``
        (then with a checkpoint to resume from)."""
        rt = self.cfg.runtime
        if rt.fit_to_minutes and self.minutes is not None:
            self.fitter = BudgetFitter(self.minutes, self.t_start, self.total_steps, self.n_batches)
        self.last_row = self.prog.history[-1] if self.prog.history else {}
        fresh = self.prog.step == 0 and not self.prog.history
        if self.cfg.weights and fresh and not self.nets.random_heads:
            # a fine-tune is scored before its first step: it keeps the weights it
            # started from unless a later validation beats them (but for a head the
            # weights lacked: random weights are no start to keep)
            self.validate(START_EPOCH, None)
        try:
            while self.prog.epoch < self.epochs:
                outcome, meter = self._run_epoch()
                if self._end_epoch(outcome, meter):
                    break
        finally:
            if self.writer is not None:
                self.writer.close()
        self.nets.sync_buffers(self.info)
        barrier(self.info)
        return self._result()

    def _loader(self) -> DataLoader:
        return DataLoader(
            self.train_ds,
            batch_size=self.cfg.data.batch_size,
            sampler=self.sampler,
            num_workers=self.cfg.data.workers,
            pin_memory=self.device.type == "cuda",
            drop_last=True,
            persistent_workers=False,
            # its own generator: the loader draws a base seed per iterator, which
            # would otherwise shift the global RNG (dropout) on every resume
            generator=torch.Generator().manual_seed(self.cfg.seed * 1000 + self.prog.epoch),
        )

    def _run_epoch(self) -> tuple[str, LossMeter]:
        """The rest of the current epoch; returns why it ended early ("done": the
        schedule's end, "minutes", "max_steps"; "" at the epoch's end) and its losses."""
        p = self.prog
        self.sampler.set_position(p.epoch, p.batch_in_epoch)
        self.train_ds.set_epoch(p.epoch)
        # a resumed epoch goes on with its losses so far (saved in last.ckpt)
        n_pose = p.loss_n if p.loss_n_pose is None else p.loss_n_pose
        meter = LossMeter(list(p.loss_sums), p.loss_n, n_pose) if p.batch_in_epoch else LossMeter()
        bar = tqdm(
            self._loader(),
            total=self.n_batches,
            initial=p.batch_in_epoch,
            desc=f"epoch {p.epoch + 1}/{self.epochs}",
            disable=not (self.show_progress and self.info.is_main),
            leave=False,
            dynamic_ncols=True,
        )
        self._t_prev = time.monotonic()
        outcome = ""
        self._meter = meter
        for batch in bar:
            self._step(batch, meter)
            self._report(bar, meter)
            outcome = self._after_step()
            if outcome:
                break
        bar.close()
        return outcome, meter

    def _step(self, batch: dict[str, torch.Tensor], meter: LossMeter) -> None:
        p = self.prog
        self.nets.train_mode()
        losses = self.nets.train_step(
            batch, self.cfg, self.device, self.info, step=p.step, loss_hook=self.loss_hook
        )
        if losses is None:
            self._count_skipped()
        else:
            meter.add(losses)
            p.loss_sums, p.loss_n, p.loss_n_pose = list(meter.sums), meter.n, meter.n_pose
        p.step += 1
        p.batch_in_epoch += 1

    def _count_skipped(self) -> None:
        p, limit = self.prog, self.cfg.optim.max_nonfinite
        p.nonfinite_skipped += 1
        if self.writer is not None:
            self.writer.add_scalar("train/nonfinite_skipped", p.nonfinite_skipped, p.step)
        if p.nonfinite_skipped > limit:
            raise TrainingDiverged(
                f"{self.out}: {p.nonfinite_skipped} batches with non-finite loss or gradients "
                f"(more than optim.max_nonfinite = {limit}); lower optim.lr or check the data"
            )

    def _report(self, bar: Any, meter: LossMeter) -> None:
        """Training losses to TensorBoard every ``runtime.log_every`` steps; the bar's text."""
        if not meter.n:
            return
        step, means = self.prog.step, meter.means()
        if self.writer is not None and step % self.cfg.runtime.log_every == 0:
            for name, v in zip(("loss", "pose_loss", "detector_loss"), means, strict=True):
                self.writer.add_scalar(f"train/{name}", v, step)
            self.writer.add_scalar("train/lr", self.nets.lr, step)
        post = {"loss": f"{means[0]:.4f}"}
        if self.last_row.get("val_speed_score") is not None:
            post["val"] = f"{self.last_row['val_speed_score']:.4f}"
        bar.set_postfix(post, refresh=False)

    def _after_step(self) -> str:
        """Why to stop now ("done", "minutes", "max_steps") or ""; refits the schedule
        to the time budget and writes the periodic checkpoint."""
        p, rt = self.prog, self.cfg.runtime
        time_up = self.minutes is not None and time.monotonic() - self.t_start > 60.0 * self.minutes
        time_up = broadcast_flag(time_up, self.info)
        max_up = rt.max_steps is not None and p.step >= rt.max_steps
        if self.fitter is not None:
            self._refit(self.fitter)
        if p.step >= p.end_step:
            return "done"
        validated = bool(rt.val_every_steps) and p.step % rt.val_every_steps == 0
        if validated:
            self.validate(p.epoch, self._meter)
        if time_up or max_up:
            return "minutes" if time_up else "max_steps"
        if validated or p.step % rt.checkpoint_every == 0:
            self.save()
        return ""

    def _refit(self, fitter: BudgetFitter) -> None:
        p, now = self.prog, time.monotonic()
        fitter.add_step(now - self._t_prev, p.step)
        self._t_prev = now
        if fitter.due():
            new_end = fitter.end_step(p.step, self.info)
            if new_end != p.end_step:
                p.end_step, p.fitted = new_end, True
                self.nets.schedule.refit(new_end)

    def _end_epoch(self, outcome: str, meter: LossMeter) -> bool:
        """Validate and checkpoint after :meth:`_run_epoch`; True when the run stops."""
        p, epochs = self.prog, self.epochs
        if outcome == "done":
            # the fitted schedule may end mid-epoch: that epoch's validation is the last
            ep = p.epoch if p.batch_in_epoch < self.n_batches else epochs - 1
            p.epoch, p.batch_in_epoch = epochs, 0
            self.validate(ep, meter)
            self.save(finished=True)
            return True
        if outcome:
            self.stopped_by = outcome
            validated = bool(p.history) and p.history[-1]["step"] == p.step  # just now
            if outcome == "minutes" and p.batch_in_epoch < self.n_batches and not validated:
                self.validate(p.epoch, meter)
            self.save()
            return True
        ep_done = p.epoch
        p.epoch, p.batch_in_epoch = p.epoch + 1, 0
        rt = self.cfg.runtime
        if (not rt.val_every_steps and (ep_done + 1) % rt.val_every == 0) or p.epoch >= epochs:
            self.validate(ep_done, meter)
        self.save(finished=p.epoch >= epochs)
        return False

    # ----------------------------------------------------------------------- validation, saving

    def validate(self, epoch: int, meter: LossMeter | None) -> dict[str, Any]:
        """Score the validation split, keep the best weights, append a history row
        (without ``meter``, before any training: no losses)."""
        self.nets.sync_buffers(self.info)  # BatchNorm statistics: rank 0's everywhere
        t_val = time.monotonic()
        cfg, nets = self.cfg, self.nets
        summ, rows = self.source.validate(nets, self.device)
        if self.fitter is not None:
            self.fitter.add_validation(time.monotonic() - t_val)
        p, score, iou = self.prog, summ["speed_score"], summ["table2"]["mean_iou"]
        score_ok = score is not None and math.isfinite(score)
        iou_ok = iou is not None and math.isfinite(iou)
        kinds: list[str] = []
        detector = "detector" in self.source.kinds
        if score_ok and score < p.best_score and self._real_gain(rows, "score_speed", epoch):
            p.best_score, p.best_epoch = float(score), epoch
            kinds += ["pose", "detector"] if iou is None and detector else ["pose"]
        # the detector is kept by its own measure: the pose network's score from random
        # weights says nothing about the boxes
        if detector and iou_ok and iou > p.best_iou and self._real_gain(rows, "iou", epoch):
            p.best_iou = float(iou)
            kinds.append("detector")
        if epoch == START_EPOCH:
            ok = {"score_speed": score_ok, "iou": iou_ok}
            p.start_values = {k: [float(r[k]) for r in rows] for k, v in ok.items() if v}
        if kinds and self.info.is_main:
            nets.save_weights(self.out, cfg, tuple(kinds))
        elapsed = round(self._seconds(), 1)
        losses = meter.means() if meter is not None else [math.nan] * 3
        row = history_row(epoch, p.step, nets.lr, losses, p.nonfinite_skipped, summ, elapsed)
        p.history.append(row)
        self.last_row = row
        if self.info.is_main:
            write_history(self.out / "history.csv", p.history)
            if self.writer is not None:
                log_validation(self.writer, row, p.step)
        return row

    def _real_gain(self, rows: list[dict[str, Any]], column: str, epoch: int) -> bool:
        """Whether a validation that beats the kept weights' mean may replace them
        (:func:`satpose.training.selection.fine_tune_verdict`)."""
        p_max = self.cfg.runtime.fine_tune_p
        ok, note = fine_tune_verdict(rows, self.prog.start_values, column, p_max, epoch)
        if note and self.info.is_main:
            tqdm.write(f"{self.out}: {note}")
        return ok

    def save(self, finished: bool = False) -> None:
        """``last.ckpt``: networks, optimiser, progress, RNG states (every rank checks
        the weights are finite; rank 0 writes)."""
        self.prog.seconds = self._seconds()
        state = {
            **self.nets.state(self.out),
            **self.prog.state(),
            "rng": ckpt.rng_state(),
            "world_size": self.info.world_size,
            "finished": finished,
        }
        if self.info.is_main:
            ckpt.save_state(self.out / CKPT_NAME, state)

    def _seconds(self) -> float:
        """Seconds of this run so far, earlier invocations included."""
        return self.seconds_before + time.monotonic() - self.t_start

    def _result(self) -> TrainResult:
        p = self.prog
        return TrainResult(
            best_score=p.best_score,
            best_epoch=p.best_epoch,
            history=p.history,
            run_dir=self.out,
            steps=p.step,
            nonfinite_skipped=p.nonfinite_skipped,
            finished=p.epoch >= self.epochs,
            stopped_by=self.stopped_by,
            models={"pose": self.nets.pose, "detector": self.nets.detector},
        )
