"""The Tango spacecraft (PRISMA mission): SLAB's 11 keypoints, body frame, metres."""

from __future__ import annotations

import numpy as np

#: Corners of the top face (0-3), of the bottom face (4-7), and the tips of the
#: three antennas (8-10). Body frame: origin at the bottom-face interface point,
#: z up through the top face.
KEYPOINTS: np.ndarray = np.array(
    [
        [-0.3700, -0.3850, 0.3215],
        [-0.3700, 0.3850, 0.3215],
        [0.3700, 0.3850, 0.3215],
        [0.3700, -0.3850, 0.3215],
        [-0.3700, -0.2640, 0.0000],
        [-0.3700, 0.3040, 0.0000],
        [0.3700, 0.3040, 0.0000],
        [0.3700, -0.2640, 0.0000],
        [-0.5427, 0.4877, 0.2535],
        [0.5427, 0.4877, 0.2591],
        [0.3050, -0.5790, 0.2515],
    ]
)
KEYPOINTS.setflags(write=False)

#: Wireframe edges between keypoints (body box and antenna tips are drawn to the
#: nearest top corner) for overlays.
WIREFRAME_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 0),
    (4, 5), (5, 6), (6, 7), (7, 4),
    (0, 4), (1, 5), (2, 6), (3, 7),
    (1, 8), (2, 9), (3, 10),
)  # fmt: skip

#: Radius of a sphere about the body origin that holds the whole spacecraft (m).
BOUNDING_RADIUS: float = float(np.linalg.norm(KEYPOINTS, axis=1).max())

#: Body point the pose sampler aims at: the middle of the body (m, body frame).
CENTRE: np.ndarray = np.array([0.0, 0.02, 0.16])
CENTRE.setflags(write=False)
#: Radius (m) about CENTRE that holds most of the outline; other objects' pose
#: distances scale with their span over this one.
SPAN: float = 0.6
