"""The two dataset layouts as published, and the :class:`Dataset` that reads either.

SPEED (2019)::

    ROOT/train.json test.json real.json real_test.json    label files
    ROOT/images/<split>/<filename>                          images
    ROOT/masks/<split>/                                     satpose's masks (extra)
    ROOT/camera.json                                        optional (satpose writes one)
    ROOT/spacecraft.json                                    the object (absent: Tango)

SPEED+ (2021)::

    ROOT/camera.json
    ROOT/synthetic/train.json synthetic/validation.json    label files
    ROOT/lightbox/test.json sunlamp/test.json
    ROOT/<domain>/images/<filename>                         images
    ROOT/<domain>/masks/                                    satpose's masks (extra)

A SPEED+ split is named ``<domain>/<split>`` (``synthetic/train``); SPEED splits
are the label file's stem (``train``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from satpose.data.images import is_image_file
from satpose.data.labels import Label, Layout, read_labels, write_labels
from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text
from satpose.geometry import Camera
from satpose.spacecraft import SPACECRAFT_FILE, Spacecraft, builtin, read_spacecraft

SPEED_SPLITS = ("train", "test", "real", "real_test")
SPEEDPLUS_SPLITS = ("synthetic/train", "synthetic/validation", "lightbox/test", "sunlamp/test")
SPEEDPLUS_DOMAINS = ("synthetic", "lightbox", "sunlamp")
CAMERA_FILE = "camera.json"
_SHORT_ALIASES = {"val": "validation", "valid": "validation"}


@dataclass(frozen=True)
class SplitPaths:
    """Where one split lives: its label file, image folder and (satpose's) mask folder."""

    label_file: Path
    image_dir: Path
    mask_dir: Path


def split_paths(root: Path, layout: Layout, split: str) -> SplitPaths:
    """Paths of split ``split`` under ``root`` in ``layout`` (the files need not exist)."""
    root = Path(root)
    parts = PurePosixPath(split).parts
    if not parts or ".." in parts or PurePosixPath(split).is_absolute():
        raise SatposeError(f"{split!r}: not a valid split name")
    if layout == "speed":
        if len(parts) != 1:
            raise SatposeError(f"{split!r}: SPEED split names have no '/' (e.g. 'train')")
        return SplitPaths(root / f"{split}.json", root / "images" / split, root / "masks" / split)
    if layout == "speedplus":
        if len(parts) != 2:
            raise SatposeError(
                f"{split!r}: SPEED+ split names are '<domain>/<split>' (e.g. 'synthetic/train')"
            )
        domain, name = parts
        return SplitPaths(
            root / domain / f"{name}.json", root / domain / "images", root / domain / "masks"
        )
    raise SatposeError(f"unknown layout {layout!r} (expected 'speed' or 'speedplus')")


def unsafe_filename(name: str) -> str | None:
    """Why ``name`` would escape its image folder (absolute, drive, ``..``), else None.

    Plain string tests (not pathlib), for both separators: fast enough for every
    label of a big split.
    """
    if name[:1] in ("/", "\\"):
        return "absolute path"
    if name[1:2] == ":" and name[:1].isalpha():
        return "path with a drive"
    if ".." in name.replace("\\", "/").split("/"):
        return "path with '..'"
    return None


@dataclass
class Split:
    """One split of a dataset: its labels and where its images are."""

    name: str
    layout: Layout
    root: Path
    label_file: Path
    image_dir: Path
    mask_dir: Path
    labels: list[Label] = field(default_factory=list)

    def image_path(self, label: Label) -> Path:
        """The image file of ``label``; SatposeError if its filename escapes the dataset."""
        why = unsafe_filename(label.filename)
        if why:
            raise SatposeError(f"{self.label_file}: {label.filename}: {why} in filename")
        return self.image_dir / label.filename

    def mask_path(self, label: Label) -> Path | None:
        """satpose's mask of ``label``: ``extra["mask"]`` (relative to the dataset root)
        if given, else ``<mask_dir>/<stem>.png`` if that file exists, else None."""
        rel = label.extra.get("mask")
        if isinstance(rel, str) and rel:
            why = unsafe_filename(rel)
            if why:
                raise SatposeError(f"{self.label_file}: {label.filename}: {why} in mask")
            return self.root / rel
        guess = self.mask_dir / PurePosixPath(label.filename).with_suffix(".png")
        return guess if guess.is_file() else None

    def __len__(self) -> int:
        return len(self.labels)


def _speed_split_names(root: Path) -> list[str]:
    names = []
    for f in _label_files(root):
        if f.stem in SPEED_SPLITS or (root / "images" / f.stem).is_dir():
            names.append(f.stem)
    return _ordered(names, SPEED_SPLITS)


def _label_files(folder: Path) -> list[Path]:
    skip = (CAMERA_FILE, SPACECRAFT_FILE)
    return sorted(f for f in folder.glob("*.json") if f.name not in skip and f.is_file())


def _speedplus_split_names(root: Path) -> list[str]:
    """``<domain>/<split>`` for each ``<domain>/<split>.json`` of a SPEED+ root: a
    standard domain (synthetic, lightbox, sunlamp), or any folder with an ``images/``
    folder when the root has a camera.json. A folder that is itself a SPEED dataset
    (``images/<split>/``) is not a domain."""
    has_camera = (root / CAMERA_FILE).is_file()
    names = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
        files = _label_files(d)
        if not files or any((d / "images" / f.stem).is_dir() for f in files):
            continue
        if d.name in SPEEDPLUS_DOMAINS or (has_camera and (d / "images").is_dir()):
            names += [f"{d.name}/{f.stem}" for f in files]
    return _ordered(names, SPEEDPLUS_SPLITS)


def _ordered(names: list[str], standard: tuple[str, ...]) -> list[str]:
    """Standard splits first, in their published order, then the others sorted."""
    return [s for s in standard if s in names] + sorted(n for n in names if n not in standard)


def detect_layout(root: Path) -> Layout:
    """``"speedplus"`` if ``root`` has ``<domain>/<split>.json`` files, ``"speed"`` if it
    has ``<split>.json`` at the top; SatposeError if neither."""
    root = Path(root)
    if not root.exists():
        raise SatposeError(f"{root}: no such directory")
    if not root.is_dir():
        raise SatposeError(f"{root}: not a directory")
    if _speedplus_split_names(root):
        return "speedplus"
    if _speed_split_names(root):
        return "speed"
    raise SatposeError(
        f"{root}: not a SPEED or SPEED+ dataset (no train.json / test.json, "
        "and no <domain>/<split>.json such as synthetic/train.json)"
    )


def _first_image_size(root: Path, layout: Layout, names: list[str]) -> tuple[int, int] | None:
    """(width, height) of the first readable image of the dataset, or None."""
    import cv2  # decoding one file is cheap enough; only its size is used

    for name in names:
        paths = split_paths(root, layout, name)
        if not paths.image_dir.is_dir():
            continue
        for f in sorted(paths.image_dir.iterdir())[:5]:
            if is_image_file(f):
                img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
                if img is not None:
                    return int(img.shape[1]), int(img.shape[0])
    return None


def default_camera(layout: Layout) -> Camera:
    """The published camera of ``layout`` at 1920x1200."""
    return Camera.speed() if layout == "speed" else Camera.speedplus()


def _tango() -> Spacecraft:
    return builtin("tango")


@dataclass
class Dataset:
    """A SPEED or SPEED+ dataset on disk, with the spacecraft it shows
    (``ROOT/spacecraft.json``; Tango where there is none)."""

    root: Path
    layout: Layout
    camera: Camera
    _names: list[str] = field(default_factory=list, repr=False)
    spacecraft: Spacecraft = field(default_factory=_tango, repr=False)

    @classmethod
    def open(cls, root: Path | str, *, camera: Camera | None = None) -> Dataset:
        """Open ``root``, detecting its layout. The camera is ``camera`` if given, else
        ``root/camera.json`` if present, else the layout's published camera scaled to
        the size of the first image when that is not 1920x1200. The spacecraft is
        ``root/spacecraft.json``'s, Tango without one."""
        root = Path(root)
        layout = detect_layout(root)
        names = _speed_split_names(root) if layout == "speed" else _speedplus_split_names(root)
        if camera is None:
            cam_file = root / CAMERA_FILE
            if cam_file.is_file():
                camera = Camera.from_json(cam_file)
            else:
                camera = default_camera(layout)
                size = _first_image_size(root, layout, names)
                if size is not None and size != camera.size:
                    camera = camera.scaled(*size)
        return cls(root, layout, camera, names, read_spacecraft(root))

    def split_names(self) -> list[str]:
        """Names of the splits that have a label file, standard ones first."""
        return list(self._names)

    def resolve(self, name: str) -> str:
        """The full split name for ``name`` or an unambiguous short alias (on SPEED+
        ``train`` is ``synthetic/train``, ``validation`` / ``val`` is
        ``synthetic/validation``, ``lightbox`` is ``lightbox/test``)."""
        if name in self._names:
            return name
        short = _SHORT_ALIASES.get(name, name)
        matches = [
            n
            for n in self._names
            if "/" in n
            and (
                n.split("/")[1] == short
                or (
                    n.split("/")[0] == short
                    and sum(m.startswith(short + "/") for m in self._names) == 1
                )
            )
        ]
        if len(matches) == 1:
            return matches[0]
        available = ", ".join(self._names) or "none"
        why = "is ambiguous" if matches else "not found"
        raise SatposeError(f"{self.root}: split {name!r} {why} (available: {available})")

    def split(self, name: str) -> Split:
        """Split ``name`` (or a short alias) with its labels read."""
        full = self.resolve(name)
        p = split_paths(self.root, self.layout, full)
        return Split(
            full,
            self.layout,
            self.root,
            p.label_file,
            p.image_dir,
            p.mask_dir,
            read_labels(p.label_file),
        )

    def splits(self) -> list[Split]:
        return [self.split(n) for n in self._names]


def write_camera(root: Path, camera: Camera) -> Path:
    """Write ``root/camera.json`` (SPEED+'s fields; SPEED tools ignore the file)."""
    import json

    path = Path(root) / CAMERA_FILE
    atomic_write_text(path, json.dumps(camera.to_json_dict(), indent=2) + "\n")
    return path


def write_split(root: Path, layout: Layout, split: str, labels: list[Label]) -> SplitPaths:
    """Write the label file of ``split`` and create its image folder; returns its paths."""
    p = split_paths(root, layout, split)
    p.image_dir.mkdir(parents=True, exist_ok=True)
    write_labels(p.label_file, labels, layout=layout)
    return p


__all__ = [
    "CAMERA_FILE",
    "SPEEDPLUS_SPLITS",
    "SPEED_SPLITS",
    "Dataset",
    "Split",
    "SplitPaths",
    "default_camera",
    "detect_layout",
    "split_paths",
    "unsafe_filename",
    "write_camera",
    "write_split",
]
