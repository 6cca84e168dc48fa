"""The full training state (``last.ckpt``), written atomically.

It cannot execute code when read: it holds only tensors and plain Python values,
read back with ``torch.load(weights_only=True)`` (network weights alone are
safetensors, :mod:`satpose.model.weights`). A file that is not ours, truncated or corrupt
gives a :class:`SatposeError` naming it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from satpose.errors import SatposeError
from satpose.fileio import atomic_path

STATE_FORMAT = "satpose-train-state"
STATE_VERSION = 1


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
