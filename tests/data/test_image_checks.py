"""Image checks before use: a truncated JPEG is an error (libjpeg alone would decode it
with a warning), and one pass over the headers names every unusable image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from satpose.data.images import ImageReadError, read_gray
from satpose.data.validate import check_images, describe_problems, same_aspect
from satpose.geometry import Camera


@pytest.fixture
def images(tmp_path):
    rng = np.random.default_rng(0)
    img = (rng.random((60, 96)) * 255).astype(np.uint8)
    good = tmp_path / "good.jpg"
    cv2.imwrite(str(good), img)
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    garbage = tmp_path / "garbage.jpg"
    garbage.write_bytes(b"\x00" * 100)
    square = tmp_path / "square.png"
    cv2.imwrite(str(square), img[:, :60])
    bmp = tmp_path / "colour.bmp"
    cv2.imwrite(str(bmp), np.dstack([img] * 3))
    return {"good": good, "cut": cut, "garbage": garbage, "square": square, "bmp": bmp}


def test_read_gray_refuses_a_truncated_jpeg_that_libjpeg_would_decode(images):
    assert cv2.imread(str(images["cut"]), cv2.IMREAD_GRAYSCALE) is not None  # grey below the cut
    with pytest.raises(ImageReadError, match=r"cut\.jpg: cannot read image \(truncated JPEG"):
        read_gray(images["cut"])
    with pytest.raises(ImageReadError, match="not a JPEG file") as err:
        read_gray(images["garbage"])
    assert err.value.path == str(images["garbage"])
    assert read_gray(images["good"]).shape == (60, 96)
    assert read_gray(images["bmp"]).ndim == 2  # colour is read as gray


def test_check_images_names_every_unusable_image(images, tmp_path):
    camera = Camera.speed().scaled(96, 60)  # 1.6:1, as the good image
    paths = [*images.values(), tmp_path / "missing.png"]
    problems = check_images(paths, camera)
    by_file = {p.file: p for p in problems}
    assert set(by_file) == {str(images[k]) for k in ("cut", "garbage", "square")} | {
        str(tmp_path / "missing.png")
    }
    assert by_file[str(images["cut"])].kind == "truncated_image"
    assert by_file[str(images["square"])].kind == "image_size"
    assert by_file[str(tmp_path / "missing.png")].kind == "missing_image"
    text = describe_problems(problems, limit=2)
    assert text.count("\n") == 2 and text.endswith("... and 2 more")


def test_same_aspect_allows_scaling_not_stretching():
    cam = Camera.speed()  # 1920 x 1200
    assert same_aspect((1920, 1200), cam) and same_aspect((480, 300), cam)
    assert same_aspect((481, 300), cam)  # a pixel of rounding
    assert not same_aspect((1920, 1080), cam) and not same_aspect((0, 0), cam)
