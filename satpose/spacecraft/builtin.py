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
    from satpose.tango import BOUNDING_RADIUS, CENTRE, KEYPOINTS, SPAN, WIREFRAME_EDGES

    return Spacecraft(
        name="tango",
        keypoints=KEYPOINTS,
        centre=CENTRE,
        span=SPAN,
        bounding_radius=BOUNDING_RADIUS,
        edges=WIREFRAME_EDGES,
        mesh="builtin:tango",
    )


def _relay() -> Spacecraft:
    from satpose.render.relay_mesh import RELAY_EDGES, relay_keypoints

    # centre, span and extent by the rule of satpose.spacecraft.mesh_file, applied to
    # relay_mesh() (tests check they agree); the radius holds every vertex
    return Spacecraft(
        name="relay",
        keypoints=relay_keypoints(),
        centre=np.array([-0.05, 0.81, 0.5]),
        span=1.348,
        bounding_radius=2.31,
        edges=RELAY_EDGES,
        mesh="builtin:relay",
        extent=(1.606, 2.483, 1.706),
    )


BUILTIN: dict[str, BuiltinEntry] = {
    "tango": BuiltinEntry(
        _tango,
        "satpose.render.mesh:tango_mesh",
        "PRISMA's Tango from SLAB's 11 keypoints (the SPEED / SPEED+ target)",
    ),
    "relay": BuiltinEntry(
        _relay,
        "satpose.render.relay_mesh:relay_mesh",
        "a relay satellite: long hexagonal bus, one solar wing on a boom, a dish (12 keypoints)",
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


def builtin_mesh(name: str):
    """The render mesh (:class:`satpose.render.mesh.Mesh`) of built-in ``name``."""
    import importlib

    builtin(name)  # an unknown name: SatposeError naming the choices
    module, function = BUILTIN[name].mesh.split(":")
    return getattr(importlib.import_module(module), function)()


__all__ = ["BUILTIN", "BuiltinEntry", "builtin", "builtin_mesh", "builtin_names"]
