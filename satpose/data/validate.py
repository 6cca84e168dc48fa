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
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from satpose.data.labels import FILENAME_KEY, Q_KEY, Label, label_from_dict
from satpose.data.layout import Dataset, split_paths, unsafe_filename
from satpose.errors import SatposeError
from satpose.fileio import read_json
from satpose.geometry import Camera, project_points
from satpose.tango import KEYPOINTS

Decode = Literal["all", "sample", "none"]
QUAT_NORM_TOL = 1e-3
_TOL_PX = 0.5  # boxes may reach half a pixel past the outermost pixel centres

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
            "camera": {
                "width": self.camera.width,
                "height": self.camera.height,
                "fx": self.camera.fx,
                "fy": self.camera.fy,
                "cx": self.camera.cx,
                "cy": self.camera.cy,
                "dist": list(self.camera.dist),
            },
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


# --- image headers -----------------------------------------------------------------
# Hand-written because OpenCV has no header-only reader (and Pillow is not a
# dependency): reading a few bytes of each PNG / JPEG gives its size, channels,
# bit depth and whether the file ends with its end marker, for every image in
# milliseconds, without decoding it.

_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}  # colour type -> channels (palette: colour)
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class ImageHeader:
    format: str
    width: int
    height: int
    channels: int
    bit_depth: int
    complete: bool  # the file ends with the format's end marker


def read_image_header(path: str | Path) -> ImageHeader | None:
    """Size, channels and bit depth of a PNG or JPEG from its header, and whether
    its end marker is present. None for other formats; ValueError for a PNG / JPEG
    whose header is damaged."""
    with open(path, "rb") as f:
        head = f.read(32)
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - 64))
        tail = f.read()
        if head.startswith(_PNG_SIG):
            if len(head) < 26 or head[12:16] != b"IHDR":
                raise ValueError("PNG header is damaged")
            w, h, depth, ctype = struct.unpack(">IIBB", head[16:26])
            if ctype not in _PNG_CHANNELS:
                raise ValueError(f"PNG colour type {ctype} is invalid")
            return ImageHeader("png", w, h, _PNG_CHANNELS[ctype], depth, tail.endswith(_PNG_END))
        if head.startswith(b"\xff\xd8"):
            f.seek(2)
            while True:
                b = f.read(1)
                while b == b"\xff":  # fill bytes before a marker
                    b = f.read(1)
                if not b:
                    raise ValueError("JPEG ends before its frame header")
                marker = b[0]
                if marker == 0xD8 or 0xD0 <= marker <= 0xD7 or marker == 0x01:
                    continue  # markers without a length
                seg = f.read(2)
                if len(seg) < 2:
                    raise ValueError("JPEG ends before its frame header")
                (length,) = struct.unpack(">H", seg)
                if marker in _JPEG_SOF:
                    sof = f.read(6)
                    if len(sof) < 6:
                        raise ValueError("JPEG frame header is cut off")
                    depth, h, w, nc = struct.unpack(">BHHB", sof)
                    return ImageHeader("jpeg", w, h, nc, depth, b"\xff\xd9" in tail)
                if length < 2:
                    raise ValueError("JPEG segment length is invalid")
                f.seek(length - 2, 1)
    suffix = os.path.splitext(path)[1].lower()
    if suffix in (".jpg", ".jpeg", ".png"):
        raise ValueError(f"not a {'PNG' if suffix == '.png' else 'JPEG'} file (bad signature)")
    return None


def _image_problems(
    path: str | Path, camera: Camera, *, decode: bool, imread: Callable
) -> tuple[list[Problem], bool, bool]:
    """Problems of one image; also whether its header was read and whether it was decoded.

    One problem per image at most for missing / unreadable / truncated files
    (decoding a truncated file would only repeat it).
    """
    shown = str(path)
    try:
        header = read_image_header(path)
    except FileNotFoundError:
        return [Problem(shown, "image is missing", "missing_image")], False, False
    except IsADirectoryError:
        return [Problem(shown, "is a folder, not an image", "unreadable_image")], False, False
    except OSError as e:
        return (
            [Problem(shown, f"image is unreadable ({e.strerror})", "unreadable_image")],
            False,
            False,
        )
    except ValueError as e:
        return [Problem(shown, str(e), "unreadable_image")], False, False
    if header is not None and not header.complete:
        reason = f"truncated {header.format.upper()} (no end marker)"
        return [Problem(shown, reason, "truncated_image")], True, False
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


def _imread(path: str | Path):
    import cv2

    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


# --- label checks ------------------------------------------------------------------


def _pose_problems(labels: list[Label], shown: str, camera: Camera) -> list[Problem]:
    """Vectorised checks of the poses of one split."""
    out: list[Problem] = []
    posed = [i for i, lb in enumerate(labels) if lb.q is not None or lb.r is not None]
    for i in posed:
        lb = labels[i]
        if (lb.q is None) != (lb.r is None):
            missing = "r_Vo2To_vbs_true" if lb.r is None else "the quaternion"
            out.append(Problem(shown, f"pose has no {missing}", "incomplete_pose", lb.filename))
    idx = np.array([i for i in posed if labels[i].q is not None and labels[i].r is not None], int)
    if idx.size == 0:
        return out
    q = np.stack([labels[i].q for i in idx])
    r = np.stack([labels[i].r for i in idx])
    with np.errstate(invalid="ignore", over="ignore"):
        norm = np.linalg.norm(q, axis=1)
    q_nan = ~np.all(np.isfinite(q), axis=1)
    q_zero = ~q_nan & (norm < 1e-12)
    q_off = ~q_nan & ~q_zero & (np.abs(norm - 1.0) > QUAT_NORM_TOL)
    r_bad = ~np.all(np.isfinite(r), axis=1)
    behind = ~r_bad & (r[:, 2] <= 0)
    good = ~(q_nan | q_zero | r_bad | behind)
    outside = np.zeros_like(good)
    if np.any(good):
        outside[good] = ~keypoints_in_frame(q[good], r[good], camera).any(axis=1)
    checks = (  # (which labels, problem code, message for label j), in report order
        (q_nan, "quaternion_nan", lambda j: "quaternion is NaN or infinite"),
        (q_zero, "quaternion_zero", lambda j: "quaternion is zero"),
        (
            q_off,
            "quaternion_not_unit",
            lambda j: f"quaternion norm {norm[j]:.6g} is not 1 (tolerance {QUAT_NORM_TOL:g})",
        ),
        (r_bad, "translation_nonfinite", lambda j: "translation is NaN or infinite"),
        (behind, "behind_camera", lambda j: f"translation z = {r[j, 2]:.6g} m: behind the camera"),
        (
            outside,
            "outside_frame",
            lambda j: f"spacecraft fully outside the frame (r = {np.round(r[j], 3).tolist()} m)",
        ),
    )
    for mask, code, message in checks:
        for j in np.flatnonzero(mask):
            out.append(Problem(shown, message(j), code, labels[idx[j]].filename))
    return out


def keypoints_in_frame(q: np.ndarray, r: np.ndarray, camera: Camera) -> np.ndarray:
    """``(N, 11)`` bools: which Tango keypoints project inside the image (pixel
    centres at integers, so the image spans -0.5 .. size - 0.5). Points behind the
    camera, or folded back by the distortion model, count as outside."""
    uv = project_points(KEYPOINTS, np.atleast_2d(q), np.atleast_2d(r), camera)
    with np.errstate(invalid="ignore"):
        return (
            (uv[..., 0] >= -0.5)
            & (uv[..., 0] <= camera.width - 0.5)
            & (uv[..., 1] >= -0.5)
            & (uv[..., 1] <= camera.height - 0.5)
        )


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)


def _extra_problems(lb: Label, shown: str, camera: Camera, root: Path) -> list[Problem]:
    """Checks of satpose's extra fields (bbox, keypoints, keypoints_visible, mask)."""
    out: list[Problem] = []
    ex = lb.extra
    if "bbox" in ex:
        b = ex["bbox"]
        if not (isinstance(b, list) and len(b) == 4 and all(_is_number(v) for v in b)):
            out.append(
                Problem(shown, f"bbox must be 4 finite numbers, got {b!r}", "bbox", lb.filename)
            )
        else:
            x0, y0, x1, y1 = b
            lo, hx, hy = -0.5 - _TOL_PX, camera.width - 0.5 + _TOL_PX, camera.height - 0.5 + _TOL_PX
            if not (x0 < x1 and y0 < y1):
                out.append(
                    Problem(
                        shown,
                        f"bbox {b} needs x_min < x_max and y_min < y_max",
                        "bbox",
                        lb.filename,
                    )
                )
            elif not (lo <= x0 and x1 <= hx and lo <= y0 and y1 <= hy):
                out.append(
                    Problem(
                        shown,
                        f"bbox {b} is not within the {camera.width}x{camera.height} image",
                        "bbox",
                        lb.filename,
                    )
                )
    if "keypoints" in ex:
        k = ex["keypoints"]
        ok = (
            isinstance(k, list)
            and len(k) == len(KEYPOINTS)
            and all(
                isinstance(p, list) and len(p) == 2 and all(v is None or _is_number(v) for v in p)
                for p in k
            )
        )
        if not ok:
            out.append(
                Problem(
                    shown,
                    f"keypoints must be {len(KEYPOINTS)} x [u, v] numbers (null: not projectable)",
                    "keypoints",
                    lb.filename,
                )
            )
    if "keypoints_visible" in ex:
        v = ex["keypoints_visible"]
        if not (
            isinstance(v, list) and len(v) == len(KEYPOINTS) and all(isinstance(x, bool) for x in v)
        ):
            out.append(
                Problem(
                    shown,
                    f"keypoints_visible must be {len(KEYPOINTS)} booleans",
                    "keypoints",
                    lb.filename,
                )
            )
    if "mask" in ex:
        m = ex["mask"]
        if not isinstance(m, str) or not m:
            out.append(
                Problem(
                    shown,
                    f"mask must be a path relative to the dataset root, got {m!r}",
                    "mask",
                    lb.filename,
                )
            )
        elif why := unsafe_filename(m):
            out.append(Problem(shown, f"mask {m!r}: {why}", "mask", lb.filename))
        elif not (root / m).is_file():
            out.append(Problem(str(root / m), "mask file is missing", "mask", lb.filename))
    return out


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
            report.problems += _extra_problems(lb, shown, ds.camera, root)
        report.problems += _pose_problems(labels, shown, ds.camera)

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
    "ImageHeader",
    "Problem",
    "Report",
    "keypoints_in_frame",
    "read_image_header",
    "validate_dataset",
]
