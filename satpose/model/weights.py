"""Network weights as safetensors, with their kind and config as metadata, written
atomically; reading them never executes code. A file that is not ours, truncated or
corrupt gives a :class:`SatposeError` naming it."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from satpose.errors import SatposeError
from satpose.fileio import atomic_path

WEIGHTS_FORMAT = "satpose-weights"


def save_weights(
    path: Path, state: dict[str, torch.Tensor], *, kind: str, config: dict | None = None
) -> None:
    """Write a network's ``state_dict`` as safetensors with its kind and config as metadata."""
    from safetensors.torch import save_file

    tensors = {k: v.detach().to("cpu").contiguous() for k, v in state.items()}
    meta = {"format": WEIGHTS_FORMAT, "kind": kind, "config": json.dumps(config or {})}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)


def load_weights(path: Path, *, kind: str) -> tuple[dict[str, torch.Tensor], dict]:
    """Read weights written by :func:`save_weights`: ``(state_dict, config)``.

    SatposeError when the file is missing, corrupt, foreign or of another kind."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise SatposeError(f"{path}: weights file not found")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            meta = f.metadata() or {}
            state = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open API
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise SatposeError(f"{path}: not a readable safetensors file ({e})") from None
    if meta.get("format") != WEIGHTS_FORMAT:
        raise SatposeError(f"{path}: not a satpose weights file (no satpose metadata)")
    if meta.get("kind") != kind:
        raise SatposeError(f"{path}: holds {meta.get('kind')!r} weights, expected {kind!r}")
    try:
        config = json.loads(meta.get("config", "{}"))
    except ValueError:
        raise SatposeError(f"{path}: corrupt config metadata") from None
    return state, config


def load_state_dict_checked(
    module: torch.nn.Module, state: dict, path: Path, *, optional: tuple[str, ...] = ()
) -> list[str]:
    """``module.load_state_dict(state)`` with a one-line SatposeError on a mismatch.

    ``optional``: names of submodules (heads) that may be missing from either side:
    such a head of ``module`` not in ``state`` keeps its initial weights, and one in
    ``state`` that ``module`` lacks is dropped. Returns those names, sorted."""

    def head(key: str) -> str | None:
        return next((h for h in optional if key.startswith(h + ".")), None)

    own = module.state_dict()
    missing = {head(k) for k in own.keys() - state.keys()}  # the module's, not in state
    extra = {head(k) for k in state.keys() - own.keys()}  # in state, not the module's
    skipped: set = set()
    # a head is skipped only when it is wholly absent from the other side; anything
    # else that differs is left to the strict load below to report
    if None not in missing | extra:
        whole_missing = {h for h in missing if all(head(k) != h for k in state)}
        whole_extra = {h for h in extra if all(head(k) != h for k in own)}
        if whole_missing == missing and whole_extra == extra:
            state = {k: v for k, v in state.items() if head(k) not in extra}
            state.update({k: v for k, v in own.items() if head(k) in missing})
            skipped = missing | extra
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise SatposeError(
            f"{path}: weights do not fit the network of this config ({' '.join(first[:2])})"
        ) from None
    return sorted(skipped)
