"""The synthetic video's robot: the body of ``hardware.geometry``, as the dashboard's 3D view draws it."""

import numpy as np
import pytest

from hardware.geometry import LAYER_XY_CM, NEUTRAL_MARKERS_CM, VOXEL_CM
from mocap.render import RenderSettings, draw_robot, world_to_px

SETTINGS = RenderSettings()
REAR_AT_CM = np.array([5.0, 3.0])


def _world(xy, heading_rad):
    # Robot frame (cm) to world (cm): turned by heading_rad, the rear node at REAR_AT_CM.
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.asarray(xy, float) @ np.array([[c, s], [-s, c]]) + REAR_AT_CM


@pytest.mark.parametrize("heading_rad", [0.0, 0.7])
def test_the_video_shows_the_top_layer_of_the_robot_the_3d_view_draws(heading_rad):
    image = np.zeros((SETTINGS.height, SETTINGS.width, 3), np.uint8)
    draw_robot(image, world_to_px(_world(NEUTRAL_MARKERS_CM, heading_rad), SETTINGS), SETTINGS)
    body = image.max(axis=2) > 0

    def drawn_at(x, y):
        col, row = np.round(world_to_px(_world([x, y], heading_rad), SETTINGS)).astype(int)
        return body[row, col]

    assert all(drawn_at(x, y) for x, y in LAYER_XY_CM)  # every voxel of a layer is there ...
    for x, y in [(4.5, 2.6), (1.5, -2.6), (9.0, 4.5), (12.0, 0.0), (-2.0, 0.0)]:  # ... and nothing beside them
        assert not drawn_at(x, y), (x, y)
    # Seen from above, five voxels (the bottom layer is under the top one), not two rows of them.
    voxels = body.sum() / (VOXEL_CM * SETTINGS.px_per_cm) ** 2
    assert 0.85 * 5 < voxels < 1.05 * 5
