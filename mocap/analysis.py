"""From tracks to motion: scale, forward axis, displacement, forward speed, direction segments.

All inputs are arrays: tracks (n_frames, n_markers, 2) in pixels with NaN
where a marker was not seen, frame times t_s (n_frames,).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mocap.theil_sen import theil_sen

MAX_FIT_POINTS = 600


def undistort(tracks_px: np.ndarray, camera_matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Tracks with lens distortion removed (OpenCV model), same shape; NaN stays NaN."""
    flat = tracks_px.reshape(-1, 2)
    seen = ~np.isnan(flat[:, 0])
    out = np.full_like(flat, np.nan)
    if seen.any():
        pts = cv2.undistortPoints(flat[seen].reshape(-1, 1, 2), camera_matrix, distortion, P=camera_matrix)
        out[seen] = pts.reshape(-1, 2)
    return out.reshape(tracks_px.shape)


def scale_cm_per_px(tracks_px: np.ndarray, neutral_cm: np.ndarray) -> float | None:
    """Centimetres per pixel from the marker spacing: median over complete frames of sum(d_cm) / sum(d_px)."""
    i, j = np.triu_indices(len(neutral_cm), 1)
    d_cm = np.linalg.norm(neutral_cm[i] - neutral_cm[j], axis=1).sum()
    d_px = np.linalg.norm(tracks_px[:, i] - tracks_px[:, j], axis=2).sum(axis=1)
    d_px = d_px[np.isfinite(d_px) & (d_px > 0)]
    return float(np.median(d_cm / d_px)) if d_px.size else None


def centroid_track(tracks: np.ndarray, rear: int = 2) -> np.ndarray:
    """Body centroid per frame (n_frames, 2); frames missing some markers use their typical offsets.

    A front marker seen without the other is left out while the rear one is seen: the bend moves the two
    front markers along the body in opposite directions, so one alone would carry the gait's cycle into the
    centroid (a lag of a few mm as a front marker leaves the view); the pair's middle and the rear do not.
    """
    complete = np.all(np.isfinite(tracks[:, :, 0]), axis=1)
    centroid = np.full((len(tracks), 2), np.nan)
    if not complete.any():
        return centroid
    centroid[complete] = tracks[complete].mean(axis=1)
    offsets = np.median(tracks[complete] - centroid[complete][:, None, :], axis=0)
    partial = ~complete & np.any(np.isfinite(tracks[:, :, 0]), axis=1)
    fronts = [m for m in range(tracks.shape[1]) if m != rear]
    for f in np.flatnonzero(partial):
        seen = np.isfinite(tracks[f, :, 0])
        if seen[rear] and not seen[fronts].all():
            seen[fronts] = False
        centroid[f] = (tracks[f, seen] - offsets[seen]).mean(axis=0)
    return centroid


def forward_axis(tracks: np.ndarray, rear: int = 2) -> np.ndarray:
    """Unit forward axis (image units): the principal direction of the centroid's motion when it moved
    clearly, else the heading; oriented from the rear marker towards the front ones."""
    fronts = [m for m in range(tracks.shape[1]) if m != rear]
    heading = np.nanmean(tracks[:, fronts].mean(axis=1) - tracks[:, rear], axis=0)
    heading /= np.linalg.norm(heading)
    centroid = centroid_track(tracks)
    path = centroid[np.isfinite(centroid[:, 0])]
    axis = heading
    if len(path) > 10:
        centred = path - path.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred, full_matrices=False)
        extent = np.ptp(centred @ vt[0])
        jitter = np.std(centred @ vt[1]) if len(sv) > 1 else 0.0
        if extent > 20.0 * max(jitter, 1e-9):
            axis = vt[0]
    return axis if np.dot(axis, heading) >= 0 else -axis


@dataclass(frozen=True)
class SpeedFit:
    """Forward speed (cm/min) by Theil-Sen regression, with its standard error from the 95 % interval."""

    speed_cm_per_min: float
    stderr_cm_per_min: float
    start_s: float
    end_s: float


def fit_speed(t_s: np.ndarray, d_cm: np.ndarray) -> SpeedFit | None:
    """Robust slope of displacement against time; None with fewer than 10 usable frames."""
    ok = np.isfinite(d_cm)
    t, d = t_s[ok], d_cm[ok]
    if t.size < 10 or np.ptp(t) <= 0:
        return None
    if t.size > MAX_FIT_POINTS:
        pick = np.linspace(0, t.size - 1, MAX_FIT_POINTS).round().astype(int)
        t, d = t[pick], d[pick]
    slope, low, high = theil_sen(d, t, alpha=0.95)
    return SpeedFit(float(slope * 60.0), float((high - low) / (2 * 1.96) * 60.0), float(t[0]), float(t[-1]))


def direction_segments(t_s: np.ndarray, d_cm: np.ndarray, min_segment_s: float) -> list[tuple[float, float]]:
    """Time spans (s) of one direction of travel, split where the displacement turns round."""
    ok = np.isfinite(d_cm)
    t, d = t_s[ok], d_cm[ok]
    if t.size < 10:
        return []
    half = 0.5 * min_segment_s
    grid = np.arange(t[0] + half, t[-1] - half + 1e-9, 0.5)
    if grid.size < 2:
        return [(float(t[0]), float(t[-1]))]
    ahead = np.interp(grid + half, t, d)
    behind = np.interp(grid - half, t, d)
    slope = (ahead - behind) / (2 * half)
    scale = np.percentile(np.abs(slope), 90)
    sign = np.where(slope > 0.15 * scale, 1, np.where(slope < -0.15 * scale, -1, 0))
    # Runs of one sign; pauses (0) join the run they interrupt.
    runs: list[list[float]] = []  # [sign, start, end]
    for g, s in zip(grid, sign, strict=True):
        if s == 0:
            continue
        if runs and runs[-1][0] == s:
            runs[-1][2] = g
        else:
            runs.append([s, g, g])
    runs = [r for r in runs if r[2] - r[1] >= 0.5 * min_segment_s] or runs[:1]
    merged: list[list[float]] = []
    for r in runs:
        if merged and merged[-1][0] == r[0]:
            merged[-1][2] = r[2]
        else:
            merged.append(list(r))
    if not merged:
        return [(float(t[0]), float(t[-1]))]
    bounds = [float(t[0])]
    for before, after in zip(merged[:-1], merged[1:], strict=True):
        bounds.append(_turning_point(t, d, before[2] - half, after[1] + half))
    bounds.append(float(t[-1]))
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def _turning_point(t: np.ndarray, d: np.ndarray, lo: float, hi: float) -> float:
    """Time in [lo, hi] where the displacement peaks or bottoms out (the reversal)."""
    inside = (t >= lo) & (t <= hi)
    if not inside.any():
        return 0.5 * (lo + hi)
    ti, di = t[inside], d[inside]
    slope_before = np.sign(np.mean(np.diff(d[t < lo][-20:]))) if (t < lo).sum() > 2 else 1.0
    k = int(np.argmax(di) if slope_before > 0 else np.argmin(di))
    return float(ti[k])


#: The cycle's two half-waves must each swing the bend past this fraction of its typical amplitude, so that
#: tracking noise around a crossing does not count as a cycle.
CYCLE_HYSTERESIS = 0.3
#: Fewer whole gait cycles than this and the speed's spread from cycle to cycle is not known.
MIN_CYCLES = 2


@dataclass(frozen=True)
class GaitCycles:
    """Whole gait cycles in a clip: where each begins (s), each one's speed (cm/min) and what they give."""

    starts_s: np.ndarray
    speeds_cm_per_min: np.ndarray

    @property
    def count(self) -> int:
        return len(self.speeds_cm_per_min)

    @property
    def period_s(self) -> float | None:
        return float(np.median(np.diff(self.starts_s))) if self.count else None

    @property
    def stderr_cm_per_min(self) -> float | None:
        """The standard error of the mean speed from the cycles' spread; None below MIN_CYCLES."""
        if self.count < MIN_CYCLES:
            return None
        return float(np.std(self.speeds_cm_per_min, ddof=1) / np.sqrt(self.count))


def gait_cycles(t_s: np.ndarray, tracks_cm: np.ndarray, axis_cm: np.ndarray, d_cm: np.ndarray) -> GaitCycles:
    """Whole cycles of the gait, found from the bend: the front markers' difference along the forward axis,
    which the bend actuators swing once a cycle (the left front marker forward, the right one back).

    A cycle begins where the bend crosses its median upwards after having been below it by the hysteresis;
    a cycle's speed is the centroid's displacement ``d_cm`` from its start to the next one's over the time.
    """
    bend = (tracks_cm[:, 0] - tracks_cm[:, 1]) @ axis_cm
    ok = np.isfinite(bend)
    none = GaitCycles(np.empty(0), np.empty(0))
    if ok.sum() < 10:
        return none
    t, b = t_s[ok], bend[ok] - np.median(bend[ok])
    h = CYCLE_HYSTERESIS * 0.5 * (np.percentile(b, 95) - np.percentile(b, 5))
    if h <= 0:
        return none
    starts, armed = [], False
    for k in range(1, len(b)):
        if b[k] < -h:
            armed = True
        elif armed and b[k - 1] < 0 <= b[k] and t[k] - t[k - 1] < 1.0:  # a crossing seen, not across a gap
            starts.append(t[k - 1] + (t[k] - t[k - 1]) * (-b[k - 1]) / (b[k] - b[k - 1]))
            armed = False
    starts_s = np.array(starts)
    seen = np.isfinite(d_cm)
    if len(starts_s) < 2 or seen.sum() < 2:
        return GaitCycles(starts_s, np.empty(0))
    d_at = np.interp(starts_s, t_s[seen], d_cm[seen])
    return GaitCycles(starts_s, np.diff(d_at) / np.diff(starts_s) * 60.0)
