"""The appearances' contact sheet of docs/rendering.md: one daylit Earth image of each
family (the four of ``random``, then ``cells`` of ``heldout``), the fixed Earth of
``speed``, and a black sky of ``random`` and of ``heldout`` (its dark, glossy foil).

    python -m satpose.render.appearance_sheet docs/images/appearances.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

#: (appearance, family or "black", caption) per thumbnail, in order.
TILES = (
    ("random", "value", "random: value"),
    ("random", "ridged", "random: ridged"),
    ("random", "swirl", "random: swirl"),
    ("random", "haze", "random: haze"),
    ("heldout", "cells", "heldout: cells"),
    ("speed", "classic", "speed: classic Earth"),
    ("random", "black", "random: black sky"),
    ("heldout", "black", "heldout: black sky"),
)
SIZE, THUMB = (960, 600), (320, 200)


def _wanted(scene, family: str, q, r, dist_max: float = 14.0) -> bool:
    """A thumbnail worth showing: the family asked for, the Earth's day side, the
    spacecraft near enough to see (and, drawn after, an Earth of some contrast)."""
    if np.linalg.norm(r) > dist_max:
        return False
    if family == "black":
        return scene.earth is None
    if scene.earth_family != family:
        return False
    return float(np.dot(scene.sun, scene.earth.direction)) < -0.7  # sun behind the camera


def sheet(seed: int = 0) -> np.ndarray:
    """The contact sheet (8-bit gray, 2 rows of 4 thumbnails)."""
    import cv2

    from satpose.geometry import Camera
    from satpose.render.appearance import draw_scene, load_appearance
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.renderer import Renderer
    from satpose.render.scene import image_rng, sample_pose

    cam = Camera.speed().scaled(*SIZE)
    renderer = Renderer(cam)
    tiles = []
    for name, family, caption in TILES:
        look = load_appearance(name)
        for i in range(10_000):
            rng = image_rng(seed, f"sheet-{name}", i)
            q, r = sample_pose(rng, cam)
            scene = draw_scene(rng, cam, look)
            if not _wanted(scene, family, q, r):
                continue
            img = apply_camera_effects(renderer.layers(q, r, scene), scene, cam, renderer.work)
            if family == "black" or img.std() > 25:  # an Earth with clouds and land to show
                break
        img = cv2.resize(img, THUMB, interpolation=cv2.INTER_AREA)
        cv2.rectangle(img, (0, 0), (THUMB[0], 18), 0, -1)
        cv2.putText(img, caption, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, 255, 1, cv2.LINE_AA)
        tiles.append(img)
    renderer.release()
    rows = [np.hstack(tiles[k : k + 4]) for k in range(0, len(tiles), 4)]
    return np.vstack(rows)


def main(argv: list[str]) -> None:
    import cv2

    out = Path(argv[0] if argv else "appearances.png")
    cv2.imwrite(str(out), sheet(), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
