"""The :class:`Spacecraft` record and its ``spacecraft.json`` file."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from satpose.errors import SatposeError
from satpose.fileio import atomic_write_text, read_json
from satpose.tango import SPAN as TANGO_SPAN

SPACECRAFT_FILE = "spacecraft.json"
#: Fewest keypoints a pose can be solved from (PnP).
MIN_KEYPOINTS = 4
#: Tango's span (m) about its body centre: the size the pose sampler's distances
#: were chosen for; another object's distances scale with its span over this.
REFERENCE_SPAN = TANGO_SPAN


@dataclass(frozen=True, eq=False)
class Spacecraft:
    """A target object.

    ``keypoints`` (K, 3) and ``centre`` (3,) are body-frame metres; ``span`` is the
    radius about ``centre`` that holds most of its outline (the pose sampler keeps
    it in frame) and ``bounding_radius`` the radius about the body origin that holds
    all of it. ``mesh`` names where the shape comes from: ``builtin:NAME`` or the
    file name of a mesh, with ``mesh_sha256`` the hash of that file's bytes.
    """

    name: str
    keypoints: np.ndarray
    centre: np.ndarray
    span: float
    bounding_radius: float
    edges: tuple[tuple[int, int], ...] = ()
    mesh: str = ""
    mesh_sha256: str | None = None
    extent: tuple[float, float, float] | None = None  # the mesh's box size (m)
    extra: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        kp = np.asarray(self.keypoints, dtype=np.float64)
        if kp.ndim != 2 or kp.shape[1] != 3 or not np.isfinite(kp).all():
            raise SatposeError(f"{self.name}: keypoints must be a list of finite [x, y, z]")
        if len(kp) < MIN_KEYPOINTS:
            raise SatposeError(
                f"{self.name}: {len(kp)} keypoints; PnP needs at least {MIN_KEYPOINTS}"
            )
        for i, j in self.edges:
            if not (0 <= i < len(kp) and 0 <= j < len(kp)):
                raise SatposeError(f"{self.name}: edge ({i}, {j}) names a missing keypoint")
        kp.setflags(write=False)
        object.__setattr__(self, "keypoints", kp)
        c = np.asarray(self.centre, dtype=np.float64).reshape(3)
        c.setflags(write=False)
        object.__setattr__(self, "centre", c)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Spacecraft) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.identity)

    @property
    def n_keypoints(self) -> int:
        return len(self.keypoints)

    @property
    def distance_scale(self) -> float:
        """How much farther than Tango this object is placed to fill the image alike."""
        return float(self.span) / REFERENCE_SPAN

    @property
    def identity(self) -> str:
        """A short hash of what a model depends on: the keypoints (to 1e-6 m) and the
        mesh. Two records with the same identity describe the same object."""
        h = hashlib.sha256()
        h.update(np.round(self.keypoints, 6).astype("<f8").tobytes())
        h.update((self.mesh_sha256 or self.mesh).encode())
        return h.hexdigest()[:16]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "keypoints": np.round(self.keypoints, 9).tolist(),
            "edges": [list(e) for e in self.edges],
            "centre": np.round(self.centre, 9).tolist(),
            "span": float(self.span),
            "bounding_radius": float(self.bounding_radius),
            "mesh": self.mesh,
            "mesh_sha256": self.mesh_sha256,
            "extent": None if self.extent is None else [float(v) for v in self.extent],
            "identity": self.identity,
            **self.extra,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "spacecraft") -> Spacecraft:
        try:
            known = {
                "name": str(d["name"]),
                "keypoints": np.asarray(d["keypoints"], dtype=np.float64),
                "centre": np.asarray(d["centre"], dtype=np.float64),
                "span": float(d["span"]),
                "bounding_radius": float(d["bounding_radius"]),
                "edges": tuple((int(a), int(b)) for a, b in d.get("edges", [])),
                "mesh": str(d.get("mesh", "")),
                "mesh_sha256": d.get("mesh_sha256"),
                "extent": None if d.get("extent") is None else tuple(d["extent"]),
            }
        except (KeyError, TypeError, ValueError) as e:
            raise SatposeError(f"{source}: not a spacecraft record ({e!r})") from e
        skip = set(known) | {"identity"}
        return cls(**known, extra={k: v for k, v in d.items() if k not in skip})


def read_spacecraft(folder: str | Path) -> Spacecraft:
    """The spacecraft of a dataset, run or export folder: its ``spacecraft.json``, or
    Tango when the folder has none (everything made before the file existed)."""
    path = Path(folder) / SPACECRAFT_FILE
    if not path.is_file():
        from satpose.spacecraft.builtin import builtin

        return builtin("tango")
    return Spacecraft.from_dict(read_json(path), source=str(path))


def write_spacecraft(folder: str | Path, spacecraft: Spacecraft) -> Path:
    """Write ``folder/spacecraft.json`` atomically and return its path."""
    path = Path(folder) / SPACECRAFT_FILE
    atomic_write_text(path, json.dumps(spacecraft.to_dict(), indent=1) + "\n")
    return path


def check_same_spacecraft(expected: Spacecraft, got: Spacecraft, *, what: str) -> None:
    """SatposeError when ``got`` (of ``what``, e.g. a dataset's path) is another
    object than ``expected`` (the run's)."""
    if expected.identity != got.identity:
        raise SatposeError(
            f"{what}: shows {got.name!r} ({got.n_keypoints} keypoints, {got.identity}), "
            f"but the model is for {expected.name!r} "
            f"({expected.n_keypoints} keypoints, {expected.identity})"
        )


__all__ = [
    "MIN_KEYPOINTS",
    "REFERENCE_SPAN",
    "SPACECRAFT_FILE",
    "Spacecraft",
    "check_same_spacecraft",
    "read_spacecraft",
    "write_spacecraft",
]
