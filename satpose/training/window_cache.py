"""A decoded-window cache: each training image decoded and resampled once, so that
training items are cut from small memory-mapped arrays instead of full JPEGs.

Per training image (one row of each ``.npy`` file, memory-mapped):

- ``det``: the whole image resized (area) to the detector input, uint8 ``(h, w)``;
- ``mid``: the whole image at the detector's width over ``window_px`` (the scale of
  a detector window as wide as ``win``): refinement windows that leave ``win`` are
  cut from it;
- ``win``: a square window about the true box, ``window_scale`` times its larger
  side (never under ``window_px`` image pixels, so small objects keep full
  resolution), resampled to ``window_px``; its :class:`CropTransform` in ``window``;
- ``box``: the true box; ``runs``: the mask's runs of pixels in each row, from which
  an in-plane rotation's box comes; with ``masks``, the mask at each level.

A full-image crop ``C`` lies in a cached level ``W``'s pixels as
:func:`in_window` ``(C, W)``, so crops, refinement windows and rotations are cut from
the levels as they would be from the image (:mod:`satpose.training.cached_data`).

The cache lives in ``DATA/.satpose-cache/<key>/`` (the run folder's
``.satpose-cache`` when the dataset folder is not writable), ``key`` a hash of the
parameters, the label file, the training file names, the camera and the histogram
target. A build writes ``params.json`` first, fills the rows (``filled`` marks rows
once their data is flushed, so a killed build resumes where it stopped) and writes
``complete.json`` last (atomically): a cache without it is never used. The
fingerprint (size and modification time of every image and mask) is checked on
every open; a stale cache is built again.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from satpose.config import TrainConfig
from satpose.data.boxes import label_box
from satpose.data.images import read_gray
from satpose.data.labels import Label
from satpose.data.layout import Split
from satpose.data.preprocess import HistogramMatcher
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text, read_json
from satpose.geometry import Camera, CropTransform, apply_crop
from satpose.training.windows import RUNS, CacheParams, cache_params, mask_runs

CACHE_DIR = ".satpose-cache"
FORMAT = 2  # 2: complete.json names its images
CHUNK = 32  # rows flushed (then marked filled) together
PARAMS_FILE, COMPLETE_FILE, FILLED = "params.json", "complete.json", "filled"


class CacheRefused(SatposeError):
    """A cache folder that cannot be used as it is (incomplete or stale)."""


# --------------------------------------------------------------------------- keys


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def cache_key(
    params: CacheParams,
    split: Split,
    labels: Sequence[Label],
    camera: Camera,
    matcher: HistogramMatcher | None,
) -> str:
    """The cache's folder name: a hash of everything its arrays depend on."""
    what = {
        "format": FORMAT,
        "params": asdict(params),
        "label_file": _sha(split.label_file.read_bytes()),
        "files": _sha("\n".join(lb.filename for lb in labels).encode()),
        "camera": camera.to_dict(),
        "hist_match": None if matcher is None else list(matcher.target_cdf),
    }
    return _sha(json.dumps(what, sort_keys=True).encode())[:20]


def fingerprint(paths: Sequence[Path | None]) -> str:
    """Hash of each file's size and modification time ("-" for None or missing)."""
    h = hashlib.sha256()
    for p in paths:
        try:
            st = os.stat(p) if p is not None else None
        except OSError:
            st = None
        h.update(f"{p}\t{st.st_size}\t{st.st_mtime_ns}\n".encode() if st else f"{p}\t-\n".encode())
    return h.hexdigest()


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError:
        return False
    return True


def cache_folder(dataset_root: Path, run_dir: Path, key: str) -> Path:
    """``DATA/.satpose-cache/<key>`` when it holds a complete cache or can be written,
    else ``RUN/.satpose-cache/<key>``."""
    primary = Path(dataset_root) / CACHE_DIR / key
    if (primary / COMPLETE_FILE).is_file() or _writable(primary):
        return primary
    return Path(run_dir) / CACHE_DIR / key


# --------------------------------------------------------------------------- arrays


def _specs(params: CacheParams, n: int) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    (dh, dw), (mw, mh), p = params.det_hw, params.mid_wh, params.window_px
    u8 = np.dtype(np.uint8)
    specs = {
        "det": ((n, dh, dw), u8),
        "mid": ((n, mh, mw), u8),
        "win": ((n, p, p), u8),
        "window": ((n, 6), np.dtype(np.float64)),
        "box": ((n, 4), np.dtype(np.float64)),
        "runs": ((n, params.image_wh[1], RUNS, 2), np.dtype(np.int16)),
        "has_mask": ((n,), np.dtype(np.bool_)),
        FILLED: ((n,), u8),
    }
    if params.masks:
        for level in ("det", "mid", "win"):
            specs[f"{level}_mask"] = (specs[level][0], u8)
    return specs


@dataclass(frozen=True)
class CacheSource:
    """One training image: its file, its mask file (None without one), its true box."""

    image: Path
    mask: Path | None
    box: np.ndarray


def _read_mask(path: Path | None, shape: tuple[int, ...]) -> np.ndarray | None:
    if path is None or not Path(path).is_file():
        return None
    mask = read_gray(path) > 127
    return mask if mask.shape == shape else None


def cache_entry(
    src: CacheSource, params: CacheParams, matcher: HistogramMatcher | None = None
) -> dict[str, Any]:
    """One row of every array (see the module doc)."""
    img = read_gray(src.image)
    if matcher is not None:
        img = matcher(img)
    h, w = img.shape
    if (w, h) != params.image_wh:
        want = "x".join(str(v) for v in params.image_wh)
        raise SatposeError(f"{src.image}: {w}x{h}, not {want} (data.cache needs one image size)")
    win, mid = params.box_window(src.box), params.mid_window()
    dh, dw = params.det_hw
    mask = _read_mask(src.mask, img.shape)
    row = {
        "det": cv2.resize(img, (dw, dh), interpolation=cv2.INTER_AREA),
        "mid": apply_crop(img, mid),
        "win": apply_crop(img, win),
        "window": win.as_array(),
        "box": np.asarray(src.box, dtype=np.float64),
        "runs": mask_runs(mask, h),
        "has_mask": mask is not None,
    }
    if params.masks:
        m8 = np.zeros(img.shape, np.uint8) if mask is None else mask.astype(np.uint8) * 255
        row["det_mask"] = cv2.resize(m8, (dw, dh), interpolation=cv2.INTER_AREA)
        row["mid_mask"] = apply_crop(m8, mid)
        row["win_mask"] = apply_crop(m8, win)
    return row


def images_digest(paths: Sequence[Path]) -> str:
    """Which images, in which order, a cache's rows hold."""
    return _sha("\n".join(str(p) for p in paths).encode())


def _meta(key: str, params: CacheParams, sources: Sequence[CacheSource], fp: str) -> dict:
    images = images_digest([s.image for s in sources])
    meta = {"format": FORMAT, "key": key, "n": len(sources), "images": images}
    meta.update(params=asdict(params), fingerprint=fp)
    return json.loads(json.dumps(meta))  # tuples as lists, as read back


def _allocate(folder: Path, meta: dict[str, Any], params: CacheParams) -> dict[str, np.ndarray]:
    """The arrays of a build: those of an unfinished build of the same data and
    parameters (to resume), else new zeroed ones."""
    specs = _specs(params, meta["n"])
    try:
        if read_json(folder / PARAMS_FILE) == meta:
            arrays = {n: np.load(folder / f"{n}.npy", mmap_mode="r+") for n in specs}
            if all(a.shape == specs[n][0] and a.dtype == specs[n][1] for n, a in arrays.items()):
                return arrays
    except (SatposeError, OSError, ValueError):
        pass
    # never a complete-looking cache on the way: its marker goes first, params.json last
    (folder / COMPLETE_FILE).unlink(missing_ok=True)
    (folder / PARAMS_FILE).unlink(missing_ok=True)
    folder.mkdir(parents=True, exist_ok=True)
    arrays = {
        n: np.lib.format.open_memmap(folder / f"{n}.npy", mode="w+", dtype=dt, shape=shape)
        for n, (shape, dt) in specs.items()
    }
    atomic_write_text(folder / PARAMS_FILE, json.dumps(meta) + "\n")
    return arrays


def build_window_cache(
    folder: Path,
    key: str,
    sources: Sequence[CacheSource],
    params: CacheParams,
    fp: str,
    *,
    matcher: HistogramMatcher | None = None,
    progress: bool = True,
    threads: int | None = None,
) -> None:
    """Fill (or finish filling) the cache in ``folder``, then mark it complete
    (``threads``: decoding threads, default one per CPU core up to 8)."""
    from concurrent.futures import ThreadPoolExecutor

    from tqdm.auto import tqdm

    meta = _meta(key, params, sources, fp)
    arrays = _allocate(Path(folder), meta, params)
    filled = arrays.pop(FILLED)
    todo = np.flatnonzero(filled == 0)
    bar = tqdm(
        total=len(sources),
        initial=len(sources) - len(todo),
        desc="window cache",
        unit="img",
        disable=not progress,
    )
    # decoding and resampling release the GIL: threads share the work
    threads = threads or min(8, os.cpu_count() or 1)
    with bar, ThreadPoolExecutor(max(1, threads)) as pool:
        for start in range(0, len(todo), CHUNK):
            rows = todo[start : start + CHUNK]
            entries = pool.map(lambda i: cache_entry(sources[i], params, matcher), rows)
            for i, row in zip(rows, entries, strict=True):
                for name, v in row.items():
                    arrays[name][i] = v
            for a in arrays.values():
                a.flush()
            filled[rows] = 1  # only once the rows' data is written out
            filled.flush()
            bar.update(len(rows))
    atomic_write_text(Path(folder) / COMPLETE_FILE, json.dumps(meta) + "\n")


# --------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class CachedRow:
    """One image's cached levels (views into the memory maps)."""

    det: np.ndarray
    mid: np.ndarray
    win: np.ndarray
    window: CropTransform
    box: np.ndarray
    runs: np.ndarray
    has_mask: bool
    masks: dict[str, np.ndarray] | None


class WindowCache:
    """A complete cache, its arrays memory-mapped on first use in each process (a
    data-loader worker maps them itself: pickling carries the folder, not the data)."""

    def __init__(self, folder: Path, params: CacheParams, n: int, images: str = "") -> None:
        self.folder, self.params, self.n = Path(folder), params, int(n)
        self.images = images  # images_digest of its rows' images
        self._arrays: dict[str, np.ndarray] | None = None

    @classmethod
    def open(cls, folder: Path, key: str, n: int, fp: str) -> WindowCache:
        """The cache in ``folder``; :class:`CacheRefused` says why it cannot be used."""
        folder = Path(folder)
        if not (folder / COMPLETE_FILE).is_file():
            raise CacheRefused(f"{folder}: incomplete window cache (no {COMPLETE_FILE})")
        rec = read_json(folder / COMPLETE_FILE)
        if not isinstance(rec, dict) or any(
            rec.get(k) != v for k, v in (("format", FORMAT), ("key", key), ("n", n))
        ):
            raise CacheRefused(f"{folder}: a window cache of other data or another format")
        if rec.get("fingerprint") != fp:
            raise CacheRefused(f"{folder}: stale window cache (images or masks changed)")
        p = {k: tuple(v) if isinstance(v, list) else v for k, v in rec["params"].items()}
        params = CacheParams(**p)
        cache = cls(folder, params, n, str(rec.get("images", "")))
        cache.arrays()
        return cache

    def arrays(self) -> dict[str, np.ndarray]:
        if self._arrays is None:
            arrays = {}
            for name, (shape, dt) in _specs(self.params, self.n).items():
                try:
                    a = np.load(self.folder / f"{name}.npy", mmap_mode="r")
                except (OSError, ValueError) as e:
                    raise CacheRefused(f"{self.folder}: {name}.npy unreadable ({e})") from None
                if a.shape != shape or a.dtype != dt:
                    raise CacheRefused(f"{self.folder}: {name}.npy has the wrong shape")
                arrays[name] = a
            if not np.all(arrays[FILLED]):
                raise CacheRefused(f"{self.folder}: incomplete window cache (rows missing)")
            self._arrays = arrays
        return self._arrays

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_arrays": None}

    def __len__(self) -> int:
        return self.n

    def row(self, i: int) -> CachedRow:
        a = self.arrays()
        masks = {k: a[f"{k}_mask"][i] for k in ("det", "mid", "win")} if self.params.masks else None
        return CachedRow(
            a["det"][i],
            a["mid"][i],
            a["win"][i],
            CropTransform.from_array(a["window"][i]),
            np.array(a["box"][i]),
            np.asarray(a["runs"][i]),
            bool(a["has_mask"][i]),
            masks,
        )


def _make_ready(
    folder: Path,
    key: str,
    sources: Sequence[CacheSource],
    params: CacheParams,
    fp: str,
    matcher: HistogramMatcher | None,
    progress: bool,
) -> None:
    """Build (or finish) the cache in ``folder`` unless it is complete and current."""
    from tqdm.auto import tqdm

    from satpose.locks import folder_lock

    try:
        WindowCache.open(folder, key, len(sources), fp)
        return
    except CacheRefused as why:
        if progress:
            started = (folder / PARAMS_FILE).exists()
            tqdm.write(f"{why}: building it" if started else f"{folder}: building a window cache")
    with folder_lock(folder, "building a window cache in"):
        build_window_cache(folder, key, sources, params, fp, matcher=matcher, progress=progress)


def ensure_window_cache(
    split: Split,
    labels: Sequence[Label],
    camera: Camera,
    cfg: TrainConfig,
    run_dir: Path,
    *,
    matcher: HistogramMatcher | None = None,
    masks: bool = False,
    info: Any = None,
    progress: bool = True,
) -> WindowCache:
    """The cache of ``labels`` (images of ``split``), built or finished first when
    needed (by the main process of a distributed run ``info``; the others wait)."""
    params = cache_params(cfg, camera.size, masks)
    key = cache_key(params, split, labels, camera, matcher)
    sources = [
        CacheSource(split.image_path(lb), split.mask_path(lb), label_box(lb, camera))
        for lb in labels
    ]
    fp = fingerprint([p for s in sources for p in (s.image, s.mask)])
    if info is None or info.is_main:
        folder = cache_folder(split.root, run_dir, key)
        _make_ready(folder, key, sources, params, fp, matcher, progress)
    if info is not None and info.enabled:
        from satpose.training.distributed import barrier

        barrier(info)
    return WindowCache.open(cache_folder(split.root, run_dir, key), key, len(sources), fp)
