"""The simulated robot: actuator kinetics, sensors and the kinematics of crawling."""

import numpy as np
import pytest

from hardware.kinematics import NEUTRAL_MARKERS_CM, body_displacement_cm
from hardware.simulated import ActuatorModel, SimulatedRobot


def test_full_effort_stroke_takes_seconds_and_stops_at_the_end():
    robot = SimulatedRobot(z0=(0.0, 0.0, 0.0, 0.0), seed=1)
    robot.apply_efforts(np.array([1.0, 0.5, 0.0, -1.0]))
    for _ in range(2000):  # 1 s
        robot.advance(0.5)
    assert 0.3 < robot.z[0] < 0.45  # 1 / 2.8 s of stroke per second at the 30 % limit
    assert robot.z[1] == pytest.approx(robot.z[0] / 2, rel=0.1)
    assert robot.z[2] == 0.0 and robot.z[3] == 0.0  # no effort: holds; into the end stop: stays
    for _ in range(8000):
        robot.advance(0.5)
    assert robot.z[0] == 1.0


def test_holds_position_at_zero_effort():
    robot = SimulatedRobot(seed=1)
    robot.apply_efforts(np.full(4, 1.0))
    for _ in range(400):
        robot.advance(0.5)
    robot.stop()
    for _ in range(200):
        robot.advance(0.5)
    held = robot.z
    for _ in range(4000):
        robot.advance(0.5)
    np.testing.assert_array_equal(robot.z, held)


def test_sensor_is_quantized_and_noisy():
    robot = SimulatedRobot(model=ActuatorModel(adc_bits=10, noise_stroke=0.002), seed=3)
    readings = np.array([robot.read_positions() for _ in range(500)])
    assert np.allclose(readings * 1023, np.round(readings * 1023))
    assert 0.001 < readings.std(axis=0).mean() < 0.004 and abs(readings.mean() - 0.5) < 0.002


def test_crawling_cycle_moves_forward_reverse_backward_twitching_nowhere():
    post = {"A": (1, None, 0, None), "B": (None, 1, None, 0), "C": (0, None, 1, None), "D": (None, 0, None, 1)}

    def walk(order, cycles=3):
        z, x = np.array([0.0, 0.0, 1.0, 1.0]), 0.0
        for _ in range(cycles):
            for module in order:
                start = z
                target = np.array([z[a] if t is None else t for a, t in enumerate(post[module])], dtype=float)
                for s in np.linspace(0, 1, 50)[1:]:
                    new = start + (target - start) * s
                    x += body_displacement_cm(z, new)
                    z = new
        return x

    forward, backward = walk("ABCD"), walk("DCBA")
    assert forward > 2.0 and backward < -2.0
    rng = np.random.default_rng(0)
    z, x = np.full(4, 0.5), 0.0
    for _ in range(5000):
        new = np.clip(z + 0.02 * rng.standard_normal(4), 0, 1)
        x += body_displacement_cm(z, new)
        z = new
    assert abs(x) < 0.1 * forward


def test_markers_start_at_the_neutral_geometry():
    robot = SimulatedRobot(seed=0)
    np.testing.assert_allclose(robot.markers_cm(), NEUTRAL_MARKERS_CM)
