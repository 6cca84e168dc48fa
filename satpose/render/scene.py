"""Scenes: the look of each domain, and SPEED-like poses and lighting drawn from a seed.

Everything about one image comes from one ``numpy.random.Generator``; the dataset
writer seeds it from (seed, split, index), so any worker, shard or resumed run
draws the same scene for the same image.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from satpose.geometry import Camera, random_quaternions

if TYPE_CHECKING:
    from satpose.render.earth_look import EarthLook
    from satpose.spacecraft import Spacecraft

EARTH_RADIUS_KM = 6371.0
#: Distance to the spacecraft (m): SPEED's 12,000 training labels span 3.0-40.25 m,
#: median 9.7 m. A log-normal with that median, clipped to the range, matches it.
#: The range is for the body centre, 0.2 m inside SPEED's so that ||r|| (of the
#: body origin, 0.16 m away) stays within 3-40 m.
DISTANCE_RANGE = (3.2, 39.8)
DISTANCE_MEDIAN = 10.0
DISTANCE_LOG_SIGMA = 0.55
#: Share of images whose spacecraft may reach past the image edge (truncated).
TRUNCATED_SHARE = 0.04


@dataclass(frozen=True)
class Look:
    """Materials, lighting and camera effects of one image domain.

    Albedos and intensities are on the linear [0, 1] image scale before the
    camera effects; ``noise_var`` and ``blur_sigma`` are the paper's camera model
    (variance on the [0, 1] scale, sigma in pixels at 1920x1200).
    """

    name: str
    mli_albedo: float = 0.62
    mli_specular: float = 1.2
    mli_shininess: float = 24.0
    mli_crinkle: float = 0.35  # how strongly the foil's wrinkles tilt its normals
    crinkle_scale: float = 1.0  # wrinkles per metre, times the default (smaller wrinkles)
    solar_albedo: float = 0.045
    solar_specular: float = 0.8
    solar_shininess: float = 300.0
    rod_albedo: float = 0.75
    rod_specular: float = 1.0
    structure_albedo: float = 0.35
    blur_sigma: float = 1.0
    noise_var: float = 0.0022
    bloom: float = 0.0  # share of the blurred highlights added back (glare of bright foil)
    gamma: float = 1.0
    earth: bool = True  # may the Earth be behind the spacecraft
    stars: bool = True
    background_level: float = 0.0  # a dim lit room behind the target (lightbox)


#: SPEED's synthetic look: bright crinkled foil, dark glossy cells, sunlight,
#: Earth albedo, blur sigma 1 and noise variance 0.0022 (the paper's values).
SYNTHETIC = Look("synthetic")
#: A shifted domain for sim-to-real experiments, in the spirit of SPEED+'s
#: lightbox: one harsh lamp, stronger glare and bloom, duller foil, grainier
#: sensor, a faintly lit room instead of space, no Earth.
LIGHTBOX = Look(
    "lightbox",
    mli_albedo=0.32,
    mli_specular=1.6,
    mli_shininess=80.0,
    mli_crinkle=0.55,
    solar_albedo=0.08,
    solar_specular=1.2,
    solar_shininess=150.0,
    rod_albedo=0.55,
    rod_specular=2.0,
    structure_albedo=0.25,
    blur_sigma=0.7,
    noise_var=0.0045,
    bloom=0.45,
    gamma=0.8,
    earth=False,
    stars=False,
    background_level=0.035,
)
LOOKS: dict[str, Look] = {"synthetic": SYNTHETIC, "lightbox": LIGHTBOX}


@dataclass(frozen=True)
class Earth:
    """The Earth as seen from the spacecraft: unit direction to its centre in the
    camera frame, orbit altitude (km), and the rotation (3x3, Earth-fixed to
    camera) that decides which clouds face the camera."""

    direction: tuple[float, float, float]
    altitude_km: float
    rotation: tuple[float, ...]  # 9 numbers, row-major

    @property
    def angular_radius(self) -> float:
        """Apparent angular radius of the Earth (rad)."""
        return float(np.arcsin(EARTH_RADIUS_KM / (EARTH_RADIUS_KM + self.altitude_km)))


@dataclass(frozen=True)
class SceneParams:
    """Everything but the pose that decides one rendered image."""

    look: Look = SYNTHETIC
    sun: tuple[float, float, float] = (0.0, -0.5, -0.866)  # unit, camera frame, towards the sun
    sun_intensity: float = 1.0
    ambient: float = 0.06  # Earth albedo (or lamp-room) light on the spacecraft
    earth: Earth | None = None  # an Earth in view, None for a black sky
    earth_light_dir: tuple[float, float, float] = (0.0, 1.0, 0.0)  # where the albedo comes from
    exposure: float = 1.0
    glare: float = 0.0  # strength of a veiling glare from the lamp / sun side
    seed: int = 0  # stars, glare and sensor noise
    #: The randomised Earth's family and parameters (None: the fixed Earth of the
    #: ``speed`` appearance), used when ``earth`` is in view.
    earth_look: EarthLook | None = None
    vignette: float = 0.0  # darkening at the image corners (share lost there)
    jpeg_quality: int = 0  # JPEG compression artefacts of this quality (0: none)

    @property
    def background(self) -> str:
        return "earth" if self.earth is not None else "black"

    @property
    def earth_family(self) -> str | None:
        """The family of the Earth in view (``classic``: the fixed Earth), or None."""
        if self.earth is None:
            return None
        return "classic" if self.earth_look is None else self.earth_look.family


def split_code(split: str) -> int:
    """A stable integer for a split name (seeds must not depend on Python's hash)."""
    return zlib.crc32(split.encode("utf-8"))


def image_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The generator that decides image ``index`` of ``split``."""
    return np.random.default_rng([int(seed), split_code(split), int(index)])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    return _unit(rng.standard_normal(3))


def sample_distance(rng: np.random.Generator) -> float:
    """A SPEED-like distance (m): log-normal, median 10 m, within 3-40 m."""
    lo, hi = DISTANCE_RANGE
    while True:
        d = DISTANCE_MEDIAN * float(np.exp(DISTANCE_LOG_SIGMA * rng.standard_normal()))
        if lo <= d <= hi:
            return d


def sample_pose(
    rng: np.random.Generator, camera: Camera, spacecraft: Spacecraft | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A SPEED-like pose ``(q, r)`` of ``spacecraft`` (default Tango): attitude uniform
    on SO(3), distance log-normal (Tango: median 10 m, 3-40 m; another object's
    distances times its ``distance_scale``, so it fills the image alike), its centre at
    a random pixel that keeps its span in frame, except for a few images where it is
    truncated by the edge."""
    from satpose.geometry import backproject, matrix_from_quat

    if spacecraft is None:
        from satpose.spacecraft import builtin

        spacecraft = builtin("tango")
    span, body_centre = float(spacecraft.span), spacecraft.centre
    scale = spacecraft.distance_scale
    q = random_quaternions(1, rng)[0]
    dist = sample_distance(rng) * scale
    w, h = camera.width, camera.height
    # Keep the spacecraft's bounding circle in frame, except for a few images whose
    # centre may come within 0.3 of that radius of the edge (truncated).
    radius_px = np.array([camera.fx, camera.fy]) * span / dist
    keep = 0.3 if rng.random() < TRUNCATED_SHARE else 1.0
    mx, my = np.minimum(keep * radius_px, [w / 2 - 1, h / 2 - 1])
    u = rng.uniform(mx, w - 1 - mx)
    v = rng.uniform(my, h - 1 - my)
    ray = backproject(np.array([u, v]), np.array(1.0), camera)
    centre_cam = _unit(ray) * dist
    r = centre_cam - matrix_from_quat(q) @ body_centre
    return q, r


def sample_earth(rng: np.random.Generator, camera: Camera, in_view: bool) -> Earth:
    """The Earth from a 400-800 km orbit: behind the spacecraft (its centre within
    about 85 degrees of the optical axis, so the frame shows the disc or its limb)
    when ``in_view``, otherwise well outside the field of view."""
    altitude = rng.uniform(400.0, 800.0)
    radius = np.arcsin(EARTH_RADIUS_KM / (EARTH_RADIUS_KM + altitude))
    half_diag = np.arctan(np.hypot(camera.width / camera.fx, camera.height / camera.fy) / 2)
    if in_view:
        angle = rng.uniform(0.0, radius + 0.8 * half_diag)
    else:
        angle = rng.uniform(radius + half_diag + 0.1, np.pi)
    phi = rng.uniform(0, 2 * np.pi)
    direction = np.array([np.sin(angle) * np.cos(phi), np.sin(angle) * np.sin(phi), np.cos(angle)])
    from satpose.geometry import matrix_from_quat

    rot = matrix_from_quat(random_quaternions(1, rng)[0])
    return Earth(tuple(direction.tolist()), float(altitude), tuple(rot.ravel().tolist()))


def sample_scene(
    rng: np.random.Generator, camera: Camera, look: Look = SYNTHETIC, earth_share: float = 0.5
) -> SceneParams:
    """Lighting and background for one image of ``look``.

    The sun comes from anywhere on the camera's side of the target (so most images
    show lit faces, some are grazing or partly back-lit); with probability
    ``earth_share`` the Earth is in view, and the albedo of the Earth (in view or
    not) lights the target from the Earth's side.
    """
    while True:
        sun = _random_unit(rng)
        # z forward: the camera's side is z < 0; grazing and back light are rarer.
        if sun[2] < -0.2 or (sun[2] < 0.35 and rng.random() < 0.35):
            break
    exposure = float(np.exp(rng.normal(0.0, 0.15))) if rng.random() < 0.5 else 1.0
    glare = float(rng.uniform(0.05, 0.25)) if rng.random() < 0.15 else 0.0
    seed = int(rng.integers(0, 2**31 - 1))
    if look.earth:
        earth_in_view = rng.random() < earth_share
        earth = sample_earth(rng, camera, earth_in_view)
        # Albedo light: strongest when the sun lights the Earth's face we see.
        lit = 0.5 * (1.0 - float(np.dot(sun, earth.direction)))
        ambient = 0.02 + 0.12 * lit
        return SceneParams(
            look=look,
            sun=tuple(sun.tolist()),
            sun_intensity=float(rng.uniform(0.85, 1.15)),
            ambient=ambient,
            earth=earth if earth_in_view else None,
            earth_light_dir=earth.direction,
            exposure=exposure,
            glare=glare,
            seed=seed,
        )
    # Lightbox: one harsh lamp from the camera's side, dim room light.
    return SceneParams(
        look=look,
        sun=tuple(sun.tolist()),
        sun_intensity=float(rng.uniform(1.2, 1.6)),
        ambient=float(rng.uniform(0.01, 0.04)),
        earth=None,
        earth_light_dir=tuple(_random_unit(rng).tolist()),
        exposure=exposure,
        glare=float(rng.uniform(0.1, 0.4)) if rng.random() < 0.4 else 0.0,
        seed=seed,
    )


def with_look(scene: SceneParams, look: Look) -> SceneParams:
    """``scene`` with another domain's look."""
    return replace(scene, look=look)


__all__ = [
    "LIGHTBOX",
    "LOOKS",
    "SYNTHETIC",
    "Earth",
    "Look",
    "SceneParams",
    "image_rng",
    "sample_distance",
    "sample_earth",
    "sample_pose",
    "sample_scene",
    "split_code",
    "with_look",
]
