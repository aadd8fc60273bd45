"""The robot's body, described once: ten voxels in two layers, four feet, three markers (docs/model.md §4).

Robot frame in centimetres: x forward from the rear node, y to the left,
z up from the floor. Each layer is the same five voxels: a spine of three
along x and two front voxels side by side ahead of it (the left and right
front columns, which the actuators move). Feet sit under four of the
bottom voxels: the two front ones (spiky, they hold the ground) and the two
rear spine voxels (smooth, they slide). The dashboard's 3D view and the
video renderer both draw this body.
"""

from __future__ import annotations

import numpy as np

#: Edge of a voxel (cm) and height of a foot under it (cm).
VOXEL_CM = 3.0
FOOT_CM = 0.6
LAYERS = 2
#: Voxel centres of one layer (x, y cm): the spine (rear, middle, front), then the front-left and front-right,
#: which overlap the spine's front face and carry the front markers whole on their tops.
LAYER_XY_CM = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [9.0, 2.25], [9.0, -2.25]])
FRONT_LEFT, FRONT_RIGHT = 3, 4
#: The bottom voxels that carry a foot: front-left, front-right (spiky), rear and middle of the spine (smooth).
FOOT_VOXELS = (FRONT_LEFT, FRONT_RIGHT, 0, 1)
#: Marker positions on top of the robot in its neutral pose (x, y cm): front-left, front-right, rear. Motion
#: capture's default marker layout (mocap/default.toml) is the same.
NEUTRAL_MARKERS_CM = np.array([[9.0, 3.0], [9.0, -3.0], [0.0, 0.0]])
#: The voxel column each marker rides on (a front marker moves with its front column).
MARKER_VOXELS = (FRONT_LEFT, FRONT_RIGHT, 0)
TOP_CM = FOOT_CM + LAYERS * VOXEL_CM


def voxel_centres_cm() -> np.ndarray:
    """Centres (x, y, z cm) of the ten voxels, shape (LAYERS * 5, 3), bottom layer first."""
    return np.array([[x, y, FOOT_CM + (layer + 0.5) * VOXEL_CM] for layer in range(LAYERS) for x, y in LAYER_XY_CM])


def feet_xy_cm() -> np.ndarray:
    """Where the four feet stand (x, y cm), shape (4, 2), in the order of FOOT_VOXELS."""
    return LAYER_XY_CM[list(FOOT_VOXELS)]
