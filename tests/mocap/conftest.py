"""Rendered overhead videos with ground truth, shared by the mocap tests."""

import numpy as np
import pandas as pd
import pytest

from mocap.render import RenderSettings, render_video
from server.closed_loop import marker_trajectories, run_robot

FPS = 30.0
DURATION_S = 60.0


class Rendered:
    def __init__(self, video, truth):
        self.video = video
        self.truth = pd.read_csv(truth)
        n = self.truth.frame.max() + 1
        self.px = self.truth[["x_px", "y_px"]].to_numpy().reshape(n, 3, 2)
        self.cm = self.truth[["x_cm", "y_cm"]].to_numpy().reshape(n, 3, 2)
        self.visible = self.truth["visible"].to_numpy().reshape(n, 3).astype(bool)
        self.t_s = np.arange(n) / FPS

    @property
    def forward_cm(self):
        """True forward displacement of the centroid (the robot walks along world +x)."""
        c = self.cm.mean(axis=1)[:, 0]
        return c - c[0]


@pytest.fixture(scope="session")
def render(tmp_path_factory):
    folder = tmp_path_factory.mktemp("videos")
    cache = {}
    runs = {}

    def make(name, reverse_at_s=None, **settings):
        if name not in cache:
            key = reverse_at_s
            if key not in runs:
                stimuli = [] if reverse_at_s is None else [reverse_at_s * 1000.0]
                runs[key] = run_robot("reversible", DURATION_S * 1000.0 + 1.0, stimulus_at_ms=stimuli)
            t_s = np.arange(round(DURATION_S * FPS)) / FPS
            video, truth = folder / f"{name}.mp4", folder / f"{name}.csv"
            render_video(marker_trajectories(runs[key], t_s), t_s, video, truth, RenderSettings(fps=FPS, **settings))
            cache[name] = Rendered(video, truth)
        return cache[name]

    return make
