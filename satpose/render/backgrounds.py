"""Backgrounds without the spacecraft (``satpose render OUT --backgrounds N``): the
Earth or the starry sky of an appearance, through the dataset's camera and camera
effects, as 8-bit grayscale PNGs for background-swap augmentation at training time.

``OUT/backgrounds/bgNNNNNN.png`` (the dataset's size) and ``backgrounds.json``
(filename, background, Earth family per image). Image ``i`` comes from
``image_rng(seed, "backgrounds", i)`` alone, so a rerun resumes and a larger ``N``
adds images without changing the first ones.
"""

from __future__ import annotations

import json
from pathlib import Path

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_bytes, atomic_write_text
from satpose.geometry import Camera
from satpose.locks import locked_dataset
from satpose.render.appearance import Appearance, draw_scene, load_appearance
from satpose.render.scene import image_rng

FOLDER = "backgrounds"
INDEX = "backgrounds.json"
STATE = ".backgrounds.json"
SPLIT = "backgrounds"


def _name(i: int) -> str:
    return f"bg{i + 1:06d}.png"


def _check_state(folder: Path, state: dict, overwrite: bool) -> None:
    """Refuse a folder holding backgrounds of other parameters (unless ``overwrite``)."""
    path = folder / STATE
    if path.is_file() and not overwrite:
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = None
        if old != state:
            raise SatposeError(
                f"{folder}: holds backgrounds rendered with other parameters ({path}); "
                "pass --overwrite to render them again"
            )
    elif path.is_file():  # overwrite: everything again
        for f in folder.glob("bg*.png"):
            f.unlink()
    atomic_write_text(path, json.dumps(state, indent=1) + "\n")


@locked_dataset
def render_backgrounds(
    out: Path,
    n: int,
    *,
    layout: str = "speed",
    size: tuple[int, int] = (1920, 1200),
    seed: int = 0,
    appearance: str | Path | Appearance = "random",
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Render ``n`` backgrounds of ``appearance`` into ``out/backgrounds``; return it."""
    import cv2
    import numpy as np

    look = load_appearance(appearance)
    if n < 0:
        raise SatposeError(f"--backgrounds {n}: must not be negative")
    if layout not in ("speed", "speedplus"):
        raise SatposeError(f"unknown layout {layout!r} (expected 'speed' or 'speedplus')")
    camera = (Camera.speed() if layout == "speed" else Camera.speedplus()).scaled(*size)
    folder = Path(out) / FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    state = {"layout": layout, "size": list(size), "seed": int(seed), "appearance": look.to_dict()}
    _check_state(folder, state, overwrite)
    scenes = [draw_scene(image_rng(seed, SPLIT, i), camera, look) for i in range(n)]
    todo = [i for i in range(n) if not (folder / _name(i)).is_file()]
    if todo:
        from tqdm import tqdm

        from satpose.render.camera_effects import apply_camera_effects
        from satpose.render.renderer import Renderer

        renderer = Renderer(camera)
        try:
            for i in tqdm(todo, desc="backgrounds", unit="img", disable=not progress):
                layers = renderer.sky_layers(scenes[i])
                image = apply_camera_effects(layers, scenes[i], camera, renderer.work)
                ok, png = cv2.imencode(".png", np.ascontiguousarray(image))
                if not ok:  # pragma: no cover - OpenCV encodes any 8-bit gray image
                    raise SatposeError(f"{folder / _name(i)}: could not encode the image")
                atomic_write_bytes(folder / _name(i), png.tobytes())
        finally:
            renderer.release()
    index = [
        {"filename": _name(i), "background": s.background, "earth_family": s.earth_family}
        for i, s in enumerate(scenes)
    ]
    atomic_write_text(folder / INDEX, json.dumps(index, indent=1) + "\n")
    return folder


__all__ = ["FOLDER", "INDEX", "render_backgrounds"]
