"""A scripted crawling gait (no neural network): marker positions with exact ground truth, for the mocap tests."""

import numpy as np

from hardware.kinematics import body_displacement_cm, marker_positions_cm

#: The pose each phase of the forward gait moves to (the four phases A-D of docs/model.md), extensions z1..z4.
PHASE_TARGETS = np.array([[1.0, 0.0, 0.0, 1.0], [1.0, 1.0, 0.0, 0.0], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])


def scripted_gait(
    t_s: np.ndarray, period_s: float = 16.0, reverse_at_s: float | None = None, substep_s: float = 0.01
) -> np.ndarray:
    """World positions (cm) of the three markers at times ``t_s``, shape (n, 3, 2).

    Each phase moves the actuators from the previous target pose to the next
    with a cosine ramp over a quarter period; from ``reverse_at_s`` the targets
    are visited in the opposite order. The body moves by the robot's kinematics.
    """
    quarter = period_s / 4.0
    fine = np.arange(0.0, float(t_s[-1]) + 2 * substep_s, substep_s)
    z = np.empty((len(fine), 4))
    pose, target, step, start = PHASE_TARGETS[3].copy(), 0, 1, 0.0
    origin = pose.copy()
    for k, t in enumerate(fine):
        if reverse_at_s is not None and step == 1 and t >= reverse_at_s:
            step, origin, start = -1, pose.copy(), t
            target = (target - 1) % 4
        s = min(1.0, (t - start) / quarter)
        pose = origin + (PHASE_TARGETS[target] - origin) * 0.5 * (1 - np.cos(np.pi * s))
        z[k] = pose
        if s >= 1.0:
            origin, start = pose.copy(), t
            target = (target + step) % 4
    x = np.concatenate([[0.0], np.cumsum([body_displacement_cm(z[k - 1], z[k]) for k in range(1, len(fine))])])
    index = np.clip(np.round(np.asarray(t_s) / substep_s).astype(int), 0, len(fine) - 1)
    return np.stack([marker_positions_cm(x[k], 0.0, 0.0, z[k]) for k in index])
