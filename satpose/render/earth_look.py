"""The randomised Earth: its families, the per-image parameters of one Earth
(:class:`EarthLook`), their ranges, and the shader uniforms they give.

A family is a way of combining the bank's fields (:mod:`satpose.render.earth_bank`)
into land, ocean and clouds (:mod:`satpose.render.earth_shader`); the parameters
then set how much of each there is, how bright, how sharp, how hazy. ``cells`` is
the held-out family: the training appearance never draws it.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from satpose.render import earth_bank, textures
from satpose.render.scene import EARTH_RADIUS_KM

#: The Earth families, in shader order (``#define FAMILY`` is the index).
FAMILIES = ("value", "ridged", "swirl", "haze", "cells")
#: The family kept out of training, for measuring generalisation.
HELDOUT_FAMILY = "cells"
TRAINING_FAMILIES = tuple(f for f in FAMILIES if f != HELDOUT_FAMILY)

#: Every drawn parameter and the values it may take (a range in a configuration
#: must lie within them).
PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    "cloud_cover": (0.0, 1.0),  # share of the view under cloud (before the detail)
    "cloud_scale": (0.1, 10.0),  # size of the clouds, times the default (~90 km cells)
    "cloud_edge": (0.01, 3.0),  # softness of cloud edges (half-width, in spreads)
    "cloud_albedo": (0.0, 1.0),
    "cloud_detail": (0.0, 1.0),  # how much the fine detail breaks clouds up
    "land_scale": (0.1, 10.0),  # size of the continents, times the default
    "land_share": (0.0, 1.0),
    "ocean_albedo": (0.0, 1.0),
    "land_albedo": (0.0, 1.0),
    "contrast": (0.1, 4.0),  # of the surface albedo about 0.25
    "haze": (0.0, 2.0),  # limb haze
    "veil": (0.0, 1.0),  # haze over the whole disc
    "terminator": (0.005, 1.0),  # width of the day-night transition (cosine units)
    "limb": (0.0, 2.0),  # brightness of the thin atmosphere above the limb
    "warp": (0.0, 2.0),  # domain warp of the fine layer by the coarse one
    "bands": (0.0, 3.0),  # latitude banding of the clouds
    "swirl": (0.0, 20.0),  # turn (rad) of the cyclones' spirals at their centres
    "swirl_radius": (0.005, 0.5),  # cyclone size (Earth radii)
    "glint": (0.0, 2.0),  # sun glint on the ocean
    "glint_power": (1.0, 2000.0),  # its sharpness (Blinn-Phong exponent)
}

_BASE: dict[str, tuple[float, float]] = {
    "cloud_cover": (0.3, 0.7),
    "cloud_scale": (0.6, 1.6),
    "cloud_edge": (0.15, 0.6),
    "cloud_albedo": (0.7, 0.95),
    "cloud_detail": (0.2, 1.0),
    "land_scale": (0.7, 1.4),
    "land_share": (0.2, 0.45),
    "ocean_albedo": (0.025, 0.08),
    "land_albedo": (0.1, 0.28),
    "contrast": (0.8, 1.25),
    "haze": (0.3, 0.8),
    "veil": (0.0, 0.06),
    "terminator": (0.05, 0.25),
    "limb": (0.2, 0.5),
    "warp": (0.0, 0.4),
    "bands": (0.0, 0.6),
    "swirl": (0.0, 0.0),
    "swirl_radius": (0.012, 0.04),
    "glint": (0.0, 0.25),
    "glint_power": (60.0, 400.0),
}
#: Each family's default ranges (the configuration may override them).
FAMILY_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "value": {**_BASE, "cloud_cover": (0.3, 0.75)},
    "ridged": {
        **_BASE,
        "cloud_cover": (0.1, 0.45),
        "land_share": (0.3, 0.55),
        "land_albedo": (0.12, 0.32),
        "cloud_edge": (0.2, 0.5),
        "bands": (0.0, 0.3),
    },
    "swirl": {
        **_BASE,
        "cloud_cover": (0.6, 0.92),
        "cloud_edge": (0.25, 0.8),
        "warp": (0.2, 0.6),
        "bands": (0.3, 1.0),
        "swirl": (2.0, 6.0),
        "swirl_radius": (0.012, 0.04),
    },
    "haze": {
        **_BASE,
        "cloud_cover": (0.05, 0.35),
        "cloud_albedo": (0.4, 0.7),
        "land_share": (0.02, 0.2),
        "ocean_albedo": (0.04, 0.1),
        "contrast": (0.6, 0.9),
        "haze": (0.7, 1.0),
        "veil": (0.1, 0.35),
        "glint": (0.1, 0.5),
    },
    "cells": {**_BASE, "cloud_cover": (0.4, 0.85), "cloud_detail": (0.0, 1.0)},
}


@dataclass(frozen=True)
class EarthLook:
    """One image's Earth: its family, bank slots, the placement of each layer
    (scale, turn, offset), cyclone centres (chart units about the view point) and
    the drawn parameters of :data:`PARAM_BOUNDS` (defaults: mid-range ``value``)."""

    family: str = "value"
    coarse: int = 0
    fine: int = 0
    turns: tuple[float, float] = (0.0, 0.0)
    offsets: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    eyes: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    cloud_cover: float = 0.5
    cloud_scale: float = 1.0
    cloud_edge: float = 0.35
    cloud_albedo: float = 0.85
    cloud_detail: float = 0.6
    land_scale: float = 1.0
    land_share: float = 0.3
    ocean_albedo: float = 0.04
    land_albedo: float = 0.18
    contrast: float = 1.0
    haze: float = 0.5
    veil: float = 0.0
    terminator: float = 0.12
    limb: float = 0.35
    warp: float = 0.2
    bands: float = 0.3
    swirl: float = 0.0
    swirl_radius: float = 0.06
    glint: float = 0.0
    glint_power: float = 200.0


def draw_earth_look(
    rng: np.random.Generator,
    family: str,
    ranges: dict[str, tuple[float, float]],
) -> EarthLook:
    """An :class:`EarthLook` of ``family``: each parameter uniform in its range, a
    random bank slot of each kind, layer turns and offsets, cyclone centres."""
    values = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in sorted(ranges.items())}
    return EarthLook(
        family=family,
        coarse=int(rng.integers(len(earth_bank.COARSE_SLOTS))),
        fine=int(rng.integers(len(earth_bank.FINE_SLOTS))),
        turns=tuple(rng.uniform(0.0, 2 * np.pi, 2).tolist()),
        offsets=tuple(rng.random(4).tolist()),
        eyes=tuple(rng.normal(0.0, 0.04, 4).tolist()),
        **values,
    )


def _z(share: float) -> float:
    """The threshold, in spreads of a normal field, that ``share`` of it exceeds."""
    return NormalDist().inv_cdf(min(max(1.0 - share, 1e-3), 1.0 - 1e-3))


def _view_point(direction: np.ndarray, altitude_km: float, chart: dict) -> np.ndarray:
    """Chart coordinates of where the optical axis meets the Earth (or, missing it,
    of the nearest point of the limb)."""
    centre = direction * (EARTH_RADIUS_KM + altitude_km) / EARTH_RADIUS_KM
    d = np.array([0.0, 0.0, 1.0])
    b = float(d @ centre)
    disc = b * b - (float(centre @ centre) - 1.0)
    p = (b - np.sqrt(disc)) * d - centre if disc >= 0 and b > 0 else b * d - centre
    p = p / np.linalg.norm(p)
    a, bb, c = chart["chart_a"], chart["chart_b"], chart["chart_c"]
    return 2.0 * np.array([p @ a, p @ bb]) / (1.0 + p @ c)


def earth_uniforms(
    look: EarthLook, direction: np.ndarray, rotation: np.ndarray, altitude_km: float
) -> dict[str, np.ndarray]:
    """The randomised Earth shader's uniforms (float32-ready arrays, by name)."""
    chart = textures.earth_chart(direction, rotation)
    m, o = chart["layer_m"].copy(), chart["layer_o"].copy()
    for k, scale in enumerate((1.0 / look.land_scale, 1.0 / look.cloud_scale)):
        cs, sn = np.cos(look.turns[k]), np.sin(look.turns[k])
        turn = scale * np.array([[cs, -sn], [sn, cs]])
        m[k] = (turn @ m[k].reshape(2, 2)).ravel()
        o[k] = turn @ o[k] + np.asarray(look.offsets[2 * k : 2 * k + 2])
    view = _view_point(np.asarray(direction, dtype=np.float64), altitude_km, chart)
    eyes = np.concatenate([view + look.eyes[:2], view + np.asarray(look.eyes[2:])])
    return {
        **chart,
        "layer_m": m,
        "layer_o": o,
        "clouds": np.array(
            [_z(look.cloud_cover), look.cloud_edge, look.cloud_albedo, look.cloud_detail]
        ),
        "ground": np.array(
            [look.ocean_albedo, look.land_albedo, _z(look.land_share), look.contrast]
        ),
        "air": np.array([look.haze, look.veil, look.terminator, look.limb]),
        "flow": np.array([look.warp, look.bands, look.swirl, look.swirl_radius]),
        "eyes": eyes,
        "glint": np.array([look.glint, look.glint_power]),
    }


__all__ = [
    "FAMILIES",
    "FAMILY_RANGES",
    "HELDOUT_FAMILY",
    "PARAM_BOUNDS",
    "TRAINING_FAMILIES",
    "EarthLook",
    "draw_earth_look",
    "earth_uniforms",
]
