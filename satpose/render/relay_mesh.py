"""``relay``: a second built-in spacecraft, made to look nothing like Tango.

A hexagonal-prism bus (MLI foil) standing on its bottom face, one long solar wing
on a boom to +y (cells on both faces), a dish antenna (an open cone, so the mesh is
drawn double-sided) on a mast at the top with a feed rod through its centre, and a
whip antenna under the bus. Body frame: origin at the centre of the bottom face, z up
through the top face, metres. Its 12 keypoints are vertices of this mesh.

The keypoints are corners that an image tells apart: the bus corners beside the
wing's side and the top corners opposite it, the wing's corners and the two tips. A
first set of 16 put a keypoint on every top corner of the six-fold bus and one on
the dish's round rim; fine-tuned on it, 91 % of the keypoints more than 8 px off lay
on another keypoint's true place (docs/own_spacecraft.md).
"""

from __future__ import annotations

import numpy as np

from satpose.render.mesh import MLI, ROD, SOLAR, STRUCTURE, Mesh, assemble, box_faces, quad, rod

#: Bus: circumradius and height (m); corner k at angle 60k degrees (a flat side at +y).
BUS_RADIUS = 0.5
BUS_HEIGHT = 0.8
#: Solar wing: a plate in the x = 0 plane, y from WING_Y[0] to WING_Y[1], z from
#: WING_Z[0] to WING_Z[1], WING_THICKNESS thick; its boom leaves the +y side at mid-height.
WING_Y = (0.95, 2.55)
WING_Z = (0.05, 0.75)
WING_THICKNESS = 0.02
BOOM_RADIUS = 0.02
#: Dish: apex on the mast's top, rim radius and height, sides of its cone.
MAST_TOP = 0.95
DISH_RADIUS = 0.35
DISH_RIM_Z = 1.15
DISH_SIDES = 16
FEED_TIP = np.array([0.0, 0.0, 1.35])
#: Whip antenna under the bus.
WHIP_BASE = np.array([-0.2, -0.2, 0.0])
WHIP_TIP = np.array([-0.45, -0.45, -0.35])


def _corner(k: int, z: float) -> np.ndarray:
    a = np.deg2rad(60.0 * k)
    return np.array([BUS_RADIUS * np.cos(a), BUS_RADIUS * np.sin(a), z])


def relay_keypoints() -> np.ndarray:
    """(12, 3): the top then bottom corners of the side facing the wing (corners 1 and
    2), the top corners of the opposite side (4 and 5), the wing's outer then inner
    corners (low, high), the feed tip and the whip tip."""
    pts = [_corner(k, BUS_HEIGHT) for k in (1, 2)] + [_corner(k, 0.0) for k in (1, 2)]
    pts += [_corner(k, BUS_HEIGHT) for k in (4, 5)]
    pts += [[0.0, WING_Y[1], WING_Z[0]], [0.0, WING_Y[1], WING_Z[1]]]
    pts += [[0.0, WING_Y[0], WING_Z[0]], [0.0, WING_Y[0], WING_Z[1]]]
    pts += [FEED_TIP, WHIP_TIP]
    return np.array(pts, dtype=np.float64)


#: Wireframe for overlays: the bus side facing the wing, the top corners across the
#: bus, the wing, and the tips to the nearest top corner.
RELAY_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 3), (3, 2), (2, 0), (1, 4), (4, 5), (5, 0),
    (6, 7), (7, 9), (9, 8), (8, 6), (0, 10), (4, 11),
)  # fmt: skip


def _fan(centre: np.ndarray, ring: np.ndarray, material: int, outward: np.ndarray):
    """Triangles from ``centre`` to each edge of the closed polygon ``ring``, one flat
    normal on ``outward``'s side of each."""
    nxt = np.roll(ring, -1, axis=0)
    tris = np.stack([np.broadcast_to(centre, ring.shape), ring, nxt], axis=1)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n *= np.where(n @ outward < 0, -1.0, 1.0)[:, None]
    verts = tris.reshape(-1, 3)
    return verts, np.repeat(n, 3, axis=0), np.full(len(verts), material), verts


def _bus() -> list:
    top = np.array([_corner(k, BUS_HEIGHT) for k in range(6)])
    bottom = np.array([_corner(k, 0.0) for k in range(6)])
    parts = [
        _fan(np.array([0.0, 0.0, BUS_HEIGHT]), top, MLI, np.array([0.0, 0.0, 1.0])),
        _fan(np.zeros(3), bottom, MLI, np.array([0.0, 0.0, -1.0])),
    ]
    for k in range(6):
        j = (k + 1) % 6
        out = top[k] + top[j]
        parts.append(quad(bottom[k], bottom[j], top[j], top[k], MLI, outward=out * [1, 1, 0]))
    return parts


def _wing() -> list:
    h = WING_THICKNESS / 2
    (y0, y1), (z0, z1) = WING_Y, WING_Z
    face = np.array([[0.0, y0, z0], [0.0, y1, z0], [0.0, y1, z1], [0.0, y0, z1]])
    corners = np.concatenate([face + [h, 0, 0], face - [h, 0, 0]])
    plate = box_faces(corners, SOLAR)
    edges = [(v, n, np.full_like(m, STRUCTURE), a) for v, n, m, a in plate[2:]]
    side = BUS_RADIUS * np.cos(np.deg2rad(30.0))
    mid_z = BUS_HEIGHT / 2
    boom = rod(np.array([0.0, side, mid_z]), np.array([0.0, y0, mid_z]), BOOM_RADIUS, 8, ROD)
    return plate[:2] + edges + boom


def _dish() -> list:
    apex = np.array([0.0, 0.0, MAST_TOP])
    mast = rod(np.array([0.0, 0.0, BUS_HEIGHT]), apex, 0.03, 8, STRUCTURE)
    ang = 2 * np.pi * np.arange(DISH_SIDES) / DISH_SIDES
    rim = np.stack(
        [DISH_RADIUS * np.cos(ang), DISH_RADIUS * np.sin(ang), np.full(DISH_SIDES, DISH_RIM_Z)],
        axis=1,
    )
    # the dish's outside faces down and out, away from its axis above the rim
    cone = _fan(apex, rim, STRUCTURE, np.array([0.0, 0.0, -1.0]))
    return [*mast, cone, *rod(apex, FEED_TIP, 0.01, 8, ROD)]


def relay_mesh() -> Mesh:
    """The relay spacecraft's render mesh (double-sided: the dish is an open cone)."""
    parts = _bus() + _wing() + _dish() + rod(WHIP_BASE, WHIP_TIP, 0.008, 8, ROD)
    return assemble(parts, closed=False)


__all__ = ["RELAY_EDGES", "relay_keypoints", "relay_mesh"]
