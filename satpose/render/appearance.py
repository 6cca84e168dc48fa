"""Appearances: how the images of ``satpose render`` look, by name or from a YAML file.

- ``speed``: the fixed SPEED-like look (one Earth, one foil, the paper's camera);
  its images are those satpose rendered before appearances existed.
- ``random``: the training appearance. Per image, an Earth family (``value``,
  ``ridged``, ``swirl``, ``haze``) with its parameters, the spacecraft's materials,
  the light and the camera are drawn from ranges.
- ``heldout``: only the held-out Earth family (``cells``) and the held-out
  material ranges (dark, glossy, finely wrinkled foil), which ``random`` never
  draws: for measuring generalisation.

A YAML file ``extends`` one of them (default ``random``) and overrides keys;
any unknown key, unknown family, inverted range or probability outside [0, 1] is a
one-line :class:`SatposeError` naming the key. docs/rendering.md lists every key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from satpose.errors import SatposeError
from satpose.geometry import Camera
from satpose.render.earth_look import (
    FAMILIES,
    FAMILY_RANGES,
    HELDOUT_FAMILY,
    PARAM_BOUNDS,
    TRAINING_FAMILIES,
    draw_earth_look,
)
from satpose.render.scene import SYNTHETIC, Look, SceneParams, sample_scene

Range = tuple[float, float]

#: Spacecraft keys and their bounds, and the Look field each sets.
SPACECRAFT_KEYS: dict[str, tuple[Range, str]] = {
    "foil_albedo": ((0.0, 1.0), "mli_albedo"),
    "foil_specular": ((0.0, 5.0), "mli_specular"),
    "foil_shininess": ((1.0, 2000.0), "mli_shininess"),
    "crinkle": ((0.0, 2.0), "mli_crinkle"),
    "crinkle_scale": ((0.1, 10.0), "crinkle_scale"),
    "panel_albedo": ((0.0, 1.0), "solar_albedo"),
    "panel_specular": ((0.0, 5.0), "solar_specular"),
    "panel_shininess": ((1.0, 5000.0), "solar_shininess"),
    "rod_albedo": ((0.0, 1.0), "rod_albedo"),
    "structure_albedo": ((0.0, 1.0), "structure_albedo"),
}
#: Light and camera keys: a range's bounds, or None for a probability.
LIGHT_KEYS: dict[str, Range | None] = {
    "sun_intensity": (0.0, 5.0),
    "earthshine": (0.0, 5.0),  # times the Earth-albedo light of the fixed look
    "ambient": (0.0, 1.0),  # uniform light added on the spacecraft
    "glare_probability": None,
    "glare": (0.0, 2.0),
}
CAMERA_KEYS: dict[str, Range | None] = {
    "exposure_probability": None,
    "exposure": (0.05, 20.0),  # drawn log-uniformly
    "noise_var": (0.0, 0.1),  # [0, 1] scale
    "blur_sigma": (0.0, 10.0),  # px at 1920 wide
    "jpeg_probability": None,
    "jpeg_quality": (1.0, 100.0),
    "vignette_probability": None,
    "vignette": (0.0, 1.0),
}

#: The named material sets: ``standard`` for training, ``heldout`` disjoint from it
#: in every range.
MATERIALS: dict[str, dict[str, Range]] = {
    "standard": {
        "foil_albedo": (0.4, 0.85),
        "foil_specular": (0.5, 1.8),
        "foil_shininess": (8.0, 60.0),
        "crinkle": (0.1, 0.55),
        "crinkle_scale": (0.6, 1.8),
        "panel_albedo": (0.02, 0.1),
        "panel_specular": (0.4, 1.4),
        "panel_shininess": (100.0, 500.0),
        "rod_albedo": (0.5, 0.9),
        "structure_albedo": (0.2, 0.5),
    },
    "heldout": {
        "foil_albedo": (0.18, 0.36),
        "foil_specular": (2.0, 3.0),
        "foil_shininess": (80.0, 160.0),
        "crinkle": (0.6, 0.8),
        "crinkle_scale": (2.0, 2.6),
        "panel_albedo": (0.12, 0.18),
        "panel_specular": (1.5, 2.2),
        "panel_shininess": (30.0, 80.0),
        "rod_albedo": (0.25, 0.45),
        "structure_albedo": (0.55, 0.7),
    },
}
LIGHT: dict[str, Any] = {
    "sun_intensity": (0.7, 1.35),
    "earthshine": (0.4, 1.8),
    "ambient": (0.0, 0.03),
    "glare_probability": 0.25,
    "glare": (0.05, 0.3),
}
CAMERA: dict[str, Any] = {
    "exposure_probability": 0.8,
    "exposure": (0.6, 1.6),
    "noise_var": (0.0005, 0.005),
    "blur_sigma": (0.3, 1.8),
    "jpeg_probability": 0.35,
    "jpeg_quality": (35.0, 90.0),
    "vignette_probability": 0.4,
    "vignette": (0.05, 0.4),
}


@dataclass(frozen=True)
class Appearance:
    """How the images look: fixed (``randomised`` False: the ``speed`` look) or drawn
    per image from these weights and ranges."""

    name: str
    randomised: bool = True
    earth_share: float = 0.5  # share of images with the Earth in view
    families: dict[str, float] = field(default_factory=dict)  # Earth family: weight
    earth_ranges: dict[str, dict[str, Range]] = field(default_factory=dict)  # per family
    spacecraft: dict[str, Range] = field(default_factory=dict)
    light: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready form (ranges as lists), as a manifest records it."""

        def plain(v: Any) -> Any:
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            return list(v) if isinstance(v, tuple) else v

        return plain(self.__dict__.copy())


SPEED = Appearance("speed", randomised=False)
RANDOM = Appearance(
    "random",
    earth_share=0.6,
    families={f: 1.0 for f in TRAINING_FAMILIES},
    earth_ranges={f: dict(FAMILY_RANGES[f]) for f in TRAINING_FAMILIES},
    spacecraft=dict(MATERIALS["standard"]),
    light=dict(LIGHT),
    camera=dict(CAMERA),
)
HELDOUT = replace(
    RANDOM,
    name="heldout",
    families={HELDOUT_FAMILY: 1.0},
    earth_ranges={HELDOUT_FAMILY: dict(FAMILY_RANGES[HELDOUT_FAMILY])},
    spacecraft=dict(MATERIALS["heldout"]),
)
APPEARANCES: dict[str, Appearance] = {a.name: a for a in (SPEED, RANDOM, HELDOUT)}


# -- reading a configuration --------------------------------------------------------------
def _fail(source: str, key: str, problem: str) -> SatposeError:
    return SatposeError(f"appearance {source}: {key}: {problem}")


def _number(v: Any, source: str, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _fail(source, key, f"expected a number, got {v!r}")
    return float(v)


def _range(v: Any, bounds: Range, source: str, key: str) -> Range:
    """A ``[min, max]`` list (or one number: a fixed value) within ``bounds``."""
    if isinstance(v, list | tuple):
        if len(v) != 2:
            raise _fail(source, key, f"expected [min, max], got {list(v)!r}")
        lo, hi = (_number(x, source, key) for x in v)
    else:
        lo = hi = _number(v, source, key)
    if lo > hi:
        raise _fail(source, key, f"range min {lo:g} > max {hi:g}")
    if lo < bounds[0] or hi > bounds[1]:
        raise _fail(source, key, f"[{lo:g}, {hi:g}] is outside [{bounds[0]:g}, {bounds[1]:g}]")
    return (lo, hi)


def _probability(v: Any, source: str, key: str) -> float:
    p = _number(v, source, key)
    if not 0.0 <= p <= 1.0:
        raise _fail(source, key, f"{p:g} is not a probability in [0, 1]")
    return p


def _mapping(v: Any, source: str, key: str) -> dict:
    if not isinstance(v, dict):
        raise _fail(source, key, f"expected a mapping, got {type(v).__name__}")
    return v


def _unknown(k: Any, known, source: str, key: str, what: str = "key") -> SatposeError:
    return _fail(
        source, f"{key}.{k}" if key else str(k), f"unknown {what} (known: {', '.join(known)})"
    )


def _section(v: Any, keys: dict, base: dict, source: str, key: str) -> dict[str, Any]:
    """Light or camera: ``base`` with the ranges and probabilities of ``v``."""
    out = dict(base)
    for k, x in _mapping(v, source, key).items():
        if k not in keys:
            raise _unknown(k, keys, source, key)
        bounds = keys[k]
        name = f"{key}.{k}"
        out[k] = (
            _probability(x, source, name) if bounds is None else _range(x, bounds, source, name)
        )
    return out


def _spacecraft(v: Any, base: dict, source: str) -> dict[str, Range]:
    if isinstance(v, str):
        if v not in MATERIALS:
            raise _unknown(v, MATERIALS, source, "spacecraft", "material set")
        return dict(MATERIALS[v])
    out = dict(base)
    for k, x in _mapping(v, source, "spacecraft").items():
        if k not in SPACECRAFT_KEYS:
            raise _unknown(k, SPACECRAFT_KEYS, source, "spacecraft")
        out[k] = _range(x, SPACECRAFT_KEYS[k][0], source, f"spacecraft.{k}")
    return out


def _families(v: Any, source: str) -> dict[str, float]:
    if isinstance(v, list):
        v = {f: 1.0 for f in v}
    out = {}
    for f, w in _mapping(v, source, "earth.families").items():
        if f not in FAMILIES:
            raise _unknown(f, FAMILIES, source, "earth.families", "Earth family")
        out[f] = _number(w, source, f"earth.families.{f}")
        if out[f] < 0:
            raise _fail(source, f"earth.families.{f}", f"weight {out[f]:g} is negative")
    if not out or sum(out.values()) <= 0:
        raise _fail(source, "earth.families", "needs at least one family of positive weight")
    return out


def _earth(v: Any, base: Appearance, source: str) -> tuple[dict, dict]:
    v = _mapping(v, source, "earth")
    for k in v:
        if k not in ("families", "ranges"):
            raise _unknown(k, ("families", "ranges"), source, "earth")
    families = _families(v["families"], source) if "families" in v else dict(base.families)
    ranges = {f: dict(base.earth_ranges.get(f, FAMILY_RANGES[f])) for f in families}
    for f, params in _mapping(v.get("ranges", {}), source, "earth.ranges").items():
        if f not in FAMILIES:
            raise _unknown(f, FAMILIES, source, "earth.ranges", "Earth family")
        if f not in ranges:
            raise _fail(source, f"earth.ranges.{f}", "is not one of earth.families")
        for k, x in _mapping(params, source, f"earth.ranges.{f}").items():
            if k not in PARAM_BOUNDS:
                raise _unknown(k, PARAM_BOUNDS, source, f"earth.ranges.{f}")
            ranges[f][k] = _range(x, PARAM_BOUNDS[k], source, f"earth.ranges.{f}.{k}")
    return families, ranges


TOP_KEYS = ("name", "extends", "earth_share", "earth", "spacecraft", "light", "camera")


def parse_appearance(data: dict[str, Any], source: str, default_name: str) -> Appearance:
    """The appearance a configuration mapping describes (see the module docstring)."""
    data = _mapping(data, source, "(top level)")
    for k in data:
        if k not in TOP_KEYS:
            raise _unknown(k, TOP_KEYS, source, "")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise _fail(source, "name", f"expected a non-empty string, got {name!r}")
    extends = data.get("extends", "random")
    if extends not in APPEARANCES:
        raise _unknown(extends, APPEARANCES, source, "extends", "appearance")
    base = APPEARANCES[extends]
    if not base.randomised:
        extra = sorted(set(data) - {"name", "extends"})
        if extra:
            raise _fail(source, extra[0], f"extends: {extends} is fixed and takes no other keys")
        return replace(base, name=name)
    families, ranges = base.families, base.earth_ranges
    if "earth" in data:
        families, ranges = _earth(data["earth"], base, source)
    share = base.earth_share
    if "earth_share" in data:
        share = _probability(data["earth_share"], source, "earth_share")
    return Appearance(
        name=name,
        earth_share=share,
        families=families,
        earth_ranges=ranges,
        spacecraft=_spacecraft(data.get("spacecraft", {}), base.spacecraft, source),
        light=_section(data.get("light", {}), LIGHT_KEYS, base.light, source, "light"),
        camera=_section(data.get("camera", {}), CAMERA_KEYS, base.camera, source, "camera"),
    )


def load_appearance(spec: str | Path | Appearance) -> Appearance:
    """A built-in appearance by name, or one from a YAML file."""
    if isinstance(spec, Appearance):
        return spec
    if str(spec) in APPEARANCES:
        return APPEARANCES[str(spec)]
    path = Path(spec)
    if path.suffix.lower() not in (".yaml", ".yml") and not path.is_file():
        raise SatposeError(
            f"unknown appearance {str(spec)!r} (expected {', '.join(APPEARANCES)} or a YAML file)"
        )
    import yaml

    from satpose.fileio import read_text

    try:
        data = yaml.safe_load(read_text(path))
    except yaml.YAMLError as e:
        raise SatposeError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    return parse_appearance({} if data is None else data, str(path), path.stem)


# -- drawing one image's look -------------------------------------------------------------
def _u(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1]))


def _maybe(rng: np.random.Generator, p: float, r: Range, off: float = 0.0) -> float:
    return _u(rng, r) if rng.random() < p else off


def draw_scene(
    rng: np.random.Generator, camera: Camera, appearance: Appearance, look: Look = SYNTHETIC
) -> SceneParams:
    """The scene of one image: :func:`sample_scene` (the ``speed`` appearance, and any
    look without an Earth such as the lightbox, stop there), then the appearance's
    materials, light, camera and Earth drawn from the same generator."""
    scene = sample_scene(rng, camera, look, appearance.earth_share)
    if not appearance.randomised or not look.earth:
        return scene
    mats = {SPACECRAFT_KEYS[k][1]: _u(rng, r) for k, r in appearance.spacecraft.items()}
    cam, light = appearance.camera, appearance.light
    new_look = replace(
        look, **mats, noise_var=_u(rng, cam["noise_var"]), blur_sigma=_u(rng, cam["blur_sigma"])
    )
    lo, hi = np.log(cam["exposure"])
    exposure = (
        float(np.exp(rng.uniform(lo, hi))) if rng.random() < cam["exposure_probability"] else 1.0
    )
    earth_look = None
    if scene.earth is not None:
        names = list(appearance.families)
        w = np.array([appearance.families[f] for f in names])
        family = names[int(rng.choice(len(names), p=w / w.sum()))]
        earth_look = draw_earth_look(rng, family, appearance.earth_ranges[family])
    return replace(
        scene,
        look=new_look,
        sun_intensity=_u(rng, light["sun_intensity"]),
        ambient=scene.ambient * _u(rng, light["earthshine"]) + _u(rng, light["ambient"]),
        glare=_maybe(rng, light["glare_probability"], light["glare"]),
        exposure=exposure,
        vignette=_maybe(rng, cam["vignette_probability"], cam["vignette"]),
        jpeg_quality=round(_maybe(rng, cam["jpeg_probability"], cam["jpeg_quality"])),
        earth_look=earth_look,
    )


__all__ = [
    "APPEARANCES",
    "HELDOUT",
    "MATERIALS",
    "RANDOM",
    "SPEED",
    "Appearance",
    "draw_scene",
    "load_appearance",
    "parse_appearance",
]
