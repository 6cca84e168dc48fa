"""Shipped models: trained networks that come with the package, usable by name wherever
a run folder is (``satpose predict tango-quick IMAGES``, ``evaluate``, ``report``,
``export``, ``train --weights``; :mod:`satpose.inference.load` resolves the name).

A shipped model is a folder ``satpose/zoo/<name>/`` laid out like a run folder
(``config.yaml``, ``dataset.json``, ``detector.safetensors``, ``pose.safetensors``)
plus ``card.json``: how it was made (data, command, steps, hours; ``commands``, when
recorded, the exact command lines as a list) and what it measured. ``satpose ship``
(:mod:`satpose.zoo.ship`) makes one from a run. Nothing is downloaded: the weights
are package data.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import reduce
from pathlib import Path

from satpose.errors import SatposeError
from satpose.fileio import read_json

ZOO_DIR = Path(__file__).parent
CARD = "card.json"


@dataclass(frozen=True)
class ShippedModel:
    """One shipped model: its name, folder and card (a dict, see ``card.json``)."""

    name: str
    path: Path
    card: dict


def shipped_models() -> list[ShippedModel]:
    """Every shipped model whose folder holds a card and both networks, by name."""
    out = []
    for d in sorted(p for p in ZOO_DIR.iterdir() if p.is_dir()):
        card = d / CARD
        nets = [d / "detector.safetensors", d / "pose.safetensors", d / "config.yaml"]
        if card.is_file() and all(f.is_file() for f in nets):
            out.append(ShippedModel(d.name, d, read_json(card)))
    return out


def is_shipped(path: Path | str) -> bool:
    """Whether ``path`` is (inside) the folder of a shipped model."""
    try:
        Path(path).resolve().relative_to(ZOO_DIR.resolve())
    except ValueError:
        return False
    return True


def resolve_run(run: Path | str) -> Path:
    """A run folder, or the folder of the shipped model named ``run``.

    An existing path wins over a model name; a name that is neither gives a
    SatposeError listing the shipped models."""
    p = Path(run)
    if p.exists():
        return p
    names = {m.name: m.path for m in shipped_models()}
    if str(run) in names:
        return names[str(run)]
    known = ", ".join(sorted(names)) or "none"
    raise SatposeError(f"{run}: no such run folder or shipped model (shipped: {known})")


def weights_sizes(source: Path | str) -> dict:
    """Dotted config keys that keep the sizes a run's or shipped model's networks were
    trained at and chosen with (the networks' inputs, the detector's refinement window
    and passes) in a fine-tune of them: ``tango-quick``'s pose network was trained on
    160-px crops, the quick preset's are 128, and a network fine-tuned at another size
    than its own starts worse; its detector runs one refinement pass, the preset's two."""
    from satpose.config import load_config

    model = load_config(resolve_run(source) / "config.yaml").model
    return {
        "model.pose.input_size": list(model.pose.input_size),
        "model.detector.input_size": list(model.detector.input_size),
        "model.detector.refine_scale": model.detector.refine_scale,
        "model.detector.refine_passes": model.detector.refine_passes,
    }


def size_differences(source: Path | str, cfg, *, detector: bool = True) -> list[str]:
    """A line for each of :func:`weights_sizes` in which ``cfg`` (a
    :class:`~satpose.config.TrainConfig` fine-tuning ``source``) differs from the
    weights' own: what a fine-tune through the Python API should be told (``satpose
    train --weights`` and the demo keep the weights' sizes); ``detector=False``: the
    run does not train the detector, whose sizes are then not compared."""
    own, notes = cfg.to_dict(), []
    for key, want in weights_sizes(source).items():
        if not detector and key.startswith("model.detector."):
            continue
        have = reduce(dict.__getitem__, key.split("."), own)
        if have != want:
            notes.append(
                f"{source}: its networks were trained with {key} = {want}, this run has "
                f"{have}; a network fine-tuned at another size than its own starts worse "
                "(satpose.zoo.weights_sizes gives the overrides that keep them)"
            )
    return notes


__all__ = [
    "CARD",
    "ZOO_DIR",
    "ShippedModel",
    "is_shipped",
    "resolve_run",
    "shipped_models",
    "size_differences",
    "weights_sizes",
]
