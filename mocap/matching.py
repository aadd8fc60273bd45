"""The cheapest one-to-one matching of a few tracks to detections within a gate.

This is the problem ``scipy.optimize.linear_sum_assignment`` solves when the
pairs outside the gate are given a prohibitive cost: as many pairs inside the
gate as possible, and of those the least total cost. It is written out here
because importing ``scipy.optimize`` costs the mocap worker about 50 MB (PSS)
on a 512 MB board, and the linker has only three tracks: an exact search over
each track's few in-gate detections is small. The tests hold it to scipy's
answer.
"""

from __future__ import annotations

import numpy as np


def gated_matching(cost: np.ndarray, gate: np.ndarray) -> list[tuple[int, int]]:
    """Pairs (row, column) of ``cost`` (rows: tracks, columns: detections, px) whose cost is within ``gate``.

    ``gate`` broadcasts against ``cost`` (a track's own radius, px, say). Each row and each column is used at
    most once; the most pairs are chosen, then the least total cost.
    """
    cost = np.asarray(cost, dtype=float)
    if cost.ndim != 2:
        raise ValueError(f"cost must be a 2-D array (tracks x detections), got shape {cost.shape}")
    inside = cost <= np.broadcast_to(gate, cost.shape)
    candidates = [np.flatnonzero(inside[r])[np.argsort(cost[r, inside[r]])] for r in range(cost.shape[0])]
    best: tuple[int, float, list[tuple[int, int]]] = (0, 0.0, [])
    taken: set[int] = set()
    chosen: list[tuple[int, int]] = []

    def search(row: int, total: float) -> None:
        nonlocal best
        if row == len(candidates):
            if len(chosen) > best[0] or (len(chosen) == best[0] and total < best[1]):
                best = (len(chosen), total, list(chosen))
            return
        # A branch that cannot reach the best count even by matching every remaining row is dropped.
        if len(chosen) + (len(candidates) - row) < best[0]:
            return
        for col in candidates[row]:
            if int(col) not in taken:
                taken.add(int(col))
                chosen.append((row, int(col)))
                search(row + 1, total + float(cost[row, col]))
                chosen.pop()
                taken.discard(int(col))
        search(row + 1, total)

    search(0, 0.0)
    return best[2]
