"""Synthetic SPEED / SPEED+ style data: a Tango-like model (or another spacecraft:
the built-in relay, a mesh file; :mod:`satpose.render.target`), an offscreen OpenGL
renderer, SPEED-like scenes and the dataset writer behind ``satpose render``.

moderngl is imported only when something renders, so importing this package is
cheap.
"""

from satpose.render.appearance import APPEARANCES, Appearance, draw_scene, load_appearance
from satpose.render.generate import render_dataset
from satpose.render.scene import LIGHTBOX, SYNTHETIC, Look, SceneParams, sample_pose, sample_scene


def __getattr__(name: str):
    # Renderer pulls in moderngl; load it on first use.
    if name in ("Renderer", "RenderLayers", "keypoint_visibility"):
        from satpose.render import renderer

        return getattr(renderer, name)
    raise AttributeError(name)


__all__ = [
    "APPEARANCES",
    "LIGHTBOX",
    "SYNTHETIC",
    "Appearance",
    "Look",
    "RenderLayers",
    "Renderer",
    "SceneParams",
    "draw_scene",
    "keypoint_visibility",
    "load_appearance",
    "render_dataset",
    "sample_pose",
    "sample_scene",
]
