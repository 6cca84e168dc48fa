"""Checks of a SPEED / SPEED+ dataset on disk (``satpose validate``).

Every problem names its file (the label file for label problems, the image or
mask for file problems), the label's filename where one applies, and a reason.
Pose checks are vectorised over a split, so label-only checks of 15,000 labels
take well under a second; every image's existence and header (size, channels,
bit depth, a complete end-of-file marker) is checked without decoding, and
decoding can be limited to a random sample.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from satpose.data.images import ImageHeader, read_image_header
from satpose.data.label_checks import extra_findings, pose_findings
from satpose.data.labels import FILENAME_KEY, Q_KEY, Label, label_from_dict
from satpose.data.layout import Dataset, split_paths, unsafe_filename
from satpose.errors import SatposeError
from satpose.fileio import read_json
from satpose.geometry import Camera

Decode = Literal["all", "sample", "none"]

#: Every kind of problem validate reports.
KINDS = (
    "label_file",  # label file unreadable, not JSON, not a list
    "label_row",  # a row with a missing filename or a badly shaped pose
    "q_key",  # the other layout's quaternion key
    "unsafe_filename",  # absolute path or '..' in a filename
    "duplicate_filename",
    "missing_image",
    "unreadable_image",  # not an image, or cannot be decoded
    "truncated_image",
    "image_size",  # differs from the camera's
    "image_channels",  # not 8-bit single-channel
    "incomplete_pose",  # q without r or r without q
    "quaternion_nan",
    "quaternion_zero",
    "quaternion_not_unit",
    "translation_nonfinite",
    "behind_camera",
    "outside_frame",  # no keypoint projects inside the image
    "bbox",
    "keypoints",
    "mask",
)


@dataclass(frozen=True)
class Problem:
    """One problem: the file it is in, the label's filename (if any), the reason."""

    file: str
    reason: str
    kind: str
    label: str = ""

    def __str__(self) -> str:
        return (
            f"{self.file}: {self.label}: {self.reason}"
            if self.label
            else f"{self.file}: {self.reason}"
        )


@dataclass
class Report:
    """What :func:`validate_dataset` found."""

    root: str
    layout: str
    camera: Camera
    splits: dict[str, int] = field(default_factory=dict)  # split name -> number of labels
    n_decoded: int = 0
    n_header_checked: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def n_labels(self) -> int:
        return sum(self.splits.values())

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        n = len(self.problems)
        return (
            f"{self.n_labels} labels in {len(self.splits)} splits, {self.n_decoded} images "
            f"decoded, {n} problem{'s' if n != 1 else ''}"
        )

    def counts(self) -> dict[str, int]:
        """Number of problems of each kind found."""
        out: dict[str, int] = {}
        for p in self.problems:
            out[p.kind] = out.get(p.kind, 0) + 1
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "root": self.root,
            "layout": self.layout,
            "camera": self.camera.to_dict(),
            "splits": dict(self.splits),
            "n_labels": self.n_labels,
            "n_decoded": self.n_decoded,
            "n_header_checked": self.n_header_checked,
            "n_problems": len(self.problems),
            "counts": self.counts(),
            "ok": self.ok,
            "problems": [asdict(p) for p in self.problems],
            "summary": self.summary(),
        }


# --- image files -------------------------------------------------------------------


def _header_problem(path: str | Path) -> tuple[ImageHeader | None, Problem | None]:
    """The PNG / JPEG header of an image (None for other formats), or the one problem
    that makes it unusable: missing, unreadable, damaged header, truncated."""
    shown = str(path)
    try:
        header = read_image_header(path)
    except FileNotFoundError:
        return None, Problem(shown, "image is missing", "missing_image")
    except IsADirectoryError:
        return None, Problem(shown, "is a folder, not an image", "unreadable_image")
    except OSError as e:
        return None, Problem(shown, f"image is unreadable ({e.strerror})", "unreadable_image")
    except ValueError as e:
        return None, Problem(shown, str(e), "unreadable_image")
    if header is not None and not header.complete:
        reason = f"truncated {header.format.upper()} (no end marker)"
        return header, Problem(shown, reason, "truncated_image")
    return header, None


def _image_problems(
    path: str | Path, camera: Camera, *, decode: bool, imread: Callable
) -> tuple[list[Problem], bool, bool]:
    """Problems of one image; also whether its header was read and whether it was decoded.

    One problem per image at most for missing / unreadable / truncated files
    (decoding a truncated file would only repeat it).
    """
    shown = str(path)
    header, problem = _header_problem(path)
    if problem is not None:
        return [problem], problem.kind == "truncated_image", False
    if header is not None:
        size, channels, depth = (header.width, header.height), header.channels, header.bit_depth
    elif not decode:
        return [], False, False  # another format: undecoded, its existence is all we know
    if decode:
        img = imread(path)
        if img is None:
            return (
                [Problem(shown, "image cannot be decoded", "unreadable_image")],
                bool(header),
                True,
            )
        size = (int(img.shape[1]), int(img.shape[0]))
        channels = 1 if img.ndim == 2 else int(img.shape[2])
        depth = 8 * img.dtype.itemsize
    out: list[Problem] = []
    if size != camera.size:
        reason = f"image is {size[0]}x{size[1]}, the camera is {camera.width}x{camera.height}"
        out.append(Problem(shown, reason, "image_size"))
    if channels != 1 or depth != 8:
        reason = f"image has {channels} channel(s) of {depth} bits; expected 8-bit grayscale"
        out.append(Problem(shown, reason, "image_channels"))
    return out, header is not None, decode


def same_aspect(size: tuple[int, int], camera: Camera, tol: float = 0.01) -> bool:
    """Whether an image of ``size`` (width, height) has the camera's aspect ratio
    (within ``tol``, relative): the camera scales to such an image
    (:meth:`Camera.scaled`), to any other it would be stretched."""
    w, h = size
    if w <= 0 or h <= 0:
        return False
    return abs((w / h) / (camera.width / camera.height) - 1.0) <= tol


def usable_image_problem(path: str | Path, camera: Camera) -> Problem | None:
    """What makes one image unusable for training, evaluation or prediction, or None:
    missing, not an image, damaged, truncated (PNG / JPEG: from the header and the end
    marker, without decoding; other formats are decoded), or not of the camera's aspect
    ratio. Colour and 16-bit images are usable (they are read as 8-bit gray)."""
    header, problem = _header_problem(path)
    if problem is not None:
        return problem
    if header is not None:
        size = (header.width, header.height)
    else:
        img = _imread(path)
        if img is None:
            return Problem(str(path), "image cannot be decoded", "unreadable_image")
        size = (int(img.shape[1]), int(img.shape[0]))
    if not same_aspect(size, camera):
        reason = (
            f"image is {size[0]}x{size[1]}, not of the camera's aspect ratio "
            f"({camera.width}x{camera.height})"
        )
        return Problem(str(path), reason, "image_size")
    return None


def check_images(paths: Iterable[str | Path], camera: Camera) -> list[Problem]:
    """:func:`usable_image_problem` of every image (15,000 in about 2 s: headers only)."""
    return [p for p in (usable_image_problem(x, camera) for x in paths) if p is not None]


def describe_problems(problems: Sequence[object], limit: int = 20) -> str:
    """One indented line per problem, ``file: reason`` (at most ``limit``, then how
    many more)."""
    lines = [f"  {p}" for p in problems[:limit]]
    if len(problems) > limit:
        lines.append(f"  ... and {len(problems) - limit} more")
    return "\n".join(lines)


def _imread(path: str | Path):
    import cv2

    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


# --- label files -------------------------------------------------------------------


def _load_rows(label_file: Path, layout: str) -> tuple[list[Label], list[Problem], int]:
    """Labels of one file, a problem for each bad row (and for rows that use the other
    layout's quaternion key), and the number of rows."""
    shown = str(label_file)
    try:
        data = read_json(label_file)
    except SatposeError as e:
        return [], [Problem(shown, str(e).removeprefix(f"{label_file}: "), "label_file")], 0
    if not isinstance(data, list):
        return [], [Problem(shown, "expected a JSON list of labels", "label_file")], 0
    labels, problems = [], []
    other = Q_KEY["speedplus" if layout == "speed" else "speed"]
    n_other = 0
    for i, d in enumerate(data):
        try:
            labels.append(label_from_dict(d, source=f"row {i}"))
        except SatposeError as e:
            name = d.get(FILENAME_KEY, "") if isinstance(d, dict) else ""
            problems.append(
                Problem(shown, str(e), "label_row", name if isinstance(name, str) else "")
            )
        else:
            n_other += other in d
    if n_other:
        reason = f"{n_other} label(s) use {other}; {layout} files use {Q_KEY[layout]}"
        problems.append(Problem(shown, reason, "q_key"))
    return labels, problems, len(data)


def validate_dataset(
    root: Path | str,
    *,
    decode: Decode = "all",
    sample: int = 200,
    seed: int = 0,
    splits: list[str] | None = None,
    progress: bool = False,
) -> Report:
    """Check the dataset at ``root`` (either layout) and return every problem found.

    ``decode``: ``"all"`` decodes every image, ``"sample"`` a random ``sample`` of
    them (``seed``), ``"none"`` none; every image's existence and header are
    checked in all modes. ``splits`` limits the check to those splits (short
    aliases allowed). Raises :class:`SatposeError` only when ``root`` is not a
    dataset at all.
    """
    if decode not in ("all", "sample", "none"):
        raise SatposeError(f"decode must be all, sample or none, not {decode!r}")
    root = Path(root)
    ds = Dataset.open(root)
    names = [ds.resolve(s) for s in splits] if splits else ds.split_names()
    report = Report(str(root), ds.layout, ds.camera)
    jobs: list[str] = []  # images to check
    n_kp = ds.spacecraft.n_keypoints
    for name in names:
        paths = split_paths(root, ds.layout, name)
        shown, image_dir = str(paths.label_file), str(paths.image_dir)
        labels, problems, n_rows = _load_rows(paths.label_file, ds.layout)
        report.splits[name] = n_rows
        report.problems += problems
        seen: dict[str, int] = {}
        for i, lb in enumerate(labels):
            if lb.filename in seen:
                report.problems.append(
                    Problem(
                        shown,
                        f"duplicate filename (first at row {seen[lb.filename]})",
                        "duplicate_filename",
                        lb.filename,
                    )
                )
                continue
            seen[lb.filename] = i
            if why := unsafe_filename(lb.filename):
                report.problems.append(
                    Problem(
                        shown,
                        f"filename escapes the dataset folder ({why})",
                        "unsafe_filename",
                        lb.filename,
                    )
                )
                continue
            jobs.append(os.path.join(image_dir, lb.filename))  # str: 15k Paths cost 0.3 s
            for kind, why, file in extra_findings(lb.extra, ds.camera, root, n_kp):
                report.problems.append(Problem(file or shown, why, kind, lb.filename))
        for i, kind, why in pose_findings(labels, ds.camera, ds.spacecraft.keypoints):
            report.problems.append(Problem(shown, why, kind, labels[i].filename))

    to_decode = np.zeros(len(jobs), bool)
    if decode == "all":
        to_decode[:] = True
    elif decode == "sample" and jobs:
        rng = np.random.default_rng(seed)
        to_decode[rng.choice(len(jobs), size=min(sample, len(jobs)), replace=False)] = True
    from tqdm import tqdm

    for path, dec in tqdm(
        list(zip(jobs, to_decode, strict=True)),
        desc="images",
        unit="img",
        disable=not progress or None,
        leave=False,
    ):
        probs, header_read, decoded = _image_problems(
            path, ds.camera, decode=bool(dec), imread=_imread
        )
        report.problems += probs
        report.n_header_checked += header_read
        report.n_decoded += decoded
    return report


__all__ = [
    "KINDS",
    "Problem",
    "Report",
    "check_images",
    "describe_problems",
    "same_aspect",
    "usable_image_problem",
    "validate_dataset",
]
