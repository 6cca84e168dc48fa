"""Training crops rendered directly, and their scoring (:mod:`.crop_pretrain` trains on them).

Each crop is a window about the (jittered) true box of a SPEED-like pose, rendered at
the window's own resolution through the shifted camera (:meth:`Renderer.use_camera`)
and cut to the crop size by the pipeline's own :func:`~satpose.geometry.apply_crop`
(about 15 ms a crop on one core), written in shards of 1,000 with the crop's
keypoints, pose and window. Written here because no library renders this way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

SHARD = "shard_{seed}_{start:07d}.npz"


def _write_npz(path: Path, rec: dict) -> None:
    """Write one shard whole: a temporary name, then renamed (a reader never sees half
    of one)."""
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **rec)
    tmp.rename(path)


def _save_shard(path: Path, rec: dict, cam, size: tuple[int, int], on_shard) -> None:
    """Write one shard (:func:`_write_npz`) with its camera ``(fx, fy, cx, cy, width,
    height)``; then ``on_shard(path)``."""
    _write_npz(path, rec | {"camera": np.array([cam.fx, cam.fy, cam.cx, cam.cy, *size])})
    if on_shard is not None:
        on_shard(path)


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
    on_shard=None,
) -> list[Path]:
    """Render crops ``start .. start + n`` of ``seed`` into shards under ``out`` (those
    already there are kept); returns the shards written. Each holds ``images (m, crop,
    crop)`` uint8, ``kp (m, 11, 2)`` crop pixels, ``crop (m, 4)`` the window (x0, y0,
    width, height) in full-image pixels, ``q``, ``r``, ``earth`` and the camera;
    ``on_shard(path)`` is called as each is written."""
    from satpose.geometry import Camera, CropTransform, apply_crop, crop_window, project_points
    from satpose.render.camera_effects import apply_camera_effects
    from satpose.render.renderer import Renderer
    from satpose.render.scene import SYNTHETIC, sample_pose, sample_scene
    from satpose.tango import KEYPOINTS

    w, h = size
    cam = Camera.speed().scaled(w, h)
    side = 1024  # the largest window rendered (larger ones are rendered at this side)
    ren = Renderer(Camera(cam.fx, cam.fy, side / 2, side / 2, side, side))
    verts = ren.mesh.vertices
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for s0 in range(start, start + n, shard):
        path = out / SHARD.format(seed=seed, start=s0)
        if path.exists():
            continue
        m = min(shard, start + n - s0)
        rec = {
            "images": np.zeros((m, crop, crop), np.uint8),
            "kp": np.zeros((m, len(KEYPOINTS), 2), np.float32),
            "q": np.zeros((m, 4)),
            "r": np.zeros((m, 3)),
            "crop": np.zeros((m, 4)),
            "earth": np.zeros(m, bool),
        }
        for j in range(m):
            rng = np.random.default_rng([seed, s0 + j])
            q, r = sample_pose(rng, cam)
            scene = sample_scene(rng, cam, SYNTHETIC)
            uv = project_points(verts, q, r, cam)
            uv = uv[np.isfinite(uv).all(1)]
            box = np.clip([*uv.min(0), *uv.max(0)], -0.5, [w - 0.5, h - 0.5, w - 0.5, h - 0.5])
            cw = crop_window(box, (crop, crop), scale=scale, jitter=jitter, rng=rng)
            x0, y0 = int(np.floor(cw.x0)), int(np.floor(cw.y0))
            nw = min(int(np.ceil(cw.width)) + 2, side)
            ren.use_camera(Camera(cam.fx, cam.fy, cam.cx - x0, cam.cy - y0, nw, nw))
            img = apply_camera_effects(ren.layers(q, r, scene), scene, cam)
            # outside the full image there is nothing (apply_crop pads with 0 there too)
            xs, ys = np.arange(nw) + x0, np.arange(nw) + y0
            img[(ys < 0) | (ys >= h), :] = 0
            img[:, (xs < 0) | (xs >= w)] = 0
            local = CropTransform(cw.x0 - x0, cw.y0 - y0, cw.width, cw.height, crop, crop)
            rec["images"][j] = apply_crop(img, local)
            rec["kp"][j] = cw.to_crop(project_points(KEYPOINTS, q, r, cam))
            rec["q"][j], rec["r"][j] = q, r
            rec["crop"][j] = [cw.x0, cw.y0, cw.width, cw.height]
            rec["earth"][j] = scene.earth is not None
        _save_shard(path, rec, cam, (w, h), on_shard)
        written.append(path)
    ren.release()
    return written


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
    on_shard=None,
) -> list[Path]:
    """Shards like :func:`render_shards`'s, cut from the images of a SPEED-layout
    dataset's ``split`` (the first ``limit``): a window about each image's jittered true
    box, cut by the pipeline's :func:`~satpose.geometry.apply_crop` (the same pixels
    the pipeline's crop sees). Decoding an image costs far less than rendering a crop,
    and it is how real images (SPEED's) become pre-training crops. Shards already there
    are kept; the images must all have one size."""
    from satpose.data.boxes import label_box_at
    from satpose.data.images import read_gray
    from satpose.data.layout import Dataset
    from satpose.errors import SatposeError
    from satpose.geometry import apply_crop, crop_window, project_points
    from satpose.inference.pipeline import camera_for
    from satpose.tango import KEYPOINTS

    ds = Dataset.open(data)
    sp = ds.split(split)
    labels = sp.labels[:limit]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written, size = [], None
    for s0 in range(0, len(labels), shard):
        path = out / SHARD.format(seed=seed, start=s0)
        if path.exists():
            continue
        part = labels[s0 : s0 + shard]
        rec = {
            "images": np.zeros((len(part), crop, crop), np.uint8),
            "kp": np.zeros((len(part), len(KEYPOINTS), 2), np.float32),
            "q": np.stack([lb.q for lb in part]),
            "r": np.stack([lb.r for lb in part]),
            "crop": np.zeros((len(part), 4)),
            "earth": np.array([lb.extra.get("background") == "earth" for lb in part]),
        }
        for j, lb in enumerate(part):
            img = read_gray(sp.image_path(lb))
            if size is None:
                size = (img.shape[1], img.shape[0])
                cam = camera_for(ds.camera, *size)
            elif (img.shape[1], img.shape[0]) != size:
                raise SatposeError(f"{lb.filename}: {img.shape[1]}x{img.shape[0]}, not {size}")
            rng = np.random.default_rng([seed, s0 + j])
            box = label_box_at(lb, ds.camera, size)
            cw = crop_window(box, (crop, crop), scale=scale, jitter=jitter, rng=rng)
            rec["images"][j] = apply_crop(img, cw)
            rec["kp"][j] = cw.to_crop(project_points(KEYPOINTS, lb.q, lb.r, cam))
            rec["crop"][j] = [cw.x0, cw.y0, cw.width, cw.height]
        _save_shard(path, rec, cam, size, on_shard)
        written.append(path)
    return written


def augment_crop(
    img: np.ndarray, kp: np.ndarray, rng: np.random.Generator, *, geometric: bool = True
):
    """A training crop in [0, 1] and its keypoints: an in-plane rotation (any angle),
    a little zoom and shift (``geometric``: the pose of the crop changes, its
    keypoints follow), gamma / gain / offset, blur and noise."""
    import cv2

    s = img.shape[0]
    c = (s - 1) / 2.0
    # drawn in either case, so that the photometric draws after them do not depend on it
    m = cv2.getRotationMatrix2D((c, c), rng.uniform(-180, 180), np.exp(rng.uniform(-0.1, 0.1)))
    m[:, 2] += rng.uniform(-0.06, 0.06, 2) * s
    if geometric:
        img = cv2.warpAffine(img, m, (s, s), flags=cv2.INTER_LINEAR, borderValue=0)
    else:
        m = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    x = img.astype(np.float32) / 255.0
    if rng.random() < 0.8:
        g, a, b = np.exp(rng.normal(0, 0.25)), np.exp(rng.normal(0, 0.25)), rng.normal(0, 0.04)
        x = np.clip(a * np.power(x, g) + b, 0, 1)
    if rng.random() < 0.3:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.2))
    if rng.random() < 0.5:
        x = np.clip(x + rng.normal(0, rng.uniform(0.01, 0.06), x.shape), 0, 1)
    return x.astype(np.float32), (kp @ m[:, :2].T + m[:, 2]).astype(np.float32)


class ShardPool:
    """The crops of every shard in a folder (their images, keypoints, poses and
    windows, and the camera), grown by :meth:`refresh`."""

    def __init__(self, folder: Path) -> None:
        self.folder, self.files = Path(folder), []
        self.images = np.zeros((0, 1, 1), np.uint8)
        self.kp = np.zeros((0, 11, 2), np.float32)
        self.q, self.r, self.crop = np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 4))
        self.refresh()

    def refresh(self) -> None:
        files = sorted(str(p) for p in self.folder.glob("shard_*.npz") if ".tmp" not in p.name)
        new = [f for f in files if f not in self.files]
        if new:
            parts = [np.load(f) for f in new]
            ims = [p["images"] for p in parts]
            self.images = np.concatenate(([self.images] if len(self.images) else []) + ims)
            for k in ("kp", "q", "r", "crop"):
                setattr(self, k, np.concatenate([getattr(self, k), *(p[k] for p in parts)]))
            self.camera = parts[-1]["camera"]  # (fx, fy, cx, cy, width, height)
            self.files += new

    def __len__(self) -> int:
        return len(self.images)


def load_val(folder: Path) -> dict:
    """All crops of ``folder``'s shards, with their records, as one dict of arrays."""
    pool = ShardPool(folder)
    if not len(pool):
        from satpose.errors import SatposeError

        raise SatposeError(f"{folder}: no shard_*.npz (render them first)")
    return {k: getattr(pool, k) for k in ("images", "kp", "q", "r", "crop", "camera")}


def _outputs(net, images: np.ndarray, batch: int = 100) -> dict[str, np.ndarray]:
    """The network's outputs (numpy) on crops ``images (N, s, s)`` uint8, in batches."""
    import torch

    with torch.no_grad():
        parts = [
            net(torch.from_numpy(images[i : i + batch, None] / np.float32(255)))
            for i in range(0, len(images), batch)
        ]
    return {k: torch.cat([p[k] for p in parts]).numpy() for k in parts[0]}


def score(net, val: dict, batch: int = 100, settings=None) -> dict:
    """Keypoint error (crop pixels) and each method's pose, decoded as the pipeline does
    (:func:`~satpose.inference.decode.decode_outputs`), on validation crops; a pose
    that is not found counts as 180 deg and 100 %."""

    from satpose.geometry import Camera, CropTransform
    from satpose.inference.decode import decode_outputs
    from satpose.metrics import relative_translation_error, rotation_error_deg

    fx, fy, cx, cy, w, h = val["camera"]
    cam = Camera(fx, fy, cx, cy, int(w), int(h))
    s = val["images"].shape[1]
    crops = [CropTransform(*c, s, s) for c in val["crop"]]
    net.eval()
    outputs = _outputs(net, val["images"], batch)
    dec = decode_outputs(outputs, crops, [cam] * len(crops), settings)
    row = {}
    if "keypoints" in dec:
        uv_crop = np.stack([c.to_crop(u) for c, u in zip(crops, dec["keypoints"], strict=True)])
        inside = ((val["kp"] >= 0) & (val["kp"] <= s - 1)).all(-1)
        err = np.linalg.norm(uv_crop - val["kp"], axis=-1)[inside]
        row |= {"val_kp_median_px": float(np.median(err)), "val_kp_mean_px": float(np.mean(err))}
    for method, (q, r) in dec["poses"].items():
        ok = np.isfinite(q).all(1) & np.isfinite(r).all(1)
        e_r = np.full(len(q), 180.0)
        e_t = np.ones(len(q))
        e_r[ok] = rotation_error_deg(q[ok], val["q"][ok])
        e_t[ok] = relative_translation_error(r[ok], val["r"][ok])
        row |= {
            f"val_{method}_solved": float(np.mean(ok)),
            f"val_{method}_median_rot_deg": float(np.median(e_r)),
            f"val_{method}_share_rot_over_90": float(np.mean(e_r > 90)),
            f"val_{method}_median_t_rel": float(np.median(e_t)),
        }
    return row


def keypoint_net(run: Path):
    """``run``'s pose network with its keypoint head alone, in eval mode."""
    from satpose.model import create_pose_net
    from satpose.model.config import PoseNetConfig
    from satpose.model.weights import load_state_dict_checked, load_weights

    path = Path(run) / "pose.safetensors"
    state, config = load_weights(path, kind="pose")
    net = create_pose_net(PoseNetConfig(**{**config, "heads": ["keypoints"]})).eval()
    heads = tuple(m for mods in net.HEAD_MODULES.values() for m in mods)
    load_state_dict_checked(net, state, path, optional=heads)  # a transformer head dropped
    return net


def good_keypoints(net, images: np.ndarray, kp: np.ndarray, max_px: float) -> np.ndarray:
    """How many of each crop's keypoints the keypoint network ``net`` (no test-time
    aids) puts within ``max_px`` crop pixels of ``kp`` (keypoints outside the crop
    never count): ``(N,)`` for crops ``images (N, s, s)`` uint8."""
    from satpose.model.heatmaps import decode_heatmaps

    uv, _ = decode_heatmaps(_outputs(net, images)["heatmaps"], net.heatmap_stride)
    s = images.shape[1]
    inside = ((kp >= 0) & (kp <= s - 1)).all(-1)
    return (inside & (np.linalg.norm(uv - kp, axis=-1) <= max_px)).sum(1)


def mine_shards(
    pool: Path,
    run: Path,
    out: Path,
    *,
    copies: int = 2,
    max_px: float = 4.0,
    min_good: int = 6,
    on_shard=None,
) -> tuple[int, int]:
    """Hard-example mining: a pool ``out`` of every shard of ``pool`` (linked, not
    copied) and ``copies`` more copies of its hard crops, those with fewer than
    ``min_good`` keypoints within ``max_px`` crop pixels (:func:`good_keypoints` with
    ``run``'s network): too few for a PnP pose where the pipeline asks for 6 inliers
    within 4 crop pixels. Returns ``(crops, hard crops)`` of the shards mined now;
    shards already mined are kept."""
    from satpose.errors import SatposeError

    pool, out = Path(pool), Path(out)
    if out.resolve() == pool.resolve():
        raise SatposeError(f"{out}: the mined pool must be another folder than {pool}")
    out.mkdir(parents=True, exist_ok=True)
    net, n, n_hard = None, 0, 0
    for src in sorted(p for p in pool.glob("shard_*.npz") if ".tmp" not in p.name):
        if not (out / src.name).exists():
            (out / src.name).symlink_to(src.resolve())
        tag = src.stem.removeprefix("shard_")
        named = [out / f"shard_hard{c}_{tag}.npz" for c in range(copies)]
        if all(p.exists() for p in named):
            continue
        net = net or keypoint_net(run)
        with np.load(src) as z:
            rec = {k: z[k] for k in z.files}
        hard = good_keypoints(net, rec["images"], rec["kp"], max_px) < min_good
        n, n_hard = n + len(hard), n_hard + int(hard.sum())
        part = {k: (v if k == "camera" else v[hard]) for k, v in rec.items()}
        for path in named:
            _write_npz(path, part)
        if on_shard is not None:
            on_shard(named[-1])
    return n, n_hard
