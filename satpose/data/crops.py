"""Crop datasets: pose-network training crops stored in shards, and crops cut from a
dataset's images.

A crop dataset is a folder of ``shard_<tag>_<start>.npz`` files (written whole, then
renamed, so a reader never sees half of one). Each shard holds, for its ``m`` crops,
``images (m, s, s)`` uint8, ``kp (m, K, 2)`` the keypoints in crop pixels, ``q (m, 4)``,
``r (m, 3)``, ``crop (m, 4)``: the window ``(x0, y0, width, height)`` in full-image
pixels, ``earth (m,)`` and the full image's camera ``(fx, fy, cx, cy, width,
height)``; shards may also hold ``masks (m, s, s)`` (the spacecraft, 0 / 255).
``satpose render OUT --crops N`` renders them directly
(:func:`satpose.render.crops.render_shards`), ``satpose render OUT --cut-from DATA``
cuts them from a SPEED-layout dataset (:func:`cut_shards`); ``satpose train`` trains
the pose network on such a folder like on a dataset.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError

SHARD = "shard_{seed}_{start:07d}.npz"
FIELDS = ("images", "kp", "q", "r", "crop", "earth")


def shard_files(folder: Path) -> list[Path]:
    """The finished shards of a crop folder, in name order."""
    return sorted(p for p in Path(folder).glob("shard_*.npz") if ".tmp" not in p.name)


def is_crop_folder(path: Path) -> bool:
    """Whether ``path`` is a folder of crop shards (and not a SPEED-layout dataset)."""
    return Path(path).is_dir() and bool(shard_files(path))


def write_shard(path: Path, rec: dict, camera, size: tuple[int, int]) -> None:
    """Write one shard whole (a temporary name, then renamed) with its camera's
    ``(fx, fy, cx, cy, width, height)`` for images of ``size`` (W, H)."""
    path = Path(path)
    tmp = path.with_suffix(".tmp.npz")
    cam = np.array([camera.fx, camera.fy, camera.cx, camera.cy, *size], dtype=np.float64)
    np.savez(tmp, **rec, camera=cam)
    tmp.rename(path)


@dataclass
class CropSet:
    """Every crop of a folder's shards as arrays (see the module doc), and the camera."""

    images: np.ndarray
    kp: np.ndarray
    q: np.ndarray
    r: np.ndarray
    crop: np.ndarray
    earth: np.ndarray
    camera: np.ndarray
    masks: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.images)

    @property
    def size(self) -> int:
        """The crops' side in pixels."""
        return int(self.images.shape[1])

    def subset(self, idx: np.ndarray) -> CropSet:
        """The crops ``idx`` (in that order, repeats allowed)."""
        masks = None if self.masks is None else self.masks[idx]
        parts = {k: getattr(self, k)[idx] for k in FIELDS}
        return CropSet(**parts, camera=self.camera, masks=masks)


def read_crops(folder: Path) -> CropSet:
    """All crops of ``folder``'s shards; SatposeError naming the folder when it has none,
    or when its shards disagree on the crop size or the camera."""
    files = shard_files(folder)
    if not files:
        raise SatposeError(f"{folder}: no crop shards (shard_*.npz); satpose render --crops")
    parts = []
    for f in files:
        try:
            with np.load(f) as z:
                parts.append({k: z[k] for k in z.files})
        except (OSError, ValueError, KeyError) as e:
            raise SatposeError(f"{f}: not a readable crop shard ({e})") from None
    first = parts[0]
    for f, p in zip(files, parts, strict=True):
        missing = [k for k in (*FIELDS, "camera") if k not in p]
        if missing:
            raise SatposeError(f"{f}: not a crop shard (no {', '.join(missing)})")
        if p["images"].shape[1:] != first["images"].shape[1:]:
            raise SatposeError(
                f"{f}: {p['images'].shape[1]} px crops, not {first['images'].shape[1]}"
            )
        if not np.allclose(p["camera"], first["camera"]):
            raise SatposeError(f"{f}: another camera than {files[0].name}")
    masks = None
    if all("masks" in p for p in parts):
        masks = np.concatenate([p["masks"] for p in parts])
    cat = {k: np.concatenate([p[k] for p in parts]) for k in FIELDS}
    return CropSet(**cat, camera=first["camera"], masks=masks)


def crop_camera(crops: CropSet):
    """The full images' :class:`~satpose.geometry.Camera` of a crop set."""
    from satpose.geometry import Camera

    fx, fy, cx, cy, w, h = (float(v) for v in crops.camera)
    return Camera(fx, fy, cx, cy, int(w), int(h))


def cut_shards(
    data: Path,
    out: Path,
    *,
    seed: int,
    split: str = "train",
    limit: int | None = None,
    shard: int = 1000,
    crop: int = 128,
    scale: float = 1.25,
    jitter: tuple[float, float] = (0.1, 0.15),
    on_shard: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Crop shards cut from the images of a SPEED-layout dataset's ``split`` (its first
    ``limit``): a window about each image's jittered true box, cut by the pipeline's
    :func:`~satpose.geometry.apply_crop` (the same pixels the pipeline's crop sees),
    with the mask's window where the label has a mask. Decoding an image costs far
    less than rendering a crop, and it is how real images (SPEED's) become training
    crops. Shards already there are kept; the images must all have one size. The
    keypoints are those of the dataset's spacecraft (its ``spacecraft.json``; Tango
    without one), which ``out/spacecraft.json`` records."""
    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.geometry import apply_crop, crop_window, project_points
    from satpose.spacecraft import read_spacecraft

    keypoints = read_spacecraft(data).keypoints
    ds = Dataset.open(data)
    sp = ds.split(split)
    labels = [lb for lb in sp.labels[:limit] if lb.has_pose]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _record_source(Path(data), out)
    written, size, cam = [], None, None
    for s0 in range(0, len(labels), shard):
        path = out / SHARD.format(seed=seed, start=s0)
        if path.exists():
            continue
        part = labels[s0 : s0 + shard]
        m = len(part)
        rec = {
            "images": np.zeros((m, crop, crop), np.uint8),
            "masks": np.zeros((m, crop, crop), np.uint8),
            "kp": np.zeros((m, len(keypoints), 2), np.float32),
            "q": np.stack([lb.q for lb in part]),
            "r": np.stack([lb.r for lb in part]),
            "crop": np.zeros((m, 4)),
            "earth": np.array([lb.extra.get("background") == "earth" for lb in part]),
        }
        for j, lb in enumerate(part):
            img = read_gray(sp.image_path(lb))
            if size is None:
                size = (img.shape[1], img.shape[0])
                cam = ds.camera if ds.camera.size == size else ds.camera.scaled(*size)
            elif (img.shape[1], img.shape[0]) != size:
                raise SatposeError(f"{lb.filename}: {img.shape[1]}x{img.shape[0]}, not {size}")
            rng = np.random.default_rng([seed, s0 + j])
            box = label_box_at(lb, ds.camera, size, keypoints=keypoints)
            cw = crop_window(box, (crop, crop), scale=scale, jitter=jitter, rng=rng)
            rec["images"][j] = apply_crop(img, cw)
            mask_path = sp.mask_path(lb)
            if mask_path is not None and Path(mask_path).is_file():
                rec["masks"][j] = apply_crop(read_gray(mask_path), cw)
            rec["kp"][j] = cw.to_crop(project_points(keypoints, lb.q, lb.r, cam))
            rec["crop"][j] = [cw.x0, cw.y0, cw.width, cw.height]
        write_shard(path, rec, cam, size)
        written.append(path)
        if on_shard is not None:
            on_shard(path)
    return written


def _record_source(data: Path, out: Path) -> None:
    """``out/spacecraft.json``: the source dataset's spacecraft; SatposeError when
    ``out`` already holds crops of another one."""
    from satpose.spacecraft import SPACECRAFT_FILE, read_spacecraft, write_spacecraft

    sc = read_spacecraft(data)
    if (out / SPACECRAFT_FILE).is_file() and read_spacecraft(out).identity != sc.identity:
        raise SatposeError(
            f"{out / SPACECRAFT_FILE}: crops of {read_spacecraft(out).name!r}, but {data} "
            f"shows {sc.name!r}; use another folder"
        )
    write_spacecraft(out, sc)


__all__ = [
    "SHARD",
    "CropSet",
    "crop_camera",
    "cut_shards",
    "is_crop_folder",
    "read_crops",
    "shard_files",
    "write_shard",
]
