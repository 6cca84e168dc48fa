"""Image files: the suffixes satpose reads, listing them, decoding to 8-bit gray,
and PNG / JPEG headers read without decoding.

OpenCV is imported inside :func:`read_gray`, so importing this module stays light.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def is_image_file(path: Path) -> bool:
    """Whether ``path``'s suffix (any case) is one of :data:`IMAGE_SUFFIXES`."""
    return path.suffix.lower() in IMAGE_SUFFIXES


class ImageReadError(SatposeError):
    """An image file that cannot be used: missing, not an image, damaged or truncated."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: cannot read image ({reason})")
        self.path, self.reason = str(path), reason


def read_gray(path: Path) -> np.ndarray:
    """An 8-bit grayscale image; :class:`ImageReadError` naming the file when it is
    missing, not an image, or a PNG / JPEG without its end marker (truncated: libjpeg
    would decode it, grey below the cut, with only a warning)."""
    import cv2

    try:
        header = read_image_header(path)
    except FileNotFoundError:
        raise ImageReadError(path, "missing") from None
    except IsADirectoryError:
        raise ImageReadError(path, "a folder, not an image") from None
    except OSError as e:
        raise ImageReadError(path, e.strerror or str(e)) from None
    except ValueError as e:
        raise ImageReadError(path, str(e)) from None
    if header is not None and not header.complete:
        raise ImageReadError(path, f"truncated {header.format.upper()}: no end marker")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ImageReadError(path, "not an image, or damaged")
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


# --- headers ---------------------------------------------------------------------------
# Hand-written because OpenCV has no header-only reader (and Pillow is not a
# dependency): reading a few bytes of each PNG / JPEG gives its size, channels,
# bit depth and whether the file ends with its end marker, for every image in
# milliseconds, without decoding it.

_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels (palette: colour)
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class ImageHeader:
    format: str
    width: int
    height: int
    channels: int
    bit_depth: int
    complete: bool  # the file ends with the format's end marker


def read_image_header(path: str | Path) -> ImageHeader | None:
    """Size, channels and bit depth of a PNG or JPEG from its header, and whether
    its end marker is present. None for other formats; ValueError for a PNG / JPEG
    whose header is damaged."""
    with open(path, "rb") as f:
        head = f.read(32)
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - 64))
        tail = f.read()
        if head.startswith(_PNG_SIG):
            if len(head) < 26 or head[12:16] != b"IHDR":
                raise ValueError("PNG header is damaged")
            w, h, depth, ctype = struct.unpack(">IIBB", head[16:26])
            if ctype not in _PNG_CHANNELS:
                raise ValueError(f"PNG colour type {ctype} is invalid")
            return ImageHeader("png", w, h, _PNG_CHANNELS[ctype], depth, tail.endswith(_PNG_END))
        if head.startswith(b"\xff\xd8"):
            f.seek(2)
            while True:
                b = f.read(1)
                while b == b"\xff":  # fill bytes before a marker
                    b = f.read(1)
                if not b:
                    raise ValueError("JPEG ends before its frame header")
                marker = b[0]
                if marker == 0xD8 or 0xD0 <= marker <= 0xD7 or marker == 0x01:
                    continue  # markers without a length
                seg = f.read(2)
                if len(seg) < 2:
                    raise ValueError("JPEG ends before its frame header")
                (length,) = struct.unpack(">H", seg)
                if marker in _JPEG_SOF:
                    sof = f.read(6)
                    if len(sof) < 6:
                        raise ValueError("JPEG frame header is cut off")
                    depth, h, w, nc = struct.unpack(">BHHB", sof)
                    return ImageHeader("jpeg", w, h, nc, depth, b"\xff\xd9" in tail)
                if length < 2:
                    raise ValueError("JPEG segment length is invalid")
                f.seek(length - 2, 1)
    suffix = os.path.splitext(path)[1].lower()
    if suffix in (".jpg", ".jpeg", ".png"):
        raise ValueError(f"not a {'PNG' if suffix == '.png' else 'JPEG'} file (bad signature)")
    return None


__all__ = [
    "IMAGE_SUFFIXES",
    "ImageHeader",
    "ImageReadError",
    "is_image_file",
    "list_images",
    "read_gray",
    "read_image_header",
]
