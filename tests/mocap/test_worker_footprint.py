"""The mocap worker without scipy (about 120 MB of a 512 MB board): its Theil-Sen fit and its marker matching give
scipy's answers, and a whole job in a fresh process never imports scipy."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.stats import theilslopes

from mocap.matching import gated_matching
from mocap.theil_sen import theil_sen
from tests.server.helpers import ROOT


@pytest.mark.parametrize("seed", range(40))
def test_theil_sen_gives_scipys_slope_and_interval(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 400))
    x = np.sort(rng.uniform(0, 60, n))
    if seed % 3 == 0:
        x = np.round(x, 0)  # ties in time, as in frames stamped to whole milliseconds
    y = 1.7 * x + rng.normal(0, 2, n)
    if seed % 4 == 0:
        y[rng.integers(0, n, max(1, n // 10))] += 50  # a hand in the frame
    if seed % 5 == 0:
        y = np.round(y)  # and ties in position
    alpha = (0.95, 0.9, 0.99, 0.05)[seed % 4]
    if np.ptp(x) == 0:
        x[-1] += 1.0
    ours = theil_sen(y, x, alpha=alpha)
    theirs = theilslopes(y, x, alpha=alpha)
    np.testing.assert_allclose(ours, (theirs.slope, theirs.low_slope, theirs.high_slope), rtol=1e-12, atol=1e-12)


def test_theil_sen_refuses_what_has_no_slope():
    with pytest.raises(ValueError, match="distinct x"):
        theil_sen(np.array([1.0, 2.0, 3.0]), np.array([4.0, 4.0, 4.0]))
    with pytest.raises(ValueError, match="same length"):
        theil_sen(np.array([1.0, 2.0]), np.array([1.0, 2.0, 3.0]))


@pytest.mark.parametrize("seed", range(200))
def test_gated_matching_gives_scipys_assignment(seed):
    # What the linker did with scipy: out-of-gate pairs cost 1e6, and scipy's pairs under 1e6 are the matches.
    rng = np.random.default_rng(seed)
    tracks, detections = int(rng.integers(1, 4)), int(rng.integers(0, 9))
    cost = rng.uniform(0, 60, (tracks, detections))
    gate = rng.uniform(5, 40, (tracks, 1))
    rows, cols = linear_sum_assignment(np.where(cost <= gate, cost, 1e6))
    theirs = sorted((int(r), int(c)) for r, c in zip(rows, cols, strict=True) if cost[r, c] <= gate[r, 0])
    assert sorted(gated_matching(cost, gate)) == theirs


def test_a_whole_job_in_a_fresh_worker_never_imports_scipy(render, tmp_path):
    rendered = render("footprint", duration_s=32.0, width=640, height=360, px_per_cm=15.0, origin_px=(190.0, 190.0))
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys\n"
            "from server.jobs import run_mocap_job\n"
            f"summary = run_mocap_job({str(rendered.video)!r}, {str(tmp_path / 'result')!r})\n"
            "print(round(summary['speed_cm_per_min'], 1), 'scipy' in sys.modules)\n",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    speed, scipy_loaded = done.stdout.split()
    assert scipy_loaded == "False"
    true_speed = np.polyfit(rendered.t_s, rendered.forward_cm, 1)[0] * 60.0
    assert float(speed) == pytest.approx(true_speed, rel=0.05)
    assert {"tracks.csv", "displacement.png", "summary.json"} <= {p.name for p in (tmp_path / "result").iterdir()}
