"""Linking detections into marker tracks that keep their identity for the whole video.

Layered after trackpy: ``Linker`` is the stateful core over arrays; it
matches the predicted marker positions to each frame's detections by optimal
assignment inside a displacement gate (``mocap.matching``: scipy's
``linear_sum_assignment``'s answer without scipy's memory),
lets a marker go missing for ``memory_frames`` frames, and re-acquires a
lost marker where the rigid marker geometry, fitted to the markers still
seen, puts it. Identities come from the first frame showing all markers:
the permutation that best fits the neutral geometry (rotation and scale, no
reflection) names them.
"""

from __future__ import annotations

import itertools

import numpy as np

from mocap.matching import gated_matching

UNSEEN = np.nan
#: Three detections are taken for the markers when they fit the layout to this RMS, relative to their spread
#: (the gait's own deformation stays well inside it).
MAX_SHAPE_MISFIT = 0.15


def _to_y_up(points: np.ndarray) -> np.ndarray:
    out = np.array(points, dtype=float)
    out[..., 1] = -out[..., 1]
    return out


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares scale s, rotation R (2x2, no reflection) and shift t with dst ~ s R src + t."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    u, sig, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    D = np.diag([1.0, d])
    R = u @ D @ vt
    s = float((sig * np.diag(D)).sum() / max((a**2).sum(), 1e-12))
    return s, R, mu_d - s * R @ mu_s


def identify(points_px: np.ndarray, neutral_cm: np.ndarray) -> tuple[np.ndarray, float]:
    """Order of detections matching the neutral markers, and the RMS misfit relative to the marker spread."""
    pts = _to_y_up(points_px)
    best, best_err = None, np.inf
    for perm in itertools.permutations(range(len(pts)), len(neutral_cm)):
        cand = pts[list(perm)]
        s, R, t = fit_similarity(neutral_cm, cand)
        err = np.sqrt(np.mean(np.sum((s * neutral_cm @ R.T + t - cand) ** 2, axis=1)))
        if err < best_err:
            best, best_err = np.array(perm), err
    spread = np.sqrt(np.mean(np.sum((pts - pts.mean(0)) ** 2, axis=1)))
    return best, best_err / max(spread, 1e-9)


class Linker:
    """Tracks of ``neutral_cm.shape[0]`` markers; ``link(detections)`` once per frame, in order."""

    def __init__(
        self,
        neutral_cm: np.ndarray,
        search_radius_px: float,
        memory_frames: int,
        max_shape_misfit: float = MAX_SHAPE_MISFIT,
    ) -> None:
        self.neutral_cm = np.asarray(neutral_cm, dtype=float)
        self.n = len(self.neutral_cm)
        self.search_radius_px = search_radius_px
        self.memory_frames = memory_frames
        self.max_shape_misfit = max_shape_misfit
        self.position = np.full((self.n, 2), UNSEEN)
        self.velocity = np.zeros((self.n, 2))
        self.missed = np.zeros(self.n, dtype=int)
        self.area = np.zeros(self.n)
        self.started = False

    def expected(self) -> np.ndarray | None:
        """Where every marker should be next (x, y) with its last area, shape (n, 3); None unless all are tracked."""
        if not self.started or self.missed.any():
            return None
        return np.column_stack([self.position + self.velocity, self.area])

    def link(self, detections: np.ndarray) -> np.ndarray:
        """Positions (n, 2) of each marker in this frame (NaN where not seen), from detections (k, 2 or 3).

        A third column (area, px) is remembered for ``expected``.
        """
        detections = np.asarray(detections, dtype=float)
        if detections.ndim != 2:
            detections = detections.reshape(0, 3)
        self._areas = detections[:, 2] if detections.shape[1] > 2 else np.zeros(len(detections))
        xy = detections[:, :2]
        out = np.full((self.n, 2), UNSEEN)
        if not self.started:
            self._try_start(xy, out)
            return out
        alive = self.missed <= self.memory_frames
        predicted = self.position + self.velocity * np.minimum(self.missed + 1, 3)[:, None]
        used = np.zeros(len(xy), dtype=bool)
        if len(xy) and alive.any():
            tracks = np.flatnonzero(alive)
            cost = np.linalg.norm(predicted[tracks, None, :] - xy[None, :, :], axis=-1)
            # The gate widens for a marker missed a few frames, but not without bound: one that left the view
            # or hid for long comes back through the geometry (``_reacquire``), not by grabbing a far blob.
            gate = self.search_radius_px * np.minimum(1.0 + 0.2 * self.missed[tracks], 2.0)[:, None]
            for r, c in gated_matching(cost, gate):
                self._update(tracks[r], xy[c], out)
                self.area[tracks[r]] = self._areas[c]
                used[c] = True
        lost = [m for m in range(self.n) if np.isnan(out[m, 0])]
        if lost and len(lost) < self.n and (~used).any():
            self._reacquire(lost, xy[~used], out)
        for m in range(self.n):
            if np.isnan(out[m, 0]):
                self.missed[m] += 1
        return out

    def _update(self, m: int, xy: np.ndarray, out: np.ndarray) -> None:
        if not np.isnan(self.position[m, 0]):
            step = (xy - self.position[m]) / (self.missed[m] + 1)
            self.velocity[m] = 0.5 * self.velocity[m] + 0.5 * step
        self.position[m] = xy
        self.missed[m] = 0
        out[m] = xy

    def _try_start(self, xy: np.ndarray, out: np.ndarray) -> None:
        if len(xy) < self.n:
            return
        best, best_err = None, np.inf
        for combo in itertools.combinations(range(len(xy)), self.n):
            order, err = identify(xy[list(combo)], self.neutral_cm)
            if err < best_err:
                best, best_err = np.array(combo)[order], err
        if best is None or best_err > self.max_shape_misfit:
            return
        self.started = True
        for m, k in enumerate(best):
            self._update(m, xy[k], out)
            self.area[m] = self._areas[k]

    def _reacquire(self, lost: list[int], free: np.ndarray, out: np.ndarray) -> None:
        seen = [m for m in range(self.n) if not np.isnan(out[m, 0])]
        if len(seen) < 2:
            return
        s, R, t = fit_similarity(self.neutral_cm[seen], _to_y_up(out[seen]))
        expected = _to_y_up((s * self.neutral_cm @ R.T + t)[None])[0]
        for m in lost:
            if not len(free):
                return
            d = np.linalg.norm(free - expected[m], axis=1)
            k = int(np.argmin(d))
            if d[k] <= 2 * self.search_radius_px:
                self._update(m, free[k], out)
                free = np.delete(free, k, axis=0)
