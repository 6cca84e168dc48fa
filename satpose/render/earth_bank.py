"""The texture bank of the randomised Earth: several coarse and fine slots, each from
its own seed and octave structure, made once per renderer (a fixed seed: every
renderer makes the same bank).

A coarse slot holds four periodic fields (RGBA): continents (fbm), ridged
multifractal noise (mountain chains, sharp coasts), big clouds (fbm) and a smooth
field that warps the fine layer. A fine slot holds fine clouds (fbm), their detail,
cellular noise (Worley F1: marine stratocumulus cells) and turbulence (``|2n - 1|``
summed over octaves). Each image picks one slot of each and places them with its
own scale, rotation and offset (:mod:`satpose.render.earth_look`); the shader warps
and combines the fields per family.

fbm and turbulence channels are standardised to mean 0.5 and spread
:data:`FIELD_STD`, the ridged one to :data:`RIDGED_STD`, so the shaders' thresholds
are in units of the spread whatever the slot.
"""

from __future__ import annotations

import numpy as np

from satpose.render.textures import value_noise

BANK_SEED = 20250311
SIZE = 1024
FIELD_STD = 0.11
RIDGED_STD = 0.15
#: Per coarse slot: (land cells, land octaves, land gain), (ridged cells, octaves),
#: (big-cloud cells, octaves, gain). Lattice cells of the first octave per period.
COARSE_SLOTS = (
    ((8, 6, 0.50), (6, 5), (24, 4, 0.50)),
    ((6, 7, 0.58), (8, 6), (16, 5, 0.55)),
    ((10, 5, 0.45), (5, 5), (32, 4, 0.45)),
)
#: Per fine slot: (fine cells, octaves, gain), (detail cells, octaves), Worley cells
#: per side, (turbulence cells, octaves).
FINE_SLOTS = (
    ((8, 5, 0.50), (64, 4), 28, (16, 4)),
    ((12, 5, 0.58), (48, 4), 40, (12, 5)),
    ((6, 6, 0.45), (80, 3), 20, (24, 4)),
)


def fbm(rng: np.random.Generator, cells: int, octaves: int, gain: float = 0.5) -> np.ndarray:
    """Periodic fractal value noise of side :data:`SIZE`: octave k has ``cells * 2**k``
    lattice cells per period and weight ``gain**k``."""
    out = np.zeros((SIZE, SIZE), dtype=np.float32)
    for k in range(octaves):
        out += np.float32(gain**k) * value_noise(rng, SIZE, cells * 2**k)
    return out


def ridged(rng: np.random.Generator, cells: int, octaves: int) -> np.ndarray:
    """Ridged multifractal noise: ``(1 - |2n - 1|)**2`` per octave, each octave
    weighted by the one before it (sharp crests that branch)."""
    out = np.zeros((SIZE, SIZE), dtype=np.float32)
    weight = np.ones((SIZE, SIZE), dtype=np.float32)
    for k in range(octaves):
        n = value_noise(rng, SIZE, cells * 2**k)
        ridge = (1.0 - np.abs(2.0 * n - 1.0)) ** 2
        ridge *= weight
        weight = np.clip(ridge * 2.0, 0.0, 1.0)
        out += np.float32(0.5**k) * ridge
    return out


def turbulence(rng: np.random.Generator, cells: int, octaves: int) -> np.ndarray:
    """``|2n - 1|`` summed over octaves (billowy, creased clouds)."""
    out = np.zeros((SIZE, SIZE), dtype=np.float32)
    for k in range(octaves):
        out += np.float32(0.5**k) * np.abs(2.0 * value_noise(rng, SIZE, cells * 2**k) - 1.0)
    return out


def worley(rng: np.random.Generator, cells: int) -> np.ndarray:
    """Periodic cellular noise in [0, 1]: distance to the nearest of one jittered
    point per grid cell (``cells`` per side), over the cell's side."""
    import cv2

    step = SIZE / cells
    grid = np.arange(cells) * step
    ys = (grid[:, None] + rng.random((cells, cells)) * step).astype(int) % SIZE
    xs = (grid[None, :] + rng.random((cells, cells)) * step).astype(int) % SIZE
    seeds = np.ones((SIZE, SIZE), np.uint8)
    seeds[ys.ravel(), xs.ravel()] = 0
    m = int(np.ceil(2 * step))  # wrap-around margin: the nearest point is closer than that
    wrapped = np.pad(seeds, m, mode="wrap")
    dist = cv2.distanceTransform(wrapped, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[m:-m, m:-m]
    return np.clip(dist / step, 0.0, 1.0).astype(np.float32)


def _standardised(x: np.ndarray, std: float) -> np.ndarray:
    return ((x - x.mean()) * (std / x.std()) + 0.5).astype(np.float32)


def coarse_slot(k: int) -> np.ndarray:
    """(SIZE, SIZE, 4) float32: land, ridged, big clouds, warp of coarse slot ``k``."""
    rng = np.random.default_rng([BANK_SEED, 1, k])
    (lc, lo, lg), (rc, ro), (cc, co, cg) = COARSE_SLOTS[k]
    return np.stack(
        [
            _standardised(fbm(rng, lc, lo, lg), FIELD_STD),
            _standardised(ridged(rng, rc, ro), RIDGED_STD),
            _standardised(fbm(rng, cc, co, cg), FIELD_STD),
            _standardised(fbm(rng, 4, 3), FIELD_STD),
        ],
        axis=-1,
    )


def fine_slot(k: int) -> np.ndarray:
    """(SIZE, SIZE, 4) float32: fine clouds, detail, cells, turbulence of fine slot ``k``."""
    rng = np.random.default_rng([BANK_SEED, 2, k])
    (fc, fo, fg), (dc, do), wc, (tc, to) = FINE_SLOTS[k]
    return np.stack(
        [
            _standardised(fbm(rng, fc, fo, fg), FIELD_STD),
            _standardised(fbm(rng, dc, do), FIELD_STD),
            worley(rng, wc),
            _standardised(turbulence(rng, tc, to), FIELD_STD),
        ],
        axis=-1,
    )


__all__ = [
    "COARSE_SLOTS",
    "FIELD_STD",
    "FINE_SLOTS",
    "RIDGED_STD",
    "SIZE",
    "coarse_slot",
    "fbm",
    "fine_slot",
    "ridged",
    "turbulence",
    "worley",
]
