"""Weights (safetensors) and full training state (``last.ckpt``), written atomically.

Neither format can execute code when read: weights are safetensors, and the
training state holds only tensors and plain Python values, read back with
``torch.load(weights_only=True)``. A file that is not ours, truncated or corrupt
gives a :class:`SatposeError` naming it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from satpose.errors import SatposeError
from satpose.fileio import atomic_path

STATE_FORMAT = "satpose-train-state"
STATE_VERSION = 1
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


def save_state(path: Path, state: dict[str, Any]) -> None:
    """Write the full training state atomically (tensors and plain values only)."""
    full = {"format": STATE_FORMAT, "version": STATE_VERSION, **state}
    with atomic_path(path) as tmp:
        torch.save(full, tmp)


def load_state(path: Path) -> dict[str, Any]:
    """Read a state written by :func:`save_state` without executing code from it."""
    path = Path(path)
    if not path.is_file():
        raise SatposeError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - pickle, zip and unpickler errors vary
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SatposeError(f"{path}: not a readable satpose checkpoint ({msg[:200]})") from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise SatposeError(f"{path}: not a satpose training checkpoint")
    if state.get("version") != STATE_VERSION:
        raise SatposeError(
            f"{path}: checkpoint version {state.get('version')!r}, expected {STATE_VERSION}"
        )
    return state


def rng_state() -> dict[str, Any]:
    """Python, NumPy (legacy global) and torch RNG states, as tensors and plain values."""
    import random

    import numpy as np

    py = random.getstate()
    np_state = np.random.get_state()
    out: dict[str, Any] = {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": [
            np_state[0],
            torch.from_numpy(np_state[1].astype(np.int64)),
            int(np_state[2]),
            int(np_state[3]),
            float(np_state[4]),
        ],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def set_rng_state(state: dict[str, Any]) -> None:
    import random

    import numpy as np

    v, internal, gauss = state["python"]
    random.setstate((v, tuple(internal), gauss))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, cached))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
