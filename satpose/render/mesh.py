"""A Tango-like spacecraft built in code from SLAB's published keypoints.

Tango's CAD model is not public, so the mesh is made from what is known: the
body is the frustum whose 8 corners are keypoints 0-7, a thin solar panel sits
on the top face, and three thin rods end exactly at the antenna keypoints 8-10.
Every triangle carries a material id (:data:`MLI`, :data:`SOLAR`, :data:`ROD`,
:data:`STRUCTURE`) that the renderer turns into foil, solar cells or metal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from satpose.tango import KEYPOINTS

MLI, SOLAR, ROD, STRUCTURE = 0, 1, 2, 3

#: Solar panel: inset from the top-face edge and thickness (m).
PANEL_INSET = 0.012
PANEL_THICKNESS = 0.006
#: Antenna rods: radius (m), number of sides, and where each rod leaves the body.
ROD_RADIUS = 0.007
ROD_SIDES = 8
ANTENNA_BASES = np.array(
    [
        [-0.330, 0.345, 0.300],  # rod to keypoint 8, near top corner 1
        [0.330, 0.345, 0.300],  # rod to keypoint 9, near top corner 2
        [0.330, -0.345, 0.300],  # rod to keypoint 10, near top corner 3
    ]
)


@dataclass(frozen=True)
class Mesh:
    """Flat-shaded triangle soup: ``vertices`` (T*3, 3), ``normals`` (T*3, 3) and
    ``materials`` (T*3,) per vertex, three consecutive vertices per triangle.

    ``anchors`` (T*3, 3) is, for a rod vertex, the point on the rod's axis it was
    built around (the renderer widens rods thinner than a pixel about it), and the
    vertex itself elsewhere. ``closed``: a closed surface with outward normals, whose
    back faces never show (the renderer culls them); any other mesh is drawn
    double-sided.
    """

    vertices: np.ndarray
    normals: np.ndarray
    materials: np.ndarray
    anchors: np.ndarray | None = None
    closed: bool = False

    @property
    def n_triangles(self) -> int:
        return len(self.vertices) // 3

    def oriented(self) -> Mesh:
        """The same mesh with every triangle wound counter-clockwise about its normal
        (seen from the side the normal points to), so back faces can be culled."""
        v = self.vertices.reshape(-1, 3, 3).copy()
        a = (self.vertices if self.anchors is None else self.anchors).reshape(-1, 3, 3).copy()
        n = self.normals.reshape(-1, 3, 3)[:, 0]
        flip = np.einsum("ij,ij->i", np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), n) < 0
        v[flip, 1], v[flip, 2] = v[flip, 2].copy(), v[flip, 1].copy()
        a[flip, 1], a[flip, 2] = a[flip, 2].copy(), a[flip, 1].copy()
        anchors = None if self.anchors is None else a.reshape(-1, 3)
        return Mesh(v.reshape(-1, 3), self.normals, self.materials, anchors, self.closed)

    def interleaved(self) -> np.ndarray:
        """(T*3, 10) float32 rows ``x y z nx ny nz material ax ay az`` for a vertex buffer."""
        anchors = self.vertices if self.anchors is None else self.anchors
        mats = self.materials[:, None].astype(np.float64)
        return np.concatenate([self.vertices, self.normals, mats, anchors], axis=1).astype(
            np.float32
        )


def quad(a, b, c, d, material: int, outward: np.ndarray | None = None):
    """Two triangles of the planar quad a-b-c-d with a flat normal (pointing
    away from ``outward``'s opposite, i.e. along ``outward`` when given)."""
    a, b, c, d = (np.asarray(p, dtype=np.float64) for p in (a, b, c, d))
    n = np.cross(b - a, d - a)
    n /= np.linalg.norm(n)
    if outward is not None and np.dot(n, outward) < 0:
        n = -n
    verts = np.array([a, b, c, a, c, d])
    return verts, np.tile(n, (6, 1)), np.full(6, material), verts


def box_faces(corners: np.ndarray, material: int):
    """The 6 faces of a hexahedron given its corners as [top 0..3, bottom 4..7]
    (the same winding on both faces), normals pointing away from its centre."""
    centre = corners.mean(axis=0)
    faces = [(0, 1, 2, 3), (4, 5, 6, 7)] + [
        (i, (i + 1) % 4, (i + 1) % 4 + 4, i + 4) for i in range(4)
    ]
    parts = []
    for f in faces:
        face = corners[list(f)]
        parts.append(quad(*face, material, outward=face.mean(axis=0) - centre))
    return parts


def rod(base: np.ndarray, tip: np.ndarray, radius: float, sides: int, material: int):
    """A capped prism from ``base`` to ``tip`` (the tip cap's centre is ``tip``)."""
    axis = tip - base
    axis_n = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis_n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis_n, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis_n, u)
    ang = 2 * np.pi * np.arange(sides) / sides
    ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
    parts = []
    for i in range(sides):
        j = (i + 1) % sides
        p0, p1 = base + ring[i], base + ring[j]
        q0, q1 = tip + ring[i], tip + ring[j]
        verts, normals, mats, _ = quad(p0, p1, q1, q0, material, outward=ring[i] + ring[j])
        # the quad's vertices are p0 p1 q1 p0 q1 q0: anchored on base, base, tip, ...
        parts.append((verts, normals, mats, np.array([base, base, tip, base, tip, tip])))
    for centre, out in ((tip, axis_n), (base, -axis_n)):
        tris = np.array(
            [[centre, centre + ring[i], centre + ring[(i + 1) % sides]] for i in range(sides)]
        )
        k = 3 * sides
        parts.append(
            (
                tris.reshape(-1, 3),
                np.tile(out, (k, 1)),
                np.full(k, material),
                np.tile(centre, (k, 1)),
            )
        )
    return parts


def tango_mesh() -> Mesh:
    """The Tango-like model: frustum body (MLI foil), top solar panel, three rods."""
    kp = np.asarray(KEYPOINTS, dtype=np.float64)
    parts = box_faces(kp[:8], MLI)

    top = kp[:4].copy()
    centre_xy = top[:, :2].mean(axis=0)
    inset = top.copy()
    inset[:, :2] = centre_xy + (top[:, :2] - centre_xy) * (
        1 - PANEL_INSET / np.abs(top[:, :2] - centre_xy)
    )
    panel_top = inset + [0.0, 0.0, PANEL_THICKNESS]
    panel = box_faces(np.concatenate([panel_top, inset]), SOLAR)
    # Only the panel's top face is cells; its thin edges are structure.
    parts.append(panel[0])
    parts += [(v, n, np.full_like(m, STRUCTURE), a) for v, n, m, a in panel[2:]]

    for base, tip in zip(ANTENNA_BASES, kp[8:], strict=True):
        parts += rod(base, tip, ROD_RADIUS, ROD_SIDES, ROD)

    return assemble(parts, closed=True)


#: Meshes with more distinct vertices are framed by their convex hull's vertices.
HULL_POINTS = 2000


def mesh_bounds(mesh: Mesh) -> tuple[np.ndarray, float]:
    """The centre of the mesh's bounding box and the radius about it that holds it."""
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    centre = (lo + hi) / 2
    return centre, float(np.linalg.norm(mesh.vertices - centre, axis=1).max())


def frame_points(vertices: np.ndarray) -> np.ndarray:
    """The distinct vertices, or for a large mesh its convex hull's: the same image box
    and nearest depth for any pose in front of the camera."""
    points = np.unique(vertices, axis=0)
    if len(points) > HULL_POINTS:
        from scipy.spatial import ConvexHull

        points = points[ConvexHull(points).vertices]
    return points


def assemble(parts: list, *, closed: bool = False) -> Mesh:
    """One :class:`Mesh` from ``(vertices, normals, materials, anchors)`` parts (as
    :func:`quad`, :func:`box_faces` and :func:`rod` make them)."""
    verts = np.concatenate([p[0] for p in parts])
    normals = np.concatenate([p[1] for p in parts])
    mats = np.concatenate([p[2] for p in parts]).astype(np.int32)
    anchors = np.concatenate([p[3] for p in parts])
    return Mesh(verts, normals, mats, anchors, closed)


__all__ = [
    "MLI",
    "ROD",
    "SOLAR",
    "STRUCTURE",
    "Mesh",
    "assemble",
    "box_faces",
    "frame_points",
    "mesh_bounds",
    "quad",
    "rod",
    "tango_mesh",
]
