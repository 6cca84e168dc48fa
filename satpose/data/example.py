"""A small SPEED / SPEED+ style example dataset, written by the package itself.

A stand-in for real data in the data layer's demos and tests only: the images
are flat-shaded boxes drawn from the Tango keypoints (body faces filled with
OpenCV, antennas as lines, blurred, on black), not renders of the spacecraft
(see ``satpose.render`` for those). Poses are drawn like SPEED's: uniform
attitude, distance 3-40 m (log-uniform), the whole spacecraft in the frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from satpose.data.boxes import mask_bbox
from satpose.data.label_checks import keypoints_in_frame
from satpose.data.labels import Label, Layout
from satpose.data.layout import default_camera, split_paths, write_camera, write_split
from satpose.geometry import (
    Camera,
    backproject,
    bbox_of_points,
    project_points,
    random_quaternions,
    transform_points,
)
from satpose.tango import KEYPOINTS, WIREFRAME_EDGES

#: Body faces as keypoint indices (top, bottom, four sides), each a convex quad.
FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
ANTENNA_EDGES = tuple(e for e in WIREFRAME_EDGES if max(e) >= 8)
_SHIFT = 4  # sub-pixel bits for cv2 drawing


def sample_pose(
    rng: np.random.Generator,
    camera: Camera,
    *,
    distance: tuple[float, float] = (3.0, 40.0),
    margin_px: float = 2.0,
    tries: int = 1000,
) -> tuple[np.ndarray, np.ndarray]:
    """One pose ``(q, r)``: uniform attitude, log-uniform distance, all keypoints in frame."""
    for _ in range(tries):
        q = random_quaternions(1, rng)[0]
        d = float(np.exp(rng.uniform(np.log(distance[0]), np.log(distance[1]))))
        uv = rng.uniform([0, 0], [camera.width, camera.height])
        ray = backproject(uv, np.array(1.0), camera)
        r = d * ray / np.linalg.norm(ray)
        kp = project_points(KEYPOINTS, q, r, camera)
        lo, hi = margin_px, np.array(camera.size) - 1 - margin_px
        if np.all(np.isfinite(kp)) and np.all((kp >= lo) & (kp <= hi)):
            return q, r
    raise RuntimeError("no pose in frame found; is the camera or the distance range sensible?")


def draw_example_image(
    q: np.ndarray, r: np.ndarray, camera: Camera
) -> tuple[np.ndarray, np.ndarray]:
    """An 8-bit grayscale image and a 0/255 mask of the keypoint box at pose (q, r)."""
    import cv2

    h, w = camera.height, camera.width
    img = np.zeros((h, w), np.uint8)
    mask = np.zeros((h, w), np.uint8)
    p_cam = transform_points(KEYPOINTS, q, r)
    uv = project_points(KEYPOINTS, q, r, camera)
    fixed = np.round(uv * (1 << _SHIFT)).astype(np.int32)
    light = np.array([0.4, -0.5, -0.77])
    light /= np.linalg.norm(light)
    centre = p_cam[:8].mean(axis=0)
    for face in FACES:  # a convex body: drawing the faces that face the camera is exact
        pts = p_cam[list(face)]
        n = np.cross(pts[1] - pts[0], pts[2] - pts[0])
        n /= np.linalg.norm(n) + 1e-12
        if n @ (pts.mean(axis=0) - centre) < 0:
            n = -n  # outward normal
        if n @ pts.mean(axis=0) >= 0:
            continue  # faces away from the camera
        shade = 50 + 190 * max(0.0, float(n @ light))  # light: towards it
        poly = fixed[list(face)]
        cv2.fillConvexPoly(img, poly, int(shade), cv2.LINE_AA, _SHIFT)
        cv2.fillConvexPoly(mask, poly, 255, cv2.LINE_8, _SHIFT)
    thick = max(1, round(0.02 * camera.fx / float(r[2])))
    for i, j in ANTENNA_EDGES:
        cv2.line(img, tuple(fixed[i]), tuple(fixed[j]), 200, thick, cv2.LINE_AA, _SHIFT)
        cv2.line(mask, tuple(fixed[i]), tuple(fixed[j]), 255, thick, cv2.LINE_8, _SHIFT)
    img = cv2.GaussianBlur(img, (3, 3), 0.8)
    return img, mask


def _example_label(
    name: str, q: np.ndarray, r: np.ndarray, camera: Camera, mask_rel: str, mask: np.ndarray
) -> Label:
    uv = project_points(KEYPOINTS, q, r, camera)
    bbox = mask_bbox(mask)
    if bbox is None:
        bbox = bbox_of_points(uv).tolist()
    inside = keypoints_in_frame(q, r, camera)[0]
    extra = {
        "bbox": bbox,
        "keypoints": uv.tolist(),
        "keypoints_visible": [bool(v) for v in inside],
        "mask": mask_rel,
        "background": "black",
        "distance": float(np.linalg.norm(r)),
    }
    return Label(name, q, r, extra)


def write_example_dataset(
    root: Path | str,
    *,
    layout: Layout = "speed",
    n_train: int = 8,
    n_test: int = 4,
    size: tuple[int, int] = (480, 300),
    seed: int = 0,
) -> Path:
    """Write a small dataset in ``layout`` under ``root`` and return ``root``.

    SPEED: ``train`` (poses) and ``test`` (no poses, as published). SPEED+:
    ``synthetic/train``, ``synthetic/validation`` (poses) and ``lightbox/test``
    (no poses). Images are ``size`` = (width, height) JPEGs with masks, and a
    ``camera.json`` scaled to that size.
    """
    import cv2

    root = Path(root)
    rng = np.random.default_rng(seed)
    camera = default_camera(layout).scaled(*size)
    if layout == "speed":
        plan = [("train", n_train, True), ("test", n_test, False)]
    else:
        plan = [
            ("synthetic/train", n_train, True),
            ("synthetic/validation", n_test, True),
            ("lightbox/test", n_test, False),
        ]
    write_camera(root, camera)
    k = 0
    for split, n, with_pose in plan:
        paths = split_paths(root, layout, split)
        paths.image_dir.mkdir(parents=True, exist_ok=True)
        paths.mask_dir.mkdir(parents=True, exist_ok=True)
        labels = []
        for _ in range(n):
            k += 1
            name = f"img{k:06d}.jpg"
            q, r = sample_pose(rng, camera)
            img, mask = draw_example_image(q, r, camera)
            mask_file = paths.mask_dir / f"img{k:06d}.png"
            if not cv2.imwrite(str(paths.image_dir / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95]):
                raise OSError(f"{paths.image_dir / name}: cannot write image")
            cv2.imwrite(str(mask_file), mask)
            lb = _example_label(name, q, r, camera, mask_file.relative_to(root).as_posix(), mask)
            if not with_pose:
                lb = Label(name, extra={"mask": lb.extra["mask"]})
            labels.append(lb)
        write_split(root, layout, split, labels)
    return root


__all__ = ["draw_example_image", "sample_pose", "write_example_dataset"]
