"""Pre-computed noise textures for the shaders: the foil's wrinkles and the Earth's
land and clouds.

A software rasteriser pays for every hash of per-pixel procedural noise; one
bilinear texture fetch of the same noise, computed once per renderer, is several
times cheaper. The textures hold periodic value noise (random lattice values,
smoothstep-interpolated, as the GLSL ``vnoise``), summed over octaves like the
shaders' ``fbm``, and each channel is rescaled to the mean and spread that the 3-D
noise evaluated on the spacecraft and on the Earth's sphere has (measured over
2*10^5 random points), so the shaders' thresholds keep their meaning. Everything
is drawn from a fixed seed: every renderer makes the same textures.
"""

from __future__ import annotations

import numpy as np

TEXTURE_SEED = 20240611
#: Earth bank: side (texels) and, per texture, its two layers: lattice cells of the
#: first octave per period, octaves, and the mean and standard deviation of the 3-D
#: fbm the Earth shader evaluated before. The first texture holds the land (2.5
#: lattice cells per Earth radius) and the big clouds (3 times finer), the second
#: the fine clouds (70 per radius) and their detail (8 times finer): one fetch each.
EARTH_SIZE = 1024
EARTH_CELLS = 8
EARTH_BANK = (
    ((8, 6, 0.5164, 0.1165), (24, 4, 0.4689, 0.1084)),
    ((8, 5, 0.4836, 0.1070), (64, 4, 0.4842, 0.1066)),
)
#: Foil wrinkles: side (texels), lattice cells per period of the two octaves (9 and
#: 27 cells per metre over a period of 16/9 m, larger than the spacecraft), and the
#: spread of the 3-D noise on the body's faces.
#: The chart: lattice cells of each Earth texture's first layer per Earth radius
#: (land; fine clouds), and a fixed turn of each so that they do not line up.
EARTH_SCALES = (2.5, 70.0)
EARTH_TURNS = (0.0, 2.3)
CRINKLE_SIZE = 512
CRINKLE_CELLS = (16, 48)
CRINKLE_PERIOD_M = 16.0 / 9.0
CRINKLE_STD = 0.21


def value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) float32 value noise, periodic over the square: uniform random
    values at ``cells`` x ``cells`` lattice points, smoothstep-interpolated."""
    lattice = rng.random((cells, cells), dtype=np.float32)
    t = (np.arange(size, dtype=np.float64) + 0.5) * cells / size
    i0 = np.floor(t).astype(np.int64)
    f = t - i0
    s = (f * f * (3.0 - 2.0 * f)).astype(np.float32)
    i0 %= cells
    i1 = (i0 + 1) % cells
    rows = lattice[:, i0] * (1.0 - s) + lattice[:, i1] * s  # (cells, size)
    return rows[i0, :] * (1.0 - s)[:, None] + rows[i1, :] * s[:, None]


def fbm(rng: np.random.Generator, size: int, cells: int, octaves: int) -> np.ndarray:
    """Periodic fractal value noise: octave k has ``cells * 2**k`` lattice cells per
    period and weight ``0.5**(k + 1)``."""
    out = np.zeros((size, size), dtype=np.float32)
    for k in range(octaves):
        out += np.float32(0.5 ** (k + 1)) * value_noise(rng, size, cells * 2**k)
    return out


def _standardised(x: np.ndarray, mean: float, std: float) -> np.ndarray:
    return ((x - x.mean()) * (std / x.std()) + mean).astype(np.float32)


def earth_bank() -> list[np.ndarray]:
    """The Earth's textures (:data:`EARTH_BANK`): each (EARTH_SIZE, EARTH_SIZE, 2)
    float32, two independent periodic fbm fields."""
    rng = np.random.default_rng([TEXTURE_SEED, 1])
    return [
        np.stack(
            [
                _standardised(fbm(rng, EARTH_SIZE, cells, octaves), mean, std)
                for cells, octaves, mean, std in layers
            ],
            axis=-1,
        )
        for layers in EARTH_BANK
    ]


def crinkle_map() -> np.ndarray:
    """(CRINKLE_SIZE, CRINKLE_SIZE, 4) float32: three independent zero-mean wrinkle
    fields (the normal's tilt per axis, two octaves) and an unused channel."""
    rng = np.random.default_rng([TEXTURE_SEED, 2])
    a, b = CRINKLE_CELLS
    chans = [
        value_noise(rng, CRINKLE_SIZE, a) + 0.5 * value_noise(rng, CRINKLE_SIZE, b)
        for _ in range(3)
    ]
    out = [_standardised(c, 0.0, CRINKLE_STD) for c in chans]
    return np.stack([*out, np.zeros_like(out[0])], axis=-1)


def earth_chart(direction: np.ndarray, rotation: np.ndarray) -> dict[str, np.ndarray]:
    """Uniforms placing the Earth's texture bank: the stereographic chart about the
    point below the camera (axes north and east) and, per layer, the matrix and
    offset from chart to texture coordinates (the offsets follow the point's
    latitude and longitude, so each image sees another part of the bank)."""
    c = -np.asarray(direction, dtype=np.float64)
    c /= np.linalg.norm(c)
    axis = rotation[:, 2]  # the Earth's rotation axis, camera frame
    a = axis - np.dot(axis, c) * c
    if np.linalg.norm(a) < 1e-6:  # straight above a pole
        a = rotation[:, 0] - np.dot(rotation[:, 0], c) * c
    a /= np.linalg.norm(a)
    b = np.cross(c, a)
    fixed = rotation.T @ c
    lon, lat = np.arctan2(fixed[1], fixed[0]), np.arcsin(np.clip(fixed[2], -1.0, 1.0))
    m, o = [], []
    for k, (scale, turn) in enumerate(zip(EARTH_SCALES, EARTH_TURNS, strict=True)):
        f = scale / EARTH_CELLS
        cs, sn = np.cos(turn), np.sin(turn)
        m.append([f * cs, -f * sn, f * sn, f * cs])
        o.append([f * lon * np.cos(lat) + 0.37 * k, f * lat + 0.61 * k])
    return {
        "chart_c": c,
        "chart_a": a,
        "chart_b": b,
        "earth_axis": axis,
        "layer_m": np.array(m),
        "layer_o": np.array(o),
    }


__all__ = ["crinkle_map", "earth_bank", "earth_chart", "fbm", "value_noise"]
