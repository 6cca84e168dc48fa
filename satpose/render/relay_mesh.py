"""``relay``: a second built-in spacecraft, made to look nothing like Tango.

A box bus (MLI foil) longer in x than in y, one solar wing on a short boom to +y,
tilted about the boom so that no common view sees it edge-on (cells on its upper
face, a bright structure back), a dish antenna off the bus's axis (an open cone, so
the mesh is drawn double-sided) with a feed rod, and a whip antenna off the -x face.
Body frame: origin at the centre of the bus's bottom face, z up, metres. Its 12
keypoints are vertices of this mesh.

Every appendage sits on one side only, so an image tells the bus's corners apart
(the wing says +y, the dish the top, the whip -x). A first relay had a six-fold
(hexagonal) bus, a dark wing seen edge-on from most sides and a small dark dish:
fine-tuned on it, the keypoints that missed by more than 8 px nearly all (87-91 %)
landed on another keypoint's true place, and the poses stayed near 60 deg off
(docs/own_spacecraft.md).
"""

from __future__ import annotations

import numpy as np

from satpose.render.mesh import MLI, ROD, SOLAR, STRUCTURE, Mesh, assemble, box_faces, rod

#: Bus: half-sides in x and y, and height (m).
BUS_HALF = (0.45, 0.3)
BUS_HEIGHT = 0.7
#: Solar wing: half-width in x, y from WING_Y[0] to WING_Y[1] at height WING_Z,
#: WING_THICKNESS thick, tilted WING_TILT_DEG about its boom (the y axis).
WING_HALF_X = 0.32
WING_Y = (0.45, 1.45)
WING_Z = 0.4
WING_THICKNESS = 0.02
WING_TILT_DEG = 30.0
BOOM_RADIUS = 0.02
#: Dish: its mast's foot on the top face, apex, rim radius and height, cone sides.
DISH_AXIS = np.array([0.18, -0.1])
MAST_TOP = 0.85
DISH_RADIUS = 0.28
DISH_RIM_Z = 1.0
DISH_SIDES = 16
FEED_TIP_Z = 1.15
#: Whip antenna off the -x face.
WHIP_BASE = np.array([-0.45, 0.15, 0.25])
WHIP_TIP = np.array([-0.85, 0.15, 0.05])


def _bus_corners() -> np.ndarray:
    """(8, 3): top corners 0..3 then the bottom ones below them (box_faces' order)."""
    (hx, hy), h = BUS_HALF, BUS_HEIGHT
    ring = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    return np.concatenate([np.c_[ring, np.full(4, h)], np.c_[ring, np.zeros(4)]])


def _wing_corners() -> np.ndarray:
    """(8, 3): the wing plate's upper-face corners then the lower face's, tilted."""
    t = np.deg2rad(WING_TILT_DEG)
    across = np.array([np.cos(t), 0.0, np.sin(t)])  # the plate's width direction
    normal = np.array([-np.sin(t), 0.0, np.cos(t)])
    face = []
    for y, side in ((WING_Y[1], 1), (WING_Y[1], -1), (WING_Y[0], -1), (WING_Y[0], 1)):
        face.append(np.array([0.0, y, WING_Z]) + side * WING_HALF_X * across)
    face = np.array(face)
    h = WING_THICKNESS / 2
    return np.concatenate([face + h * normal, face - h * normal])


def relay_keypoints() -> np.ndarray:
    """(12, 3): the bus's four top corners, its two bottom corners away from the wing,
    the wing's outer then inner corners (upper face), the feed tip and the whip tip."""
    bus, wing = _bus_corners(), _wing_corners()
    feed = np.array([*DISH_AXIS, FEED_TIP_Z])
    return np.concatenate([bus[:4], bus[6:8], wing[:4], [feed, WHIP_TIP]])


#: Wireframe for overlays: the top face, the bus's -y side, the wing, and the tips
#: to the nearest top corner.
RELAY_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 0), (2, 4), (3, 5), (4, 5),
    (6, 7), (7, 8), (8, 9), (9, 6), (3, 10), (1, 11),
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


def _wing() -> list:
    c = _wing_corners()
    plate = box_faces(c, SOLAR)
    # box_faces: [upper face, lower face, four edges]; the back and edges are structure
    back = [(v, n, np.full_like(m, STRUCTURE), a) for v, n, m, a in plate[1:]]
    boom = rod(
        np.array([0.0, BUS_HALF[1], WING_Z]),
        np.array([0.0, WING_Y[0], WING_Z]),
        BOOM_RADIUS,
        8,
        ROD,
    )
    return plate[:1] + back + boom


def _dish() -> list:
    foot = np.array([*DISH_AXIS, BUS_HEIGHT])
    apex = np.array([*DISH_AXIS, MAST_TOP])
    mast = rod(foot, apex, 0.03, 8, STRUCTURE)
    ang = 2 * np.pi * np.arange(DISH_SIDES) / DISH_SIDES
    rim = np.stack(
        [
            DISH_AXIS[0] + DISH_RADIUS * np.cos(ang),
            DISH_AXIS[1] + DISH_RADIUS * np.sin(ang),
            np.full(DISH_SIDES, DISH_RIM_Z),
        ],
        axis=1,
    )
    # the dish's outside faces down and out, away from its axis above the rim
    cone = _fan(apex, rim, STRUCTURE, np.array([0.0, 0.0, -1.0]))
    feed = np.array([*DISH_AXIS, FEED_TIP_Z])
    return [*mast, cone, *rod(apex, feed, 0.01, 8, ROD)]


def relay_mesh() -> Mesh:
    """The relay spacecraft's render mesh (double-sided: the dish is an open cone)."""
    parts = box_faces(_bus_corners(), MLI) + _wing() + _dish()
    parts += rod(WHIP_BASE, WHIP_TIP, 0.008, 8, ROD)
    return assemble(parts, closed=False)


__all__ = ["RELAY_EDGES", "relay_keypoints", "relay_mesh"]
