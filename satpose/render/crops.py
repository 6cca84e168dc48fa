"""Training crops rendered directly, at the crop's own resolution.

From random weights the pose network's keypoint head learns only from very many
distinct views: far more than a set of full 960x600 renders a CPU can make and decode.
Rendering only the window about the spacecraft (the renderer's camera shifted onto
it, :meth:`~satpose.render.Renderer.use_camera`) costs a fraction of a full frame, so
crops are rendered directly into shards (:mod:`satpose.data.crops`) about the
jittered true box of SPEED-like poses. Written here because no library renders this
way.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from satpose.data.crops import SHARD, write_shard
from satpose.render.appearance import Appearance
from satpose.render.target import RenderTarget


def render_shards(
    out: Path,
    *,
    seed: int,
    n: int,
    start: int = 0,
    shard: int = 1000,
    crop: int = 128,
    size: tuple[int, int] = (960, 600),
    scale: float = 1.25,
    jitter: tuple[float, float] = (0.1, 0.15),
    appearance: str | Path | Appearance = "speed",
    on_shard: Callable[[Path], None] | None = None,
    target: RenderTarget | None = None,
) -> list[Path]:
    """Render crops ``start .. start + n`` of ``seed`` of ``target`` (default Tango;
    images of ``size``, the look of ``appearance``: :mod:`satpose.render.appearance`)
    into shards under ``out`` (those already there are kept, if of the same object:
    ``out/spacecraft.json`` records it); returns the shards written, calling
    ``on_shard(path)`` as each is written. Crop ``j`` is decided by
    ``default_rng([seed, j])`` alone: pose, scene, window."""
    from satpose.geometry import Camera, CropTransform, apply_crop, crop_window, project_points
    from satpose.render.appearance import draw_scene, load_appearance
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.scene import sample_pose
    from satpose.render.target import (
        builtin_target,
        check_folder_target,
        make_renderer,
        record_target,
    )

    look = load_appearance(appearance)
    target = builtin_target("tango") if target is None else target
    sc = target.spacecraft
    out = Path(out)
    check_folder_target(out, target)
    w, h = size
    cam = Camera.speed().scaled(w, h)
    side = 1024  # the largest window rendered (larger ones are rendered at this side)
    ren = make_renderer(target, Camera(cam.fx, cam.fy, side / 2, side / 2, side, side))
    verts = ren.mesh.vertices
    out.mkdir(parents=True, exist_ok=True)
    record_target(out, target)
    written = []
    for s0 in range(start, start + n, shard):
        path = out / SHARD.format(seed=seed, start=s0)
        if path.exists():
            continue
        m = min(shard, start + n - s0)
        rec = {
            "images": np.zeros((m, crop, crop), np.uint8),
            "masks": np.zeros((m, crop, crop), np.uint8),
            "kp": np.zeros((m, sc.n_keypoints, 2), np.float32),
            "q": np.zeros((m, 4)),
            "r": np.zeros((m, 3)),
            "crop": np.zeros((m, 4)),
            "earth": np.zeros(m, bool),
        }
        for j in range(m):
            rng = np.random.default_rng([seed, s0 + j])
            q, r = sample_pose(rng, cam, sc)
            scene = draw_scene(rng, cam, look)
            uv = project_points(verts, q, r, cam)
            uv = uv[np.isfinite(uv).all(1)]
            box = np.clip([*uv.min(0), *uv.max(0)], -0.5, [w - 0.5, h - 0.5, w - 0.5, h - 0.5])
            cw = crop_window(box, (crop, crop), scale=scale, jitter=jitter, rng=rng)
            x0, y0 = int(np.floor(cw.x0)), int(np.floor(cw.y0))
            nw = min(int(np.ceil(cw.width)) + 2, side)
            ren.use_camera(Camera(cam.fx, cam.fy, cam.cx - x0, cam.cy - y0, nw, nw))
            lay = ren.layers(q, r, scene)
            img, mask = apply_camera_effects(lay, scene, cam), lay.mask
            # outside the full image there is nothing (apply_crop pads with 0 there too)
            xs, ys = np.arange(nw) + x0, np.arange(nw) + y0
            for a in (img, mask):
                a[(ys < 0) | (ys >= h), :] = 0
                a[:, (xs < 0) | (xs >= w)] = 0
            local = CropTransform(cw.x0 - x0, cw.y0 - y0, cw.width, cw.height, crop, crop)
            rec["images"][j] = apply_crop(img, local)
            rec["masks"][j] = apply_crop(mask, local)
            rec["kp"][j] = cw.to_crop(project_points(sc.keypoints, q, r, cam))
            rec["q"][j], rec["r"][j] = q, r
            rec["crop"][j] = [cw.x0, cw.y0, cw.width, cw.height]
            rec["earth"][j] = scene.earth is not None
        write_shard(path, rec, cam, (w, h))
        written.append(path)
        if on_shard is not None:
            on_shard(path)
    ren.release()
    return written


__all__ = ["render_shards"]
