"""Multi-process training with torchrun + DistributedDataParallel.

``torchrun --nproc-per-node N -m satpose train ...`` sets RANK / WORLD_SIZE /
LOCAL_RANK; :func:`init_distributed` joins the group (nccl on CUDA, gloo on CPU).
Only rank 0 writes files; every rank validates the same full validation split so
that the best-model decision is identical everywhere without extra messages.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.utils.data import DistributedSampler


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed(device_type: str) -> DistInfo:
    """Join the process group described by torchrun's environment, if any."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank = int(os.environ["RANK"])
    local = int(os.environ.get("LOCAL_RANK", rank))
    if not dist.is_initialized():
        backend = "nccl" if device_type == "cuda" else "gloo"
        if device_type == "cuda":
            torch.cuda.set_device(local)
        dist.init_process_group(backend=backend, rank=rank, world_size=world)
    return DistInfo(rank, world, local)


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def all_reduce_sum(values: torch.Tensor, info: DistInfo) -> torch.Tensor:
    """Sum of ``values`` over ranks (float64 on CPU, for gloo and nccl alike)."""
    if not info.enabled:
        return values
    device = "cuda" if dist.get_backend() == "nccl" else "cpu"
    t = values.detach().to(device=device, dtype=torch.float64).clone()
    dist.all_reduce(t)
    return t.cpu()


def broadcast_flag(flag: bool, info: DistInfo) -> bool:
    """Rank 0's value of ``flag`` on every rank (e.g. "time is up")."""
    if not info.enabled:
        return flag
    device = "cuda" if dist.get_backend() == "nccl" else "cpu"
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.broadcast(t, src=0)
    return bool(t.item() > 0.5)


def sync_buffers(module: torch.nn.Module, info: DistInfo) -> None:
    """Copy rank 0's buffers (BatchNorm running statistics) to every rank. DDP syncs
    parameters through gradients but each rank updates its own running statistics
    in its last forward pass."""
    if not info.enabled:
        return
    for b in module.buffers():
        dist.broadcast(b.data, src=0)


def has_unused_parameters(module: torch.nn.Module, input_size: tuple[int, int]) -> bool:
    """Whether some trainable parameter gets no gradient from ``module``'s output
    (e.g. backbone stages after the last feature level used). DDP must then be told
    (``find_unused_parameters=True``). One eval-mode pass on zeros; no RNG is used
    and no state changes."""
    was_training = module.training
    module.eval()
    dev = next(module.parameters()).device
    x = torch.zeros(1, 1, *input_size, device=dev)
    out = module(x)
    total = sum(v.float().sum() for v in out.values()) if isinstance(out, dict) else out.sum()
    params = [p for p in module.parameters() if p.requires_grad]
    grads = torch.autograd.grad(total, params, allow_unused=True)
    module.train(was_training)
    return any(g is None for g in grads)


def shutdown(info: DistInfo) -> None:
    if info.enabled and dist.is_initialized():
        dist.destroy_process_group()


class ResumableSampler(DistributedSampler):
    """:class:`DistributedSampler` (per-epoch shuffle from the seed, one shard per
    rank) that can start part-way into an epoch, so a resumed run sees exactly the
    batches the interrupted one had not yet seen."""

    def __init__(self, dataset, *, info: DistInfo, seed: int, batch_size: int) -> None:
        super().__init__(
            dataset,
            num_replicas=info.world_size,
            rank=info.rank,
            shuffle=True,
            seed=seed,
            drop_last=True,
        )
        self.batch_size = batch_size
        self.skip_batches = 0

    def set_position(self, epoch: int, skip_batches: int) -> None:
        self.set_epoch(epoch)
        self.skip_batches = skip_batches

    def batches_per_epoch(self) -> int:
        return self.num_samples // self.batch_size

    def __iter__(self) -> Iterator[int]:
        idx = list(super().__iter__())
        n = self.batches_per_epoch() * self.batch_size  # full batches only
        return iter(idx[self.skip_batches * self.batch_size : n])

    def __len__(self) -> int:
        return max(0, (self.batches_per_epoch() - self.skip_batches) * self.batch_size)
