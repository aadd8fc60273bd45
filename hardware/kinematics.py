"""Body and foot kinematics of the crawling robot, seen from above (docs/model.md §4).

Actuators 1 and 3 raise and lower the front feet: ``lift = z1 - z3`` > 0
lifts the left front foot (the right one is planted), < 0 lifts the right
one. Actuators 2 and 4 bend the body: ``bend = z2 - z4`` > 0 moves the left
front foot forward relative to the body and the right one back. The planted
front foot is spiky and holds its ground position while the smooth rear feet
slide, so bending with one foot lifted drags the body: with the right foot
planted, ``d x_body = +h d bend``; with the left planted, ``d x_body = -h d
bend``; with both down, the feet share the load and the body stays. A gait
therefore advances the body only if it is a cycle in the (lift, bend) plane
that encloses area: the forward gait A-B-C-D goes round one way, the
reverse gait the other way, and twitching encloses nothing.
"""

from __future__ import annotations

import numpy as np

from hardware.geometry import NEUTRAL_MARKERS_CM

#: How far a front foot moves along x per unit of bend (cm).
FOOT_SWING_CM = 0.27
#: Lift (z1 - z3) beyond which one front foot is fully off the ground.
LIFT_FULL = 0.5
#: Lateral sway of the front markers per unit of lift (cm): lifting a foot
#: tilts the front voxels sideways.
SWAY_CM = 0.25


def lift_and_bend(z) -> tuple[float, float]:
    """Lift (z1 - z3) and bend (z2 - z4) of a pose z (4 values in [0, 1])."""
    return z[0] - z[2], z[1] - z[3]


def contact(lift: float) -> float:
    """+1 with the right front foot planted (left lifted), -1 with the left planted, 0 with both down."""
    return min(1.0, max(-1.0, lift / LIFT_FULL))


def body_displacement_cm(z_before, z_after, swing_cm: float = FOOT_SWING_CM) -> float:
    """Forward displacement of the body (cm) when the pose changes from ``z_before`` to ``z_after``."""
    lift0, bend0 = lift_and_bend(z_before)
    lift1, bend1 = lift_and_bend(z_after)
    return swing_cm * contact(0.5 * (lift0 + lift1)) * (bend1 - bend0)


def marker_positions_cm(
    x_body_cm: float, y_body_cm: float, heading_rad: float, z: np.ndarray, swing_cm: float = FOOT_SWING_CM
) -> np.ndarray:
    """World positions (cm) of the three markers, shape (3, 2), for body pose and actuator pose z."""
    lift, bend = lift_and_bend(z)
    local = NEUTRAL_MARKERS_CM.copy()
    local[0, 0] += swing_cm * bend  # front-left node moves with the bend ...
    local[1, 0] -= swing_cm * bend  # ... and the front-right node against it
    local[0:2, 1] += SWAY_CM * lift
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    rotation = np.array([[c, -s], [s, c]])
    return local @ rotation.T + np.array([x_body_cm, y_body_cm])
