"""Image files: the suffixes satpose reads, listing them, decoding to 8-bit gray.

OpenCV is imported inside :func:`read_gray`, so importing this module stays light.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def is_image_file(path: Path) -> bool:
    """Whether ``path``'s suffix (any case) is one of :data:`IMAGE_SUFFIXES`."""
    return path.suffix.lower() in IMAGE_SUFFIXES


def read_gray(path: Path) -> np.ndarray:
    """An 8-bit grayscale image; SatposeError naming the file when it cannot be read."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise SatposeError(f"{path}: cannot read image (missing or not an image)")
    return img


def list_images(paths: Sequence[Path]) -> list[Path]:
    """Image files from files and folders (folders: their images, sorted by name)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if is_image_file(f))
            if not found:
                raise SatposeError(f"{p}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise SatposeError(f"{p}: no such file or folder")
    return out


__all__ = ["IMAGE_SUFFIXES", "is_image_file", "list_images", "read_gray"]
