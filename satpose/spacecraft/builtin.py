"""Spacecraft that satpose knows by name (``--spacecraft NAME``).

Like a model registry that imports no model: each entry says how to make its
record and, separately, its render mesh, so reading a name costs no mesh building
and no renderer import.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from satpose.errors import SatposeError
from satpose.spacecraft.target import Spacecraft


@dataclass(frozen=True)
class BuiltinEntry:
    """A built-in spacecraft: ``record()`` gives its :class:`Spacecraft`; ``mesh`` is
    the ``module:function`` that builds its render mesh."""

    record: Callable[[], Spacecraft]
    mesh: str
    summary: str


def _tango() -> Spacecraft:
    from satpose.tango import BOUNDING_RADIUS, KEYPOINTS, WIREFRAME_EDGES

    return Spacecraft(
        name="tango",
        keypoints=KEYPOINTS,
        centre=np.array([0.0, 0.02, 0.16]),
        span=0.6,
        bounding_radius=BOUNDING_RADIUS,
        edges=WIREFRAME_EDGES,
        mesh="builtin:tango",
    )


BUILTIN: dict[str, BuiltinEntry] = {
    "tango": BuiltinEntry(
        _tango,
        "satpose.render.mesh:tango_mesh",
        "PRISMA's Tango from SLAB's 11 keypoints (the SPEED / SPEED+ target)",
    ),
}


def builtin_names() -> list[str]:
    return sorted(BUILTIN)


def builtin(name: str) -> Spacecraft:
    """The record of built-in spacecraft ``name``; SatposeError naming the choices."""
    try:
        entry = BUILTIN[name]
    except KeyError:
        raise SatposeError(
            f"unknown spacecraft {name!r} (built in: {', '.join(builtin_names())})"
        ) from None
    return entry.record()


__all__ = ["BUILTIN", "BuiltinEntry", "builtin", "builtin_names"]
