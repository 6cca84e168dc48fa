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


def load_state_dict_checked(module: torch.nn.Module, state: dict, path: Path) -> None:
    """``module.load_state_dict(state)`` with a one-line SatposeError on a mismatch."""
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as e:
        first = str(e).strip().splitlines()
        raise SatposeError(
            f"{path}: weights do not fit the network of this config ({' '.join(first[:2])})"
        ) from None
