"""Pinhole camera with OpenCV distortion (k1, k2, p1, p2, k3).

Image coordinates follow OpenCV: pixel centres at integer (u, v), u = column.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from satpose.errors import SatposeError

SPEED_FOCAL_PX = 0.0176 / 5.86e-6  # 17.6 mm lens, 5.86 um pixels: 3003.413 px


@dataclass(frozen=True)
class Camera:
    """Intrinsics of one camera: focal lengths and principal point in pixels,
    image size, and OpenCV distortion coefficients ``[k1, k2, p1, p2, k3]``."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    dist: tuple[float, float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        # Store plain floats so that cameras compare and hash by value, whatever
        # sequence (list, numpy array) the distortion was given as.
        dist = tuple(float(d) for d in np.asarray(self.dist, dtype=np.float64).ravel())
        if len(dist) != 5:
            raise ValueError(f"distortion must be [k1, k2, p1, p2, k3], got {len(dist)} values")
        values = (self.fx, self.fy, self.cx, self.cy, *dist)
        if not all(np.isfinite(v) for v in values):
            raise ValueError("camera intrinsics must be finite")
        if self.fx <= 0 or self.fy <= 0 or self.width <= 0 or self.height <= 0:
            raise ValueError("focal lengths and image size must be positive")
        object.__setattr__(self, "dist", dist)

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def dist_coeffs(self) -> np.ndarray:
        """Distortion as the (5,) array OpenCV takes."""
        return np.asarray(self.dist, dtype=np.float64)

    @property
    def has_distortion(self) -> bool:
        return any(d != 0.0 for d in self.dist)

    @property
    def max_normalized_radius(self) -> float:
        """Largest undistorted radius ``sqrt(x^2 + y^2)`` (x = X/Z, y = Y/Z) where the
        radial model is still one-to-one (``inf`` without distortion).

        Past it, ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` turns back (for SPEED+ at
        r = 1.64, about 59 deg off axis, far outside the image), and OpenCV folds such
        points back into the frame; :func:`~satpose.geometry.project_points` marks
        them invalid instead.
        """
        k1, k2, _, _, k3 = self.dist
        # d/dr of r(1 + k1 r^2 + k2 r^4 + k3 r^6) = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3, s = r^2
        roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0])
        s = [z.real for z in roots if abs(z.imag) < 1e-12 and z.real > 0]
        return float(np.sqrt(min(s))) if s else float("inf")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return (self.width, self.height)

    @classmethod
    def speed(cls) -> Camera:
        """SPEED (2019) camera: 1920x1200, fx = fy = 3003.413 px, no distortion."""
        return cls(SPEED_FOCAL_PX, SPEED_FOCAL_PX, 960.0, 600.0, 1920, 1200)

    @classmethod
    def speedplus(cls) -> Camera:
        """SPEED+ (2021) camera from its published camera.json."""
        return cls(
            2988.5795163815555,
            2988.3401159176124,
            960.0,
            600.0,
            1920,
            1200,
            (
                -0.22383016606510672,
                0.51409797089106379,
                -0.00066499611998340662,
                -0.00021404771667484594,
                -0.13124227429077406,
            ),
        )

    @classmethod
    def from_json(cls, path: str | Path) -> Camera:
        """Read SPEED+'s ``camera.json`` (Nu, Nv, fx, fy, ccx, ccy, cameraMatrix, distCoeffs).

        ``cameraMatrix`` wins over the scalar fields when both are present (in the
        published file ``fx``/``fy`` are focal lengths in metres, ``ppx``/``ppy`` the
        pixel pitch in metres and ``ccx``/``ccy`` the principal point in pixels).
        """
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise SatposeError(f"{path}: cannot read camera file ({e})") from e
        if not isinstance(d, dict):
            raise SatposeError(f"{path}: not a SPEED+ camera file (expected a JSON object)")
        try:
            if "cameraMatrix" in d:
                K = np.asarray(d["cameraMatrix"], dtype=np.float64).reshape(3, 3)
                fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
            else:
                # Published units: focal length and pixel pitch in metres.
                fx = float(d["fx"]) / float(d["ppx"])
                fy = float(d["fy"]) / float(d["ppy"])
                cx, cy = d["ccx"], d["ccy"]
            dist = np.asarray(d.get("distCoeffs", [0.0] * 5), dtype=np.float64).ravel()
            if np.any(dist[5:] != 0):
                raise ValueError(
                    f"{dist.size} distortion coefficients; only [k1, k2, p1, p2, k3] are supported"
                )
            dist = np.concatenate([dist, np.zeros(5)])[:5]
            return cls(
                float(fx),
                float(fy),
                float(cx),
                float(cy),
                int(d["Nu"]),
                int(d["Nv"]),
                tuple(float(x) for x in dist),
            )
        except KeyError as e:
            raise SatposeError(f"{path}: not a SPEED+ camera file (missing field {e})") from e
        except (TypeError, ValueError, ZeroDivisionError) as e:
            raise SatposeError(f"{path}: not a SPEED+ camera file ({e})") from e

    @classmethod
    def from_name(cls, name: str | Path) -> Camera:
        """``speed``, ``speedplus`` or a path to a camera.json."""
        if str(name) == "speed":
            return cls.speed()
        if str(name) == "speedplus":
            return cls.speedplus()
        if not Path(name).is_file():
            raise SatposeError(f"{name}: not 'speed', 'speedplus' or an existing camera.json")
        return cls.from_json(name)

    def to_dict(self) -> dict:
        """Plain fields (pixels) for satpose's own records (run folders, exports)."""
        return {
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "dist": list(self.dist),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        """Inverse of :meth:`to_dict`; KeyError / ValueError / TypeError on bad fields."""
        return cls(
            float(d["fx"]),
            float(d["fy"]),
            float(d["cx"]),
            float(d["cy"]),
            int(d["width"]),
            int(d["height"]),
            tuple(float(v) for v in d.get("dist", [0.0] * 5)),
        )

    def to_json_dict(self) -> dict:
        """SPEED+ camera.json fields (pixel units; ``ppx``/``ppy`` as published: pixel pitch)."""
        return {
            "Nu": self.width,
            "Nv": self.height,
            "ppx": 5.86e-6,
            "ppy": 5.86e-6,
            "fx": self.fx * 5.86e-6,
            "fy": self.fy * 5.86e-6,
            "ccx": self.cx,
            "ccy": self.cy,
            "cameraMatrix": self.K.tolist(),
            "distCoeffs": list(self.dist),
        }

    def scaled(self, width: int, height: int) -> Camera:
        """The same camera for an image resized to ``width`` x ``height``.

        fx and cx scale with the width ratio, fy and cy with the height ratio;
        distortion coefficients act on normalised coordinates and are unchanged.
        (The exact scaling of a pixel-centre convention would shift c by
        ``(s - 1) / 2``; like OpenCV's ``resize`` users and SLAB's code we keep the
        plain ratio.)
        """
        sx, sy = width / self.width, height / self.height
        return Camera(
            self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, width, height, self.dist
        )
