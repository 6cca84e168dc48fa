"""``relay``: a second built-in spacecraft, made to look nothing like Tango.

A hexagonal-prism bus (MLI foil) standing on its bottom face, drawn out along x so
that its two end corners are unlike its four side ones, one solar wing on a boom to +y
(cells on both faces) standing higher than the bus, a dish antenna (an open cone, so
the mesh is drawn double-sided) on a mast over the bus's +x end with a feed rod
through its centre, and a whip antenna under its -x end. Body frame: origin at the
centre of the bottom face, z up through the top face, metres. Its 12 keypoints are
vertices of this mesh.

The design is the measured answer to the first relay's failure (docs/own_spacecraft.md):
a regular hexagon, the wing at the bus's mid-height and the dish on its axis made the
bus's corners look alike under a sixth of a turn and the whole object alike under a
half-turn about the wing, and put every keypoint but the bus's within 0.45 m of the
x = 0 plane, so a few pixels on the bus's corners turned the pose far about the wing.
The keypoints: the six top corners, the bottom end corners, the wing's outer corners
and the two tips.
"""

from __future__ import annotations

import numpy as np

from satpose.render.mesh import MLI, ROD, SOLAR, STRUCTURE, Mesh, assemble, box_faces, quad, rod

#: Bus: half-lengths along x and y of the hexagon's ellipse, and height (m); corner k
#: at angle 60k degrees on it (corners 0 and 3 the ends on x, a flat side at +y).
BUS_RX = 0.75
BUS_RY = 0.5
BUS_HEIGHT = 0.8
#: Solar wing: a plate in the x = 0 plane, y from WING_Y[0] to WING_Y[1], z from
#: WING_Z[0] to WING_Z[1], WING_THICKNESS thick; its boom leaves the +y side at BOOM_Z.
WING_Y = (0.85, 2.05)
WING_Z = (0.25, 1.05)
WING_THICKNESS = 0.02
BOOM_RADIUS = 0.02
BOOM_Z = 0.65
#: Dish: on a mast at DISH_X over the bus's +x end; apex on the mast's top, rim radius
#: and height, sides of its cone.
DISH_X = 0.4
MAST_TOP = 0.95
DISH_RADIUS = 0.3
DISH_RIM_Z = 1.12
DISH_SIDES = 16
FEED_TIP = np.array([DISH_X, 0.0, 1.35])
#: Whip antenna under the bus's -x end.
WHIP_BASE = np.array([-0.5, -0.15, 0.0])
WHIP_TIP = np.array([-0.85, -0.4, -0.35])


def _corner(k: int, z: float) -> np.ndarray:
    a = np.deg2rad(60.0 * k)
    return np.array([BUS_RX * np.cos(a), BUS_RY * np.sin(a), z])


def relay_keypoints() -> np.ndarray:
    """(12, 3): the bus's top corners 0 to 5, its bottom end corners (0, then 3), the
    wing's outer corners (low, high), the feed tip and the whip tip."""
    pts = [_corner(k, BUS_HEIGHT) for k in range(6)] + [_corner(k, 0.0) for k in (0, 3)]
    pts += [[0.0, WING_Y[1], WING_Z[0]], [0.0, WING_Y[1], WING_Z[1]]]
    pts += [FEED_TIP, WHIP_TIP]
    return np.array(pts, dtype=np.float64)


#: Wireframe for overlays: the top hexagon, the end edges down to the bottom, the
#: wing's outer edge to the wing-side top corners, and the tips to the nearest corner.
RELAY_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 0), (0, 6), (3, 7),
    (8, 9), (1, 9), (2, 8), (0, 10), (7, 11),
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
    side = _corner(1, BOOM_Z)[1]  # the +y side, between corners 1 and 2
    boom = rod(np.array([0.0, side, BOOM_Z]), np.array([0.0, y0, BOOM_Z]), BOOM_RADIUS, 8, ROD)
    return plate[:2] + edges + boom


def _dish() -> list:
    apex = np.array([DISH_X, 0.0, MAST_TOP])
    mast = rod(np.array([DISH_X, 0.0, BUS_HEIGHT]), apex, 0.03, 8, STRUCTURE)
    ang = 2 * np.pi * np.arange(DISH_SIDES) / DISH_SIDES
    rim = np.stack(
        [
            DISH_X + DISH_RADIUS * np.cos(ang),
            DISH_RADIUS * np.sin(ang),
            np.full(DISH_SIDES, DISH_RIM_Z),
        ],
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
