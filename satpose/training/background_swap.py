"""Background swap: the spacecraft of a training image (or crop) composited over
another background, by its mask.

The networks otherwise learn the one Earth of their training renders (its clouds,
its ocean, its limb), and then box the clouds of another. The renderer writes every
spacecraft's mask, so at training time the pixels outside the mask can be replaced
by a background of another look: ``satpose render OUT --backgrounds N`` renders
Earths and star fields without the spacecraft (``OUT/backgrounds/``), any folder of
8-bit gray images of the dataset's size (or resized to it) will do. With probability
``data.augment.background_p`` an item's background is swapped: for a whole image the
background image itself, for a crop the same window of it (so its scale matches).
The mask is feathered by a pixel, so the spacecraft's anti-aliased edge blends into
the new background rather than keeping a rim of the old one.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError


class BackgroundBank:
    """The images of a background folder, read when first drawn (a few kept)."""

    def __init__(self, folder: Path) -> None:
        from satpose.data.images import list_images

        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise SatposeError(f"{self.folder}: no such background folder (data.backgrounds)")
        self.paths = list_images([self.folder])
        if not self.paths:
            raise SatposeError(
                f"{self.folder}: no background images (satpose render --backgrounds)"
            )
        self._read = lru_cache(maxsize=64)(self._read_one)

    def __len__(self) -> int:
        return len(self.paths)

    def _read_one(self, i: int, width: int, height: int) -> np.ndarray:
        import cv2

        from satpose.data.images import read_gray

        img = read_gray(self.paths[i])
        if img.shape != (height, width):
            img = cv2.resize(img, (width, height), interpolation=cv2.INTER_AREA)
        return img

    def draw(self, rng: np.random.Generator, size: tuple[int, int]) -> np.ndarray:
        """A background of ``size`` (W, H), 8-bit, drawn with ``rng``."""
        return self._read(int(rng.integers(len(self.paths))), int(size[0]), int(size[1]))


def _alpha(mask: np.ndarray) -> np.ndarray:
    """The spacecraft's weight in [0, 1] from an 8-bit mask, feathered by a pixel."""
    import cv2

    return cv2.GaussianBlur((mask > 127).astype(np.float32), (3, 3), 0.7)


def composite(fg: np.ndarray, mask: np.ndarray, bg: np.ndarray) -> np.ndarray:
    """``fg`` where the (feathered) mask is, ``bg`` elsewhere; 8-bit in and out."""
    a = _alpha(mask)
    out = a * fg.astype(np.float32) + (1.0 - a) * bg.astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def swap_image(
    img: np.ndarray, mask: np.ndarray, bank: BackgroundBank, rng: np.random.Generator
) -> np.ndarray:
    """A whole training image over a background of the bank."""
    h, w = img.shape
    return composite(img, mask, bank.draw(rng, (w, h)))


def swap_crop(
    crop: np.ndarray,
    mask: np.ndarray,
    window,
    size: tuple[int, int],
    bank: BackgroundBank,
    rng: np.random.Generator,
) -> np.ndarray:
    """A training crop (cut by the :class:`~satpose.geometry.CropTransform` ``window``
    from an image of ``size`` (W, H)) over the same window of a background."""
    from satpose.geometry import apply_crop

    return composite(crop, mask, apply_crop(bank.draw(rng, size), window))


__all__ = ["BackgroundBank", "composite", "swap_crop", "swap_image"]
