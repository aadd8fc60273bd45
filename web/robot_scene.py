"""The robot in the dashboard's 3D scene: ten voxels in two layers, four feet, four actuators.

The body is ``hardware.geometry``'s (the video renderer draws the same).
Units are centimetres, x forward, y left, z up, the rear node at the body's
origin (as the markers of docs/model.md §7). The front-left and front-right
voxel columns move as the actuators report: actuators 2 and 4 bend the body
(the front-left column moves forward with ``bend = z2 - z4``, the front-right
one back), actuators 1 and 3 lift a front foot (``lift = z1 - z3``). Actuator
i is drawn as a bar between its two attachment points, coloured by its
effort. On the simulated robot the body follows its reported markers over
the floor; on the real robot it stays at the origin.
"""

from __future__ import annotations

import contextlib

import numpy as np
import viser

from hardware.geometry import (
    FOOT_CM,
    FOOT_VOXELS,
    FRONT_LEFT,
    FRONT_RIGHT,
    LAYER_XY_CM,
    TOP_CM,
    VOXEL_CM,
    feet_xy_cm,
    voxel_centres_cm,
)
from hardware.kinematics import FOOT_SWING_CM, contact, lift_and_bend

#: A front foot's lift (cm) drawn at full contact (the bend's travel is the kinematics' FOOT_SWING_CM).
LIFT_CM = 0.8
#: How far (cm) the robot's middle may get from the middle of the view before the floor and every page's
#: camera move after it, by the same amount (the angle and zoom a user chose stay as they were).
FOLLOW_CM = 15.0
#: The floor moves by whole major grid sections (cm), so its lines stay where they were in the world.
FLOOR_SECTION_CM = 10.0
#: Where the view starts (x, y cm: the robot's middle) and how far ahead of it the floor's middle lies.
VIEW_START_CM = np.array([5.0, 0.0])
FLOOR_AHEAD_CM = np.array([25.0, 0.0])
MARKER_COLOR = (230, 0, 200)
VOXEL_COLOR = (215, 220, 228)
FOOT_COLOR = (70, 70, 80)
IDLE_RGB = np.array([150, 150, 150])
EXTEND_RGB = np.array([235, 90, 30])
CONTRACT_RGB = np.array([40, 110, 235])


def effort_color(effort: float) -> tuple[int, int, int]:
    """Grey at rest, towards orange when extending (effort > 0), towards blue when contracting."""
    e = float(np.clip(effort, -1.0, 1.0))
    target = EXTEND_RGB if e > 0 else CONTRACT_RGB
    rgb = IDLE_RGB + abs(e) * (target - IDLE_RGB)
    return int(rgb[0]), int(rgb[1]), int(rgb[2])


def pose_from_markers(markers_cm) -> tuple[float, float, float]:
    """Body x, y (cm) and heading (rad) from the markers (front-left, front-right, rear)."""
    m = np.asarray(markers_cm, float)
    front = 0.5 * (m[0] + m[1])
    heading = float(np.arctan2(front[1] - m[2, 1], front[0] - m[2, 0]))
    return float(m[2, 0]), float(m[2, 1]), heading


def front_offsets_cm(z) -> tuple[np.ndarray, np.ndarray]:
    """Displacement (dx, dz) of the front-left and front-right columns for actuator extensions z."""
    lift, bend = lift_and_bend(z)
    planted = contact(lift)
    left = np.array([FOOT_SWING_CM * bend, LIFT_CM * max(planted, 0.0)])
    right = np.array([-FOOT_SWING_CM * bend, LIFT_CM * max(-planted, 0.0)])
    return left, right


def actuator_segments(z) -> np.ndarray:
    """End points (4, 2, 3) of the actuator bars in the robot frame (cm)."""
    (ldx, ldz), (rdx, rdz) = front_offsets_cm(z)
    top = TOP_CM
    mid = FOOT_CM + VOXEL_CM
    return np.array(
        [
            [[6.0, 1.6, top + 0.3], [9.0 + ldx, 1.6, FOOT_CM + ldz]],  # 1 lifts the left front foot
            [[3.0, 1.6, mid], [9.0 + ldx, 2.6, mid + ldz]],  # 2 bends: moves the left column
            [[6.0, -1.6, top + 0.3], [9.0 + rdx, -1.6, FOOT_CM + rdz]],  # 3 lifts the right front foot
            [[3.0, -1.6, mid], [9.0 + rdx, -2.6, mid + rdz]],  # 4 bends the other way
        ]
    )


class RobotScene:
    """The robot's scene nodes and their update from one frame."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        scene = server.scene
        # No shadows: each frame would render the lights' shadow maps too, which tripled the cost of drawing
        # the scene in software WebGL (measured: 42 % of a core for the idle scene, 14 % without).
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        self.view_center = VIEW_START_CM.copy()
        floor_xy = self.view_center + FLOOR_AHEAD_CM
        self.floor = scene.add_grid(
            "/floor",
            width=80.0,
            height=40.0,
            plane="xy",
            cell_size=1.0,
            section_size=FLOOR_SECTION_CM,
            position=(floor_xy[0], floor_xy[1], 0.0),
        )
        self.body = scene.add_frame("/robot", show_axes=False)
        self.voxels = []
        for n, centre in enumerate(voxel_centres_cm()):
            layer, i = divmod(n, len(LAYER_XY_CM))
            handle = scene.add_box(
                f"/robot/voxel{layer}{i}",
                dimensions=(0.94 * VOXEL_CM,) * 3,
                color=VOXEL_COLOR,
                opacity=0.55,
                position=tuple(centre),
            )
            self.voxels.append((i, handle, centre))
        self.feet = []
        for k, (voxel, (x, y)) in enumerate(zip(FOOT_VOXELS, feet_xy_cm(), strict=True)):
            handle = scene.add_box(
                f"/robot/foot{k}", dimensions=(1.2, 1.2, FOOT_CM), color=FOOT_COLOR, position=(x, y, FOOT_CM / 2)
            )
            self.feet.append((voxel, handle, np.array([x, y, FOOT_CM / 2])))
        self.actuators = scene.add_line_segments(
            "/robot/actuators",
            points=actuator_segments(np.full(4, 0.5)),
            colors=np.tile(IDLE_RGB, (4, 2, 1)).astype(np.uint8),
            thickness=0.5,
        )
        self.markers = [
            scene.add_icosphere(f"/markers/{k}", radius=0.45, color=MARKER_COLOR, position=(0.0, 0.0, TOP_CM + 0.3))
            for k in range(3)
        ]
        server.initial_camera.position = (-7.0, -17.0, 13.0)
        server.initial_camera.look_at = (5.0, 0.0, 2.5)
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def update(self, positions, efforts, markers_cm) -> None:
        """Move the front columns and the actuators; place the body at its markers (when given)."""
        z = np.asarray(positions, float)
        left, right = front_offsets_cm(z)
        offsets = {FRONT_LEFT: left, FRONT_RIGHT: right}
        colors = np.array([[effort_color(e)] * 2 for e in efforts], np.uint8)
        with self.server.atomic():
            for i, handle, base in self.voxels:
                if i in offsets:
                    dx, dz = offsets[i]
                    handle.position = (base[0] + dx, base[1], base[2] + dz)
            for voxel, handle, base in self.feet:
                if voxel in offsets:
                    dx, dz = offsets[voxel]
                    handle.position = (base[0] + dx, base[1], base[2] + dz)
            self.actuators.points = actuator_segments(z).astype(np.float32)
            self.actuators.colors = colors
            if markers_cm is not None:
                x, y, heading = pose_from_markers(markers_cm)
                self.body.position = (x, y, 0.0)
                self.body.wxyz = (np.cos(heading / 2), 0.0, 0.0, np.sin(heading / 2))
                for k, (mx, my) in enumerate(markers_cm):
                    self.markers[k].position = (mx, my, self.markers[k].position[2])
                self._follow(np.array([x, y]) + VIEW_START_CM[0] * np.array([np.cos(heading), np.sin(heading)]))
            for marker in self.markers:
                marker.visible = markers_cm is not None

    def _follow(self, middle_cm: np.ndarray) -> None:
        """Keep the robot (its middle at ``middle_cm``, x y) in view: after minutes of reversing it had walked off
        the floor and out of the picture."""
        shift = middle_cm - self.view_center
        if np.hypot(*shift) <= FOLLOW_CM:
            return
        self.view_center = self.view_center + shift
        floor_xy = np.round((self.view_center + FLOOR_AHEAD_CM) / FLOOR_SECTION_CM) * FLOOR_SECTION_CM
        self.floor.position = (floor_xy[0], floor_xy[1], 0.0)
        move = np.array([shift[0], shift[1], 0.0])
        for client in self.server.get_clients().values():
            with contextlib.suppress(AssertionError):  # a page that has not reported its camera yet
                client.camera.position = client.camera.position + move  # moves its look-at point with it
        start = self.server.initial_camera  # for pages opened from now on
        start.position = tuple(np.asarray(start.position) + move)
        start.look_at = tuple(np.asarray(start.look_at) + move)
