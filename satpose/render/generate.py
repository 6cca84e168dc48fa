"""The dataset writer behind ``satpose render``: SPEED / SPEED+ layouts, workers,
shards, resume and merge.

Image ``i`` of split ``s`` is decided by ``image_rng(seed, s, i)`` alone, so the
output does not depend on the number of workers, on sharding or on resuming.
Per image, the JPEG, the PNG mask and a one-label JSON "part" are each written
atomically (temporary file + ``os.replace``), the part last; an image is done
when its part exists. When every part of a split exists, the split's label file
is written from the parts (again atomically). Parts live in ``OUT/.render/``,
with a manifest of the parameters, so a rerun with the same parameters resumes
and a rerun with other parameters is refused.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Literal

import numpy as np

from satpose.data.boxes import mask_bbox
from satpose.data.labels import (
    Label,
    label_from_dict,
    label_to_dict,
    read_labels,
    write_labels,
)
from satpose.data.layout import CAMERA_FILE, split_paths
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_bytes, atomic_write_text, file_sha256
from satpose.geometry import Camera, project_points
from satpose.locks import locked_dataset
from satpose.render.appearance import SPEED, Appearance, draw_scene, load_appearance
from satpose.render.folder_state import (
    MANIFEST,
    STATE_DIR,
    prepare,
    read_manifest,
    remove_stale_temporaries,
)
from satpose.render.scene import LIGHTBOX, SYNTHETIC, Look, image_rng, sample_pose
from satpose.render.target import RenderTarget, builtin_target, make_renderer, record_target

#: 2: the faster renderer (texture noise, windowed camera effects, table-drawn
#: sensor noise, 1-bit mask PNGs) draws other pixels than version 1 for a seed.
FORMAT_VERSION = 2
JPEG_QUALITY = 95


@dataclass(frozen=True)
class Job:
    """One image to render."""

    split: str
    index: int  # position in its split
    filename: str
    look: str
    q: tuple[float, ...] | None = None  # given pose (--poses), else drawn from the seed
    r: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Plan:
    """What a dataset holds: its layout, camera, seed, every split's jobs and the
    spacecraft (its record and mesh travel to the worker processes with the plan)."""

    root: Path
    layout: Literal["speed", "speedplus"]
    camera: Camera
    seed: int
    splits: dict[str, list[Job]]
    appearance: Appearance = SPEED  # the look of the synthetic splits (not the lightbox)
    target: RenderTarget | None = None  # None: Tango

    @property
    def spacecraft_target(self) -> RenderTarget:
        return builtin_target("tango") if self.target is None else self.target

    def jobs(self) -> list[Job]:
        return [j for js in self.splits.values() for j in js]


# -- planning ---------------------------------------------------------------------------
def _names(n: int, start: int = 0) -> list[str]:
    return [f"img{start + i + 1:06d}.jpg" for i in range(n)]


def _read_poses(path: Path) -> list[Label]:
    labels = read_labels(Path(path))
    if not labels:
        raise SatposeError(f"{path}: holds no labels")
    for lb in labels:
        if not lb.has_pose:
            raise SatposeError(f"{path}: {lb.filename}: no pose to render")
        if PurePosixPath(lb.filename).name != lb.filename:
            raise SatposeError(f"{path}: {lb.filename}: filename must not contain a folder")
    return labels


def make_plan(
    root: Path,
    *,
    n_train: int,
    n_test: int,
    n_val: int | None,
    layout: str,
    size: tuple[int, int],
    seed: int,
    poses: Path | None,
    appearance: str | Path | Appearance = "speed",
    target: RenderTarget | None = None,
) -> Plan:
    """The jobs of a dataset of ``target`` (default Tango). With ``poses``, the
    training split renders exactly those poses under their own filenames (``n_train``
    is ignored). ``appearance`` (a name or a YAML file, see
    :mod:`satpose.render.appearance`) is read first, so a bad one fails before anything
    is written."""
    look_of = load_appearance(appearance)
    if layout not in ("speed", "speedplus"):
        raise SatposeError(f"unknown layout {layout!r} (expected 'speed' or 'speedplus')")
    w, h = size
    if w < 16 or h < 16:
        raise SatposeError(f"image size {w}x{h} is too small (at least 16x16)")
    if min(n_train, n_test) < 0 or (n_val is not None and n_val < 0):
        raise SatposeError("image counts must not be negative")
    base = Camera.speed() if layout == "speed" else Camera.speedplus()
    camera = base.scaled(w, h)

    given = _read_poses(poses) if poses is not None else None
    n_train = len(given) if given is not None else n_train
    train_names = [lb.filename for lb in given] if given is not None else _names(n_train)
    if len(set(train_names)) != len(train_names):
        raise SatposeError(f"{poses}: duplicate filenames")

    def jobs(split: str, names: list[str], look: Look, with_given: bool = False) -> list[Job]:
        out = []
        for i, name in enumerate(names):
            q = r = None
            if with_given and given is not None:
                q = tuple(float(v) for v in given[i].q)
                r = tuple(float(v) for v in given[i].r)
            out.append(Job(split, i, name, look.name, q, r))
        return out

    if layout == "speed":
        splits = {
            "train": jobs("train", train_names, SYNTHETIC, True),
            "test": jobs("test", _names(n_test), SYNTHETIC),
        }
    else:
        n_val = max(1, n_train // 10) if n_val is None else n_val
        # train and validation share synthetic/images: validation numbers follow train's.
        val_names = [n for n in _names(n_val + n_train) if n not in set(train_names)][:n_val]
        splits = {
            "synthetic/train": jobs("synthetic/train", train_names, SYNTHETIC, True),
            "synthetic/validation": jobs("synthetic/validation", val_names, SYNTHETIC),
            "lightbox/test": jobs("lightbox/test", _names(n_test), LIGHTBOX),
        }
    target = builtin_target("tango") if target is None else target
    return Plan(Path(root), layout, camera, int(seed), splits, look_of, target)  # type: ignore[arg-type]


def _manifest(plan: Plan, poses: Path | None) -> dict:
    digest = file_sha256(poses) if poses is not None else None
    out = {
        "format": FORMAT_VERSION,
        "layout": plan.layout,
        "size": [plan.camera.width, plan.camera.height],
        "seed": plan.seed,
        "splits": {s: len(js) for s, js in plan.splits.items()},
        "poses_sha256": digest,
    }
    if plan.appearance != SPEED:  # a speed render's manifest is the one it always was
        out["appearance"] = plan.appearance.to_dict()
    sc = plan.spacecraft_target
    if not sc.is_tango:  # nor a Tango render's
        out["spacecraft"] = {"name": sc.spacecraft.name, "identity": sc.spacecraft.identity}
    return out


def shard_jobs(jobs: list[Job], shard: tuple[int, int] | None) -> list[Job]:
    """Shard ``k`` of ``n`` (1-based ``k``): every n-th job starting at ``k - 1``,
    so the shards are disjoint, cover everything, and are balanced across splits."""
    if shard is None:
        return jobs
    k, n = shard
    if n < 1 or not 1 <= k <= n:
        raise SatposeError(f"shard {k}/{n}: needs 1 <= K <= N")
    return jobs[k - 1 :: n]


# -- one image --------------------------------------------------------------------------
def _part_path(root: Path, job: Job) -> Path:
    return root / STATE_DIR / "parts" / job.split / (PurePosixPath(job.filename).stem + ".json")


def _mask_box(layers) -> list[float] | None:
    """:func:`mask_bbox` of the full mask, from the spacecraft's window alone."""
    box = mask_bbox(layers.window_mask) if layers.window is not None else None
    if box is None:
        return None
    x0, y0 = layers.window[:2]
    return [box[0] + x0, box[1] + y0, box[2] + x0, box[3] + y0]


def _render_job(renderer, plan: Plan, job: Job) -> Label:
    """Render one job and write its image, mask and part; return its label."""
    import cv2

    from satpose.render.layers import keypoint_visibility, mask_png
    from satpose.render.scene import LOOKS

    camera = plan.camera
    sc = plan.spacecraft_target.spacecraft
    rng = image_rng(plan.seed, job.split, job.index)
    q, r = sample_pose(rng, camera, sc)
    if job.q is not None:
        q, r = np.asarray(job.q), np.asarray(job.r)
    scene = draw_scene(rng, camera, plan.appearance, LOOKS[job.look])
    layers = renderer.layers(q, r, scene)
    from satpose.render.camera_effects import apply_camera_effects

    image = apply_camera_effects(layers, scene, camera, renderer.work)
    paths = split_paths(plan.root, plan.layout, job.split)
    stem = PurePosixPath(job.filename).stem
    mask_file = paths.mask_dir / f"{stem}.png"
    ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise SatposeError(f"{paths.image_dir / job.filename}: could not encode the image")
    atomic_write_bytes(paths.image_dir / job.filename, jpg.tobytes())
    atomic_write_bytes(mask_file, mask_png(layers))  # 1-bit: decodes to 0 / 255

    uv = project_points(sc.keypoints, q, r, camera)
    visible = keypoint_visibility(layers, q, r, camera, sc.keypoints, 0.03 * sc.distance_scale)
    box = _mask_box(layers)  # None when the spacecraft is wholly out of frame
    label = Label(
        job.filename,
        np.asarray(q, dtype=np.float64),
        np.asarray(r, dtype=np.float64),
        {
            **({"bbox": box} if box is not None else {}),
            "keypoints": uv.tolist(),
            "keypoints_visible": [bool(v) for v in visible],
            "mask": mask_file.relative_to(plan.root).as_posix(),
            "background": scene.background,
            "distance": float(np.linalg.norm(r)),
            "appearance": plan.appearance.name if job.look == SYNTHETIC.name else job.look,
            **({"earth_family": scene.earth_family} if scene.earth is not None else {}),
        },
    )
    atomic_write_text(_part_path(plan.root, job), json.dumps(label_to_dict(label, plan.layout)))
    return label


# Per-process renderer of a worker pool (one OpenGL context per process).
_WORKER: dict = {}


def _worker_init(plan: Plan, threads: int) -> None:
    """Start one worker process of the pool: ``threads`` rasteriser and OpenCV
    threads (the workers share the cores; Mesa's llvmpipe would otherwise start one
    thread per core in every worker), then its renderer."""
    import os

    import cv2

    # read when the context is made; 0: rasterise in this thread, with no hand-off
    os.environ.setdefault("LP_NUM_THREADS", str(threads if threads > 1 else 0))
    cv2.setNumThreads(threads if threads > 1 else 0)  # 0: OpenCV runs sequentially
    _WORKER["plan"] = plan
    _WORKER["renderer"] = make_renderer(plan.target, plan.camera)


def _worker_run(job: Job) -> str:
    _render_job(_WORKER["renderer"], _WORKER["plan"], job)
    return job.filename


def _done(plan: Plan, job: Job) -> bool:
    paths = split_paths(plan.root, plan.layout, job.split)
    stem = PurePosixPath(job.filename).stem
    return (
        _part_path(plan.root, job).is_file()
        and (paths.image_dir / job.filename).is_file()
        and (paths.mask_dir / f"{stem}.png").is_file()
    )


# -- merging ----------------------------------------------------------------------------
def merge(plan: Plan, *, strict: bool = False) -> list[str]:
    """Write the label file of every split whose parts are all there; return the
    splits still incomplete (``strict``: raise instead, naming what is missing)."""
    incomplete = []
    for split, jobs in plan.splits.items():
        missing = [j for j in jobs if not _part_path(plan.root, j).is_file()]
        if missing:
            incomplete.append(split)
            if strict:
                raise SatposeError(
                    f"{plan.root}: split {split} lacks {len(missing)} of {len(jobs)} images "
                    f"(first: {missing[0].filename}); render the missing shards first"
                )
            continue
        labels = [
            label_from_dict(json.loads(_part_path(plan.root, j).read_text()), source=j.filename)
            for j in jobs
        ]
        write_labels(
            split_paths(plan.root, plan.layout, split).label_file, labels, layout=plan.layout
        )
    return incomplete


# -- the entry point --------------------------------------------------------------------
@locked_dataset
def render_dataset(
    out: Path,
    *,
    n_train: int,
    n_test: int,
    n_val: int | None = None,
    layout: Literal["speed", "speedplus"] = "speed",
    size: tuple[int, int] = (1920, 1200),
    seed: int = 0,
    workers: int = 1,
    shard: tuple[int, int] | None = None,
    poses: Path | None = None,
    overwrite: bool = False,
    progress: bool = True,
    merge_only: bool = False,
    appearance: str | Path | Appearance = "speed",
    target: RenderTarget | None = None,
) -> Path:
    """Render a synthetic dataset of ``target`` (default Tango) into ``out`` and return
    ``out``.

    SPEED layout: ``train.json`` (``n_train``) and ``test.json`` (``n_test``, with
    poses). SPEED+ layout: ``synthetic/train.json`` (``n_train``),
    ``synthetic/validation.json`` (``n_val``, default ``max(1, n_train // 10)``) and
    ``lightbox/test.json`` (``n_test``, the shifted lightbox domain). ``camera.json``
    is always written, scaled to ``size``. ``shard=(k, n)`` renders the k-th
    (1-based) of n disjoint parts; the label files appear when the last part is
    done (or with ``merge_only=True`` once all are). A rerun resumes.
    ``appearance``: how the synthetic splits look (``speed``, ``random``,
    ``heldout`` or a YAML file; :mod:`satpose.render.appearance`). ``spacecraft.json``
    records the object (and ``spacecraft/`` holds a copy of its mesh file).
    """
    out = Path(out)
    plan = make_plan(
        out,
        n_train=n_train,
        n_test=n_test,
        n_val=n_val,
        layout=layout,
        size=size,
        seed=seed,
        poses=poses,
        appearance=appearance,
        target=target,
    )
    manifest = _manifest(plan, poses)
    if merge_only:
        state = out / STATE_DIR / MANIFEST
        if not state.is_file():
            raise SatposeError(f"{out}: no render to merge ({state} is missing)")
        if read_manifest(state) != manifest:
            raise SatposeError(f"{state}: was rendered with other parameters than these")
        merge(plan, strict=True)
        return out
    prepare(out, manifest, overwrite)
    record_target(out, plan.spacecraft_target)
    atomic_write_text(out / CAMERA_FILE, json.dumps(plan.camera.to_json_dict(), indent=1) + "\n")

    remove_stale_temporaries(plan.root, plan.layout, list(plan.splits))
    todo = [j for j in shard_jobs(plan.jobs(), shard) if not _done(plan, j)]
    if todo:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc="render", unit="img", disable=not progress)
        workers = max(1, min(int(workers), len(todo)))
        if workers == 1:
            renderer = make_renderer(plan.target, plan.camera)
            try:
                for job in todo:
                    _render_job(renderer, plan, job)
                    bar.update()
            finally:
                renderer.release()
        else:
            import multiprocessing as mp
            import os

            ctx = mp.get_context("spawn")  # each worker makes its own OpenGL context
            threads = max(1, (os.cpu_count() or 1) // workers)
            with ctx.Pool(workers, initializer=_worker_init, initargs=(plan, threads)) as pool:
                for _ in pool.imap_unordered(_worker_run, todo, chunksize=1):
                    bar.update()
        bar.close()
    merge(plan)
    return out


__all__ = ["Job", "Plan", "make_plan", "merge", "render_dataset", "shard_jobs"]
